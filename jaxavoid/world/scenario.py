"""Room and scenario files (TOML, read with ``tomllib``): load, validate, save.

A room file::

    h_max = 2.6            # metres, top of the allowed height band (floor is z = 0)
    clearance = 0.3        # metres, d_cl added to every half size
    [[prism]]
    name = "wall south"
    center = [12.0, 0.0, 1.4]
    half = [12.0, 0.1, 1.4]   # half side lengths (the paper's a, b, c)

A scenario file names its room file (relative to itself) and gives the avoidance leg, limits,
weights, obstacle motions in maneuver time (t = 0 when the maneuver starts; the sensing window
lies before it), sensing settings and, for the mission runner, the route. See ``scenarios/``.

Keys are strict: a key that no table knows (``vmax`` for ``v_max``, a typo, ``bogus_key``) is
an error with a did-you-mean suggestion, so a misspelt limit never silently falls back to a
default. Your own metadata goes in an ``[extra]`` table (at the top level, or an ``extra`` key
in any table), which is read and ignored.

Every error is a :class:`ScenarioFileError` naming the file, the field and the value.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ..errors import ScenarioFileError
from ..problem import (
    Config,
    Obstacles,
    Problem,
    Room,
    make_leg,
    make_obstacles,
    make_problem,
    make_room,
)
from .fields import (
    check_plausible,
    load_toml,
    number_field,
    table_field,
    text_field,
    vector_field,
)

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"

EXTRA = "extra"  # the key of user metadata, allowed in every table and ignored
ROOM_KEYS = ("h_max", "clearance", "prism")
PRISM_KEYS = ("name", "center", "half", "kind", "fill")
PRISM_KINDS = ("object", "wall", "unknown", "column", "slab", "beam", "door", "stair",
               "furniture")
"""What a prism stands for. ``unknown`` is space no sensor ray passed through: the planner
treats it as an obstacle unless told to ignore it; every other kind is always an obstacle."""
SCENARIO_KEYS = ("name", "description", "room", "horizontal_only", "avoid_leg", "route", "leg",
                 "limits", "weights", "sensing", "obstacle")
TABLE_KEYS = {
    "route": ("waypoints", "tf_sched", "hover_at"),
    "leg": ("start", "end", "tf_sched", "v_start", "v_end"),
    "limits": ("v_max", "a_max"),
    "weights": ("a", "b"),
    "sensing": ("rate_hz", "window_s", "sigma", "range_m", "detect_time"),
}
OBSTACLE_KEYS = ("name", "coeffs", "position", "velocity", "acceleration", "change", "radius",
                 "d_safety")
CHANGE_KEYS = ("time", "velocity", "acceleration")


def check_keys(path: str | Path, table: dict, allowed: Collection[str], where: str = "") -> None:
    """Raises :class:`ScenarioFileError` for the first key of ``table`` not in ``allowed``.

    The message suggests the closest allowed key (``vmax`` -> ``v_max``); ``extra`` is always
    allowed. ``where`` is the table's dotted name (``""`` at the top level).
    """
    known = tuple(allowed) + (EXTRA,)
    for key in table:
        if key in known:
            continue
        field = f"{where}.{key}" if where else key
        close = difflib.get_close_matches(key, known[:-1], n=1, cutoff=0.6)
        if not close:  # e.g. "vmax" against "v_max": compare without underscores too
            bare = {k.replace("_", ""): k for k in known[:-1]}
            close = [bare[m] for m in difflib.get_close_matches(key.replace("_", ""), bare, n=1)]
        hint = f"did you mean {close[0]!r}?" if close else (
            f"known keys here: {', '.join(known[:-1])}")
        raise ScenarioFileError(path, field, table[key],
                                f"unknown key ({hint} Put your own data in an [{EXTRA}] table)")


@dataclasses.dataclass(frozen=True)
class Prism:
    """One axis-aligned prism: ``center`` and ``half`` sizes in metres.

    ``kind`` is one of :data:`PRISM_KINDS`; ``fill`` is the fraction of the prism's volume
    that the scan saw occupied (None when the prism did not come from a scan).
    """

    name: str
    center: tuple
    half: tuple
    kind: str = "object"
    fill: float | None = None


@dataclasses.dataclass(frozen=True)
class RoomSpec:
    """A room file's content."""

    h_max: float
    clearance: float
    prisms: tuple
    path: str = ""

    def without_unknown(self) -> RoomSpec:
        """The room without its ``kind = "unknown"`` prisms (unseen space taken as free)."""
        kept = tuple(p for p in self.prisms if p.kind != "unknown")
        return dataclasses.replace(self, prisms=kept)

    def to_room(self, pad_to: int | None = None, dtype: npt.DTypeLike = "float64") -> Room:
        """The :class:`~jaxavoid.problem.Room` pytree, padded to ``pad_to`` prisms."""
        centers = [p.center for p in self.prisms]
        halves = [p.half for p in self.prisms]
        return make_room(
            np.reshape(centers, (-1, 3)),
            np.reshape(halves, (-1, 3)),
            clearance=self.clearance,
            h_max=self.h_max,
            pad_to=pad_to,
            dtype=dtype,
        )


@dataclasses.dataclass(frozen=True)
class MotionChange:
    """From maneuver time ``time`` (s) on, the obstacle moves with ``velocity``/``acceleration``."""

    time: float
    velocity: tuple
    acceleration: tuple = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class ObstacleSpec:
    """Ground-truth motion and size of one obstacle.

    Attributes:
      coeffs: ``(3, D)`` polynomial coefficients per axis of the motion at maneuver time t (s),
        lowest order first, valid until the first change.
      changes: piecewise changes of velocity/acceleration (a person who stops or turns).
      radius: body radius, metres (used by the safety-distance formula).
      d_safety: safety distance used in the NLP, metres.
    """

    name: str
    coeffs: tuple
    changes: tuple = ()
    radius: float = 0.3
    d_safety: float = 1.0

    def position(self, t: npt.ArrayLike) -> np.ndarray:
        """True centre at maneuver times ``t`` (seconds), ``(len(t), 3)`` metres (numpy)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        coeffs = np.asarray(self.coeffs, dtype=float)

        def first(tt):
            return np.polynomial.polynomial.polyval(tt, coeffs.T).T.reshape(len(tt), 3)

        segment = first
        out = segment(t)
        for change in self.changes:
            p0 = segment(np.array([change.time]))[0]
            v, a = np.asarray(change.velocity), np.asarray(change.acceleration)

            def segment(tt, p0=p0, v=v, a=a, tc=change.time):
                tau = (tt - tc)[:, None]
                return p0 + v * tau + 0.5 * a * tau**2

            after = t >= change.time
            out[after] = segment(t[after])
        return out


@dataclasses.dataclass(frozen=True)
class SensingSpec:
    """How the UAV samples an obstacle before the maneuver.

    Attributes:
      rate_hz: samples per second. window_s: window length, seconds, ending at t = 0.
      sigma: standard deviation of the position noise per axis, metres.
      range_m: sensor range, metres.
    """

    rate_hz: float = 10.0
    window_s: float = 2.0
    sigma: float = 0.05
    range_m: float = 15.0


@dataclasses.dataclass(frozen=True)
class Route:
    """Waypoints of the mission, the scheduled duration of each leg, and hover waypoints."""

    waypoints: tuple
    tf_sched: tuple
    hover_at: tuple = ()


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A scenario file's content. ``problem(config)`` builds the NLP data."""

    name: str
    description: str
    room: RoomSpec
    start: tuple
    end: tuple
    tf_sched: float
    v_start: tuple | None
    v_end: tuple | None
    v_max: float
    a_max: float
    a: float
    b: float
    horizontal_only: bool
    obstacles: tuple
    sensing: SensingSpec
    route: Route | None
    avoid_leg: int
    detect_time: float | None
    path: str = ""

    def config(self, nstep: int = 50, **kw: Any) -> Config:
        """Static configuration for this scenario at ``nstep`` collocation points."""
        return Config(nstep=nstep, horizontal_only=self.horizontal_only, **kw)

    def problem(self, *, a: float | None = None, b: float | None = None,
                dtype: npt.DTypeLike = "float64", pad_prisms: int | None = None,
                pad_obstacles: int | None = None) -> Problem:
        """The avoidance NLP with the obstacles' true motions as the (exact) prediction.

        A piecewise motion is predicted by the polynomial valid at t = 0 (what sensing saw).
        """
        return self.problem_with(
            make_obstacles(
                [np.asarray(o.coeffs) for o in self.obstacles],
                [o.d_safety for o in self.obstacles],
                pad_to=pad_obstacles,
                dtype=dtype,
            ),
            a=a,
            b=b,
            dtype=dtype,
            pad_prisms=pad_prisms,
        )

    def problem_with(self, obstacles: Obstacles, *, a: float | None = None,
                     b: float | None = None, dtype: npt.DTypeLike = "float64",
                     pad_prisms: int | None = None) -> Problem:
        """The avoidance NLP with the given (e.g. fitted) :class:`Obstacles`."""
        return make_problem(
            self.room.to_room(pad_to=pad_prisms, dtype=dtype),
            make_leg(self.start, self.end, self.tf_sched, v_start=self.v_start, v_end=self.v_end,
                     dtype=dtype),
            v_max=self.v_max,
            a_max=self.a_max,
            a=self.a if a is None else a,
            b=self.b if b is None else b,
            obstacles=obstacles,
            dtype=dtype,
        )


def sensing_spec(path: str | Path, sensing: dict) -> SensingSpec:
    """The ``[sensing]`` table (rate in Hz, window in seconds, noise and range in metres) as a
    :class:`SensingSpec`, defaults for missing keys."""
    return SensingSpec(
        rate_hz=number_field(path, sensing, "rate_hz", "sensing.rate_hz", default=10.0,
                             positive=True),
        window_s=number_field(path, sensing, "window_s", "sensing.window_s", default=2.0,
                              positive=True),
        sigma=number_field(path, sensing, "sigma", "sensing.sigma", default=0.05, nonneg=True),
        range_m=number_field(path, sensing, "range_m", "sensing.range_m", default=15.0,
                             positive=True),
    )


def parse_room(data: dict, path: str | Path = "<room>") -> RoomSpec:
    """Validates a parsed room document (unknown keys are errors, see :func:`check_keys`)."""
    check_keys(path, data, ROOM_KEYS)
    h_max = number_field(path, data, "h_max", "h_max", positive=True)
    clearance = number_field(path, data, "clearance", "clearance", default=0.0, nonneg=True)
    prisms = data.get("prism", [])
    if not isinstance(prisms, list):
        raise ScenarioFileError(path, "prism", prisms, "must be an array of tables [[prism]]")
    out = []
    for i, p in enumerate(prisms):
        if not isinstance(p, dict):
            raise ScenarioFileError(path, f"prism[{i}]", p, "must be a table")
        check_keys(path, p, PRISM_KEYS, f"prism[{i}]")
        name = text_field(path, p, "name", f"prism[{i}].name", f"prism {i}")
        center = vector_field(path, p, "center", f"prism[{i}].center")
        half = vector_field(path, p, "half", f"prism[{i}].half", nonneg=True)
        kind = text_field(path, p, "kind", f"prism[{i}].kind", "object")
        if kind not in PRISM_KINDS:
            raise ScenarioFileError(path, f"prism[{i}].kind", kind,
                                    f"must be one of {', '.join(PRISM_KINDS)}")
        fill = None
        if "fill" in p:
            fill = number_field(path, p, "fill", f"prism[{i}].fill", nonneg=True)
            if fill > 1.0:
                raise ScenarioFileError(path, f"prism[{i}].fill", fill, "must be at most 1")
        out.append(Prism(name=name, center=center, half=half, kind=kind, fill=fill))
    return RoomSpec(h_max=h_max, clearance=clearance, prisms=tuple(out), path=str(path))


def load_room(path: str | Path) -> RoomSpec:
    """Reads and validates a room file."""
    return parse_room(load_toml(path), path)


def room_to_toml(room: RoomSpec, header: str = "") -> str:
    """Serialises a room as TOML text (the format :func:`load_room` reads)."""
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    lines += [f"h_max = {room.h_max!r}", f"clearance = {room.clearance!r}", ""]
    for p in room.prisms:
        lines += [
            "[[prism]]",
            f"name = {_toml_string(p.name)}",
            f"center = [{', '.join(repr(float(v)) for v in p.center)}]",
            f"half = [{', '.join(repr(float(v)) for v in p.half)}]",
        ]
        if p.kind != "object":
            lines.append(f"kind = {_toml_string(p.kind)}")
        if p.fill is not None:
            lines.append(f"fill = {round(float(p.fill), 4)!r}")
        lines.append("")
    return "\n".join(lines)


def _toml_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def save_room(room: RoomSpec, path: str | Path, header: str = "") -> None:
    """Writes a room file (atomically: a temporary file renamed over ``path``)."""
    from ..output.files import write_text

    write_text(path, room_to_toml(room, header))


def obstacle_spec(path: str | Path, i: int, data: dict) -> ObstacleSpec:
    """The ``[[obstacle]]`` table number ``i`` as an :class:`ObstacleSpec`."""
    field = f"obstacle[{i}]"
    if not isinstance(data, dict):
        raise ScenarioFileError(path, field, data, "must be a table")
    check_keys(path, data, OBSTACLE_KEYS, field)
    name = text_field(path, data, "name", f"{field}.name", f"obstacle {i}")
    if "coeffs" in data:
        coeffs = data["coeffs"]
        ok = isinstance(coeffs, list) and len(coeffs) == 3
        ok = ok and all(isinstance(row, list) and len(row) == len(coeffs[0]) for row in coeffs)
        if not ok or not coeffs[0]:
            raise ScenarioFileError(
                path, f"{field}.coeffs", coeffs, "must be 3 equal-length lists (x, y, z)"
            )
        arr = np.asarray(coeffs, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ScenarioFileError(path, f"{field}.coeffs", coeffs, "must be finite")
        for v in arr.ravel():
            check_plausible(path, f"{field}.coeffs", float(v))
    else:
        p = vector_field(path, data, "position", f"{field}.position")
        v = vector_field(path, data, "velocity", f"{field}.velocity", default=(0.0, 0.0, 0.0))
        a = vector_field(path, data, "acceleration", f"{field}.acceleration",
                         default=(0.0, 0.0, 0.0))
        arr = np.stack([np.asarray(p), np.asarray(v), 0.5 * np.asarray(a)], axis=1)
    changes = []
    if not isinstance(data.get("change", []), list):
        raise ScenarioFileError(path, f"{field}.change", data["change"],
                                "must be an array of tables [[obstacle.change]]")
    for j, c in enumerate(data.get("change", [])):
        cf = f"{field}.change[{j}]"
        if not isinstance(c, dict):
            raise ScenarioFileError(path, cf, c, "must be a table")
        check_keys(path, c, CHANGE_KEYS, cf)
        changes.append(
            MotionChange(
                time=number_field(path, c, "time", f"{cf}.time"),
                velocity=vector_field(path, c, "velocity", f"{cf}.velocity"),
                acceleration=vector_field(
                    path, c, "acceleration", f"{cf}.acceleration", default=(0.0, 0.0, 0.0)
                ),
            )
        )
    times = [c.time for c in changes]
    if times != sorted(times):
        raise ScenarioFileError(path, f"{field}.change", times, "times must increase")
    return ObstacleSpec(
        name=name,
        coeffs=tuple(tuple(float(v) for v in row) for row in arr),
        changes=tuple(changes),
        radius=number_field(path, data, "radius", f"{field}.radius", default=0.3, nonneg=True),
        d_safety=number_field(path, data, "d_safety", f"{field}.d_safety", default=1.0,
                              nonneg=True),
    )


def named_room(path: Path, room_name: Any) -> RoomSpec:
    """The room file a scenario names (relative to the scenario file)."""
    if not isinstance(room_name, str):
        raise ScenarioFileError(path, "room", room_name, "must name a room file")
    room_path = path.parent / room_name
    if not room_path.is_file():
        raise ScenarioFileError(path, "room", room_name,
                                f"names a room file that does not exist ({room_path})")
    return load_room(room_path)


def parse_scenario(data: dict, path: str | Path = "<scenario>",
                   room: RoomSpec | None = None) -> Scenario:
    """Validates a parsed scenario document; ``room`` overrides its ``room`` file.

    Unknown keys are errors (see :func:`check_keys`); ``[extra]`` holds user metadata.
    """
    path = Path(path) if not isinstance(path, Path) else path
    check_keys(path, data, SCENARIO_KEYS)
    if room is None:
        room = named_room(path, data.get("room"))
    leg = table_field(path, data, "leg", "leg")
    limits = table_field(path, data, "limits", "limits")
    weights = table_field(path, data, "weights", "weights", required=False)
    sensing = table_field(path, data, "sensing", "sensing", required=False)
    route = table_field(path, data, "route", "route", required=False)
    for name, table in (("leg", leg), ("limits", limits), ("weights", weights),
                        ("sensing", sensing), ("route", route)):
        check_keys(path, table, TABLE_KEYS[name], name)
    obstacles = data.get("obstacle", [])
    if not isinstance(obstacles, list):
        raise ScenarioFileError(path, "obstacle", obstacles, "must be an array of tables")
    horizontal = data.get("horizontal_only", False)
    if not isinstance(horizontal, bool):
        raise ScenarioFileError(path, "horizontal_only", horizontal, "must be true or false")
    route_spec = None
    if route:
        wps = route.get("waypoints")
        if not isinstance(wps, list) or len(wps) < 2:
            raise ScenarioFileError(path, "route.waypoints", wps, "needs at least 2 waypoints")
        wps = tuple(vector_field(path, {"w": w}, "w", f"route.waypoints[{i}]")
                    for i, w in enumerate(wps))
        tfs = route.get("tf_sched")
        if not isinstance(tfs, list) or len(tfs) != len(wps) - 1:
            raise ScenarioFileError(path, "route.tf_sched", tfs, "needs one duration per leg")
        tfs = tuple(
            number_field(path, {"t": t}, "t", f"route.tf_sched[{i}]", positive=True)
            for i, t in enumerate(tfs)
        )
        hover = route.get("hover_at", [])
        if not isinstance(hover, list) or not all(
            isinstance(h, int) and 0 <= h < len(wps) for h in hover
        ):
            raise ScenarioFileError(path, "route.hover_at", hover, "must list waypoint indices")
        route_spec = Route(waypoints=wps, tf_sched=tfs, hover_at=tuple(hover))
    avoid_leg = data.get("avoid_leg", 0)
    if not isinstance(avoid_leg, int) or (
            route_spec and not 0 <= avoid_leg < len(route_spec.tf_sched)):
        raise ScenarioFileError(path, "avoid_leg", avoid_leg, "must index a leg of the route")
    detect = sensing.get("detect_time") if sensing else None
    if detect is not None:
        detect = number_field(path, sensing, "detect_time", "sensing.detect_time", nonneg=True)
    return Scenario(
        name=text_field(path, data, "name", "name", path.stem),
        description=text_field(path, data, "description", "description", ""),
        room=room,
        start=vector_field(path, leg, "start", "leg.start"),
        end=vector_field(path, leg, "end", "leg.end"),
        tf_sched=number_field(path, leg, "tf_sched", "leg.tf_sched", positive=True),
        v_start=(vector_field(path, leg, "v_start", "leg.v_start", default=None)
                 if "v_start" in leg else None),
        v_end=(vector_field(path, leg, "v_end", "leg.v_end", default=None)
               if "v_end" in leg else None),
        v_max=number_field(path, limits, "v_max", "limits.v_max", positive=True),
        a_max=number_field(path, limits, "a_max", "limits.a_max", positive=True),
        a=number_field(path, weights, "a", "weights.a", default=1.0, nonneg=True),
        b=number_field(path, weights, "b", "weights.b", default=0.0, nonneg=True),
        horizontal_only=horizontal,
        obstacles=tuple(obstacle_spec(path, i, o) for i, o in enumerate(obstacles)),
        sensing=sensing_spec(path, sensing),
        route=route_spec,
        avoid_leg=avoid_leg,
        detect_time=detect,
        path=str(path),
    )


def load_scenario(path: str | Path) -> Scenario:
    """Reads and validates a scenario file (and the room file it names)."""
    path = Path(path)
    if not path.exists() and not path.suffix and (SCENARIO_DIR / f"{path}.toml").exists():
        path = SCENARIO_DIR / f"{path}.toml"
    return parse_scenario(load_toml(path), path)


PAPER_CASES = (
    "hall_static",
    "hall_perpendicular",
    "hall_colinear",
    "hall_oblique",
    "mti_vertical",
    "mti_curved",
)


def paper_scenarios() -> list[Scenario]:
    """The six study cases of the paper, as shipped in ``scenarios/``."""
    return [load_scenario(SCENARIO_DIR / f"{name}.toml") for name in PAPER_CASES]
