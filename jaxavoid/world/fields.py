"""Typed fields of the project's TOML documents (scenarios, rooms, fleets).

Every reader takes the file's ``path`` and the ``field`` name to report, and raises
:class:`~jaxavoid.errors.ScenarioFileError` naming both for a missing, mistyped, non-finite
or implausible value. Files are parsed by the standard library's safe TOML loader.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import tomllib

from ..errors import ScenarioFileError


def load_toml(path: str | Path) -> dict:
    """A TOML file parsed by the standard library's safe loader; :class:`ScenarioFileError`
    for a missing, unreadable or invalid file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ScenarioFileError(path, None, None, "file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioFileError(path, None, None, f"not valid TOML ({e})") from None
    except OSError as e:
        raise ScenarioFileError(path, None, None, f"cannot be read ({e})") from None


MAX_MAGNITUDE = 1e6
"""Largest magnitude a number in a room or scenario file may have (metres, seconds, m/s):
anything larger is a typo, not a building."""


def text_field(path: str | Path, table: dict, key: str, field: str, default: Any) -> str:
    """``table[key]`` (or ``default``) as a string; the error names ``field``."""
    value = table.get(key, default)
    if not isinstance(value, str):
        raise ScenarioFileError(path, field, value, "must be a string")
    return value


def check_plausible(path: str | Path, field: str, value: float) -> None:
    """Raises for a magnitude above :data:`MAX_MAGNITUDE` (a typo, not a building)."""
    if abs(value) > MAX_MAGNITUDE:
        raise ScenarioFileError(path, field, value,
                                f"is implausibly large (more than {MAX_MAGNITUDE:g} in "
                                "metres, seconds or m/s)")


def number_field(path: str | Path, table: dict, key: str, field: str, *,
                 default: float | None = None, positive: bool = False,
                 nonneg: bool = False) -> float:
    """``table[key]`` as a finite, plausible number (``default`` when absent, required when
    that is None), optionally > 0 or >= 0; the error names ``field``."""
    if key not in table:
        if default is None:
            raise ScenarioFileError(path, field, None, "is required")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioFileError(path, field, value, "must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioFileError(path, field, value, "must be finite")
    check_plausible(path, field, value)
    if positive and value <= 0:
        raise ScenarioFileError(path, field, value, "must be > 0")
    if nonneg and value < 0:
        raise ScenarioFileError(path, field, value, "must be >= 0")
    return value


def vector_field(path: str | Path, table: dict, key: str, field: str, *,
                 default: tuple | None = None, size: int = 3,
                 nonneg: bool = False) -> tuple:
    """``table[key]`` as a tuple of ``size`` finite, plausible numbers (``default`` when
    absent, required when that is None); the error names ``field``."""
    if key not in table:
        if default is None:
            raise ScenarioFileError(path, field, None, "is required")
        return default
    value = table[key]
    ok = isinstance(value, list) and len(value) == size
    ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if not ok:
        raise ScenarioFileError(path, field, value, f"must be a list of {size} numbers")
    value = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in value):
        raise ScenarioFileError(path, field, list(value), "must be finite")
    for v in value:
        check_plausible(path, field, v)
    if nonneg and any(v < 0 for v in value):
        raise ScenarioFileError(path, field, list(value), "must be >= 0 (half sizes)")
    return value


def table_field(path: str | Path, data: dict, key: str, field: str,
                required: bool = True) -> dict:
    """The sub-table ``data[key]`` (``{}`` when absent and not required)."""
    value = data.get(key)
    if value is None:
        if required:
            raise ScenarioFileError(path, field, None, "table is required")
        return {}
    if not isinstance(value, dict):
        raise ScenarioFileError(path, field, value, "must be a table")
    return value
