"""Demonstrated paths from files: the flights a weight fit (:func:`fit_weights`) reproduces.

A demonstration file is CSV with a header row: ``t_s, x_m, y_m, z_m`` (seconds, metres; also
accepted without the unit suffixes: ``t, x, y, z``) as :func:`jaxavoid.output.write_csv`
exports them, other columns ignored, lines starting with ``#`` skipped. An optional ``flight``
column (any text) separates several flights in one file; without it the file is one flight.
Rows of a flight must have increasing times.

A flight may contain more than the avoidance leg (a whole mission export): :func:`leg_flight`
keeps the part from the last time the path is at the leg's start (the end of the hover there)
to the first time after it that the path reaches the leg's end, with times from the
departure. The scenario's obstacle motions are in that leg time.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

from ..errors import DemonstrationFileError

COLUMNS = {"t": ("t_s", "t"), "x": ("x_m", "x"), "y": ("y_m", "y"), "z": ("z_m", "z")}
AT_POINT_M = 0.3
"""Metres: how near the leg's start or end a sample must be to count as being there."""
SETTLED_M = 1e-3
"""Metres: samples within this of the closest approach to an end point count as at it."""


@dataclasses.dataclass(frozen=True)
class Flight:
    """One demonstrated flight: ``times (M,)`` seconds, ``points (M, 3)`` metres, its name."""

    name: str
    times: np.ndarray
    points: np.ndarray


def _column(path: Path, header: list[str], names: tuple[str, ...]) -> int:
    lowered = [h.strip().lower() for h in header]
    for name in names:
        if name in lowered:
            return lowered.index(name)
    raise DemonstrationFileError(path, "header", header, f"needs a column {' or '.join(names)}")


def _rows(path: Path) -> list[list[str]]:
    try:
        with open(path, newline="") as f:
            return [row for row in csv.reader(f)
                    if row and not row[0].lstrip().startswith("#")]
    except FileNotFoundError:
        raise DemonstrationFileError(path, None, None, "file not found") from None
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise DemonstrationFileError(path, None, None, f"cannot be read ({e})") from None


def read_flights(path: str | Path) -> list[Flight]:
    """The flights of a demonstration file, in the order they first appear."""
    path = Path(path)
    rows = _rows(path)
    if len(rows) < 3:
        raise DemonstrationFileError(path, None, None, "needs a header and at least two rows")
    header, body = rows[0], rows[1:]
    index = {key: _column(path, header, names) for key, names in COLUMNS.items()}
    lowered = [h.strip().lower() for h in header]
    flight_col = lowered.index("flight") if "flight" in lowered else None
    groups: dict[str, list[list[float]]] = {}
    for line, row in enumerate(body, start=2):
        name = row[flight_col].strip() if flight_col is not None and flight_col < len(row) else ""
        values = []
        for key in "txyz":
            try:
                value = float(row[index[key]])
            except (IndexError, ValueError):
                cell = row[index[key]] if index[key] < len(row) else None
                raise DemonstrationFileError(path, f"row {line} {header[index[key]]}", cell,
                                             "must be a number") from None
            if not np.isfinite(value):
                raise DemonstrationFileError(path, f"row {line} {header[index[key]]}", value,
                                             "must be finite")
            values.append(value)
        groups.setdefault(name, []).append(values)
    flights = []
    for name, values in groups.items():
        data = np.asarray(values, float)
        label = name or path.stem
        if len(data) < 2 or not np.all(np.diff(data[:, 0]) > 0):
            raise DemonstrationFileError(path, f"flight {label!r} t", data[:, 0].tolist()[:8],
                                         "needs at least two rows with increasing times")
        flights.append(Flight(label, data[:, 0], data[:, 1:]))
    return flights


def leg_flight(flight: Flight, start: np.ndarray, end: np.ndarray, *, source: str | Path = "",
               at_point: float = AT_POINT_M) -> Flight:
    """The part of ``flight`` that flies the leg from ``start (3,)`` to ``end (3,)`` (metres),
    with times from its departure (see the module's docstring)."""
    d_start = np.linalg.norm(flight.points - np.asarray(start, float), axis=1)
    d_end = np.linalg.norm(flight.points - np.asarray(end, float), axis=1)
    near_start, near_end = d_start <= at_point, d_end <= at_point
    arrivals = [i for i in np.flatnonzero(near_end) if np.any(near_start[:i])]
    if not arrivals:
        raise DemonstrationFileError(
            source, f"flight {flight.name!r}", None,
            f"never flies from the leg's start {np.round(start, 3).tolist()} to its end "
            f"{np.round(end, 3).tolist()} (within {at_point} m of each)")
    arrive = arrivals[0]
    last_start = int(np.flatnonzero(near_start[:arrive])[-1])
    first = last_start
    while first > 0 and near_start[first - 1]:
        first -= 1
    run = np.arange(first, last_start + 1)
    depart = int(run[d_start[run] <= d_start[run].min() + SETTLED_M][-1])
    last = arrive
    while last + 1 < len(d_end) and near_end[last + 1]:
        last += 1
    run = np.arange(arrive, last + 1)
    arrive = int(run[d_end[run] <= d_end[run].min() + SETTLED_M][0])
    keep = slice(depart, arrive + 1)
    return Flight(flight.name, flight.times[keep] - flight.times[depart], flight.points[keep])
