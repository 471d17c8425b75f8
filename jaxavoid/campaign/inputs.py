"""Fuzzed inputs: corrupt scenario, room and point-cloud files, and how the project answers.

Every input a user hands the project must either load and pass the checks a mission runs
before it flies, or raise a typed :class:`~jaxavoid.errors.JaxavoidError` whose message names
the file and the field (or line). :func:`scenario_mutants` derives corrupt variants of a
scenario file (a key deleted, a value of the wrong type, NaN, inf, negative, zero or huge
numbers, wrong vector lengths, an unknown key, a waypoint inside a prism, the end equal to the
start, a TOML syntax error, a truncated file); :func:`cloud_mutants` does the same for point
clouds (empty, header only, truncated, NaN rows, a single point, text where numbers belong).
:func:`check_scenario` and :func:`check_cloud` run one input through the host-side checks and
classify the answer (:data:`OUTCOMES`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from ..errors import FieldError, JaxavoidError, ScenarioFileError

OUTCOMES = ("accepted", "typed error", "untyped error")
"""``accepted``: the input loaded and passed every check; ``typed error``: a
:class:`~jaxavoid.errors.JaxavoidError` naming what is wrong; ``untyped error``: anything else
(a defect)."""


# ----------------------------------------------------------------------------- TOML text


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def toml_text(data: dict, prefix: str = "") -> str:
    """TOML text of a parsed document (scalars, arrays, tables, arrays of tables)."""
    lines, nested = [], []
    for k, v in data.items():
        if isinstance(v, dict) or _is_table_array(v):
            nested.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in nested:
        name = f"{prefix}{k}"
        for table in (v if isinstance(v, list) else [v]):
            lines += ["", f"[[{name}]]" if isinstance(v, list) else f"[{name}]"]
            lines.append(toml_text(table, name + "."))
    return "\n".join(lines)


# ----------------------------------------------------------------------------- scenario mutants


def _paths(data: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path of a parsed document (dict keys and list indices)."""
    out = []
    items = data.items() if isinstance(data, dict) else enumerate(data) \
        if isinstance(data, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out += _paths(v, prefix + (k,))
    return out


def _get(data: Any, path: tuple) -> Any:
    for k in path:
        data = data[k]
    return data


def _set(data: Any, path: tuple, value: Any) -> None:
    _get(data, path[:-1])[path[-1]] = value


_REPLACEMENTS: dict[str, Callable[[Any], Any]] = {
    "nan": lambda v: math.nan,
    "inf": lambda v: math.inf,
    "-inf": lambda v: -math.inf,
    "negative": lambda v: -abs(v) - 1.0 if isinstance(v, (int, float)) else -1.0,
    "zero": lambda v: 0.0,
    "huge": lambda v: 1e12,
    "string": lambda v: "oops",
    "bool": lambda v: True,
    "empty list": lambda v: [],
    "short list": lambda v: v[:-1] if isinstance(v, list) and v else [1.0],
    "long list": lambda v: (v + [1.0]) if isinstance(v, list) else [1.0, 2.0, 3.0, 4.0],
    "table": lambda v: {"x": 1.0},
}


def scenario_mutants(path: str | Path, rng: np.random.Generator,
                     count: int) -> list[tuple[str, str]]:
    """``count`` corrupt variants ``(label, TOML text)`` of the scenario file ``path``.

    The room reference is made absolute so a variant can be written anywhere. Labels read
    ``"<mutation> at <key path>"``.
    """
    path = Path(path)
    with open(path, "rb") as f:
        base = tomllib.load(f)
    if isinstance(base.get("room"), str):
        base["room"] = str((path.parent / base["room"]).resolve())
    text = toml_text(base)
    keys = [p for p in _paths(base) if p[0] != "room"]
    out = []
    for _ in range(count):
        kind = str(rng.choice(["delete", "replace", "replace", "replace", "unknown key",
                               "structural", "syntax", "truncate"]))
        data = copy.deepcopy(base)
        if kind == "syntax":
            cut = int(rng.integers(len(text)))
            out.append((f"syntax error at character {cut}", text[:cut] + " = = [" + text[cut:]))
            continue
        if kind == "truncate":
            cut = int(rng.integers(len(text)))
            out.append((f"truncated at character {cut}", text[:cut]))
            continue
        key = keys[int(rng.integers(len(keys)))]
        where = ".".join(map(str, key))
        if kind == "delete":
            container = _get(data, key[:-1])
            if isinstance(container, list):
                container.pop(key[-1])
            else:
                del container[key[-1]]
            label = f"deleted {where}"
        elif kind == "replace":
            name = str(rng.choice(sorted(_REPLACEMENTS)))
            _set(data, key, _REPLACEMENTS[name](_get(data, key)))
            label = f"{name} at {where}"
        elif kind == "unknown key":
            table = _get(data, key[:-1]) if isinstance(_get(data, key[:-1]), dict) else data
            table["colour"] = "red"
            label = f"unknown key beside {where}"
        else:
            label = _structural(data, rng)
        try:
            out.append((label, toml_text(data)))
        except TypeError:
            continue
    return out


def _structural(data: dict, rng: np.random.Generator) -> str:
    """Meaningful but wrong edits: a waypoint inside a prism, the end on the start."""
    route = data.get("route", {})
    waypoints = route.get("waypoints") if isinstance(route, dict) else None
    if rng.random() < 0.5 and isinstance(waypoints, list) and waypoints:
        from ..world.scenario import load_room

        room = load_room(data["room"]) if isinstance(data.get("room"), str) else None
        if room is not None and room.prisms:
            prism = room.prisms[int(rng.integers(len(room.prisms)))]
            i = int(rng.integers(len(waypoints)))
            waypoints[i] = list(prism.center)
            return f"waypoint {i} inside prism {prism.name!r}"
    leg = data.get("leg")
    if isinstance(leg, dict) and "start" in leg:
        leg["end"] = list(leg["start"])
        return "leg end equal to its start"
    if isinstance(waypoints, list) and len(waypoints) > 1:
        waypoints[1] = list(waypoints[0])
        return "waypoint 1 equal to waypoint 0"
    return "unchanged"


# ----------------------------------------------------------------------------- cloud mutants


def cloud_mutants(rng: np.random.Generator, count: int) -> list[tuple[str, str, bytes]]:
    """``count`` corrupt point clouds ``(label, suffix, file bytes)``: empty files, headers
    without points, truncated PLY/PCD, XYZ with NaN or text rows, a single point."""
    pts = rng.uniform(0.0, 5.0, (200, 3))
    xyz = "\n".join(" ".join(f"{v:.4f}" for v in p) for p in pts) + "\n"
    ply_header = ("ply\nformat ascii 1.0\nelement vertex 200\nproperty float x\n"
                  "property float y\nproperty float z\nend_header\n")
    pcd_header = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
                  "COUNT 1 1 1\nWIDTH 200\nHEIGHT 1\nPOINTS 200\nDATA ascii\n")
    makers = {
        "empty xyz": lambda: (".xyz", b""),
        "empty ply": lambda: (".ply", b""),
        "ply header only": lambda: (".ply", ply_header.encode()),
        "pcd header only": lambda: (".pcd", pcd_header.encode()),
        "pcd without DATA": lambda: (".pcd", pcd_header.replace("DATA ascii\n", "").encode()),
        "truncated ply": lambda: (".ply", (ply_header + xyz)[:int(rng.integers(
            len(ply_header) // 2, len(ply_header) + len(xyz) // 3))].encode()),
        "truncated pcd": lambda: (".pcd", (pcd_header + xyz)[:int(rng.integers(
            10, len(pcd_header) + len(xyz) // 3))].encode()),
        "xyz with NaN rows": lambda: (".xyz", xyz.replace("\n", "\nnan nan nan\n", 190).encode()),
        "xyz with a text row": lambda: (".xyz", (xyz + "one two three\n").encode()),
        "single point": lambda: (".xyz", b"1.0 2.0 3.0\n"),
        "binary garbage": lambda: (str(rng.choice([".ply", ".pcd", ".xyz"])),
                                   rng.bytes(int(rng.integers(1, 400)))),
        "unknown suffix": lambda: (".e58", xyz.encode()),
    }
    names = sorted(makers)
    out = []
    for _ in range(count):
        name = names[int(rng.integers(len(names)))]
        suffix, data = makers[name]()
        out.append((name, suffix, data))
    return out


# ----------------------------------------------------------------------------- checks


def classify(error: BaseException | None) -> str:
    """The outcome class (:data:`OUTCOMES`) of an input that raised ``error`` (None: none)."""
    if error is None:
        return "accepted"
    if isinstance(error, JaxavoidError) and _names_what(error):
        return "typed error"
    return "untyped error"


def _names_what(error: JaxavoidError) -> bool:
    """A typed error names its field (field errors), its file (file errors) or says what."""
    if isinstance(error, (FieldError, ScenarioFileError)):
        return bool(getattr(error, "field", None) or getattr(error, "path", None))
    return bool(str(error).strip())


def check_scenario(path: str | Path) -> BaseException | None:
    """Runs a scenario file through what a mission checks before it flies: loading, the
    pre-flight route check, and the problem checks at nstep 25. Returns the error raised, or
    None."""
    from ..validate import check_problem
    from ..world.preflight import preflight
    from ..world.scenario import load_scenario

    try:
        scenario = preflight(load_scenario(path))
        check_problem(scenario.problem(), scenario.config(25))
    except Exception as e:  # noqa: BLE001 - the campaign classifies every answer
        return e
    return None


def check_cloud(path: str | Path) -> BaseException | None:
    """Reads a point cloud as ``jaxavoid scan`` does; returns the error raised, or None."""
    from ..scan.io import read_cloud

    try:
        read_cloud(path)
    except Exception as e:  # noqa: BLE001 - the campaign classifies every answer
        return e
    return None
