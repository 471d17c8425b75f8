"""Export of flown trajectories: CSV samples and QGroundControl ``.plan`` missions.

* :func:`trajectory_rows` / :func:`write_csv`: ``t, x, y, z, vx, vy, vz`` (seconds, metres, m/s;
  the header names carry the units: ``t_s, x_m, y_m, z_m, vx_m_s, vy_m_s, vz_m_s``) sampled
  along a piecewise-linear path (the velocity of the segment being flown);
* :func:`mission_waypoints`: the path's nodes as waypoints (repeated nodes of a hover merged
  into one waypoint with a hold time);
* :func:`plan_document` / :func:`write_plan`: a QGroundControl plan (``fileType "Plan"``,
  ``version 1``; PX4 or ArduPilot) whose ``mission.items`` are ``SimpleItem`` waypoints
  (``command`` 16 = MAV_CMD_NAV_WAYPOINT, ``frame`` 3 = MAV_FRAME_GLOBAL_RELATIVE_ALT, params
  ``[hold s, acceptance radius m, pass radius 0, yaw (NaN, written as null), lat, lon, alt]``),
  with ``geoFence`` (the room's outline as an inclusion polygon) and ``rallyPoints``.

The room is in local metres (x east, y north, z up); positions are converted to latitude and
longitude about a configurable home by the flat-earth approximation (metres per degree from
the WGS-84 radii of curvature at the home latitude), optionally with the room's x axis rotated
``heading_deg`` counter-clockwise from east (see :func:`local_to_geodetic`). Good to
centimetres over a building.

Safety: :func:`result_plan` and :func:`write_result_csv` refuse (:class:`UnsafeExportError`) a
mission that is not completed and safe; with ``force=True`` they write it with a warning in the
file (a ``"warning"`` key in the plan, a ``# WARNING`` first line in the CSV).
Every file is written atomically (:mod:`jaxavoid.output.files`).
"""

from __future__ import annotations

import csv
import json
import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ..errors import JaxavoidError, UnsafeExportError
from ..world.path import Path
from .files import FileName, atomic_open

if TYPE_CHECKING:
    from ..mission.summary import MissionResult
    from ..world.scenario import Scenario

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3
FIRMWARE = {"px4": 12, "ardupilot": 3}  # MAV_AUTOPILOT
MAV_CMD_NAV_WAYPOINT = 16
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_TYPE_QUADROTOR = 2
CSV_HEADER = ("t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s")
DEFAULT_HOME = (42.1699, -8.6874)  # University of Vigo campus (the paper's site), degrees


class ExportError(JaxavoidError, ValueError):
    """Bad export settings (home position, firmware, ...)."""


# ----------------------------------------------------------------------------- CSV


def trajectory_rows(path: Path, dt: float | None = 0.05) -> np.ndarray:
    """``(n, 7)`` array of ``t, x, y, z, vx, vy, vz``.

    With ``dt`` the path is sampled every ``dt`` seconds (plus its last node); with ``None`` at
    its nodes. The velocity is that of the segment starting at each time (the last row repeats
    the last segment's velocity; a hover has zero velocity).
    """
    if dt is None:
        t = np.unique(path.times)
    else:
        if not dt > 0:
            raise ExportError(f"dt = {dt!r}: must be > 0 seconds")
        t = np.arange(path.start, path.end, dt)
        t = np.unique(np.concatenate([t, [path.end]]))
    pos = path.at(t)
    vel = _forward_velocity(path, t)
    return np.concatenate([t[:, None], pos, vel], axis=1)


def _forward_velocity(path: Path, t):
    times, p = path.times, path.positions
    out = np.zeros((len(t), 3))
    if len(times) < 2:
        return out
    dt = np.diff(times)
    v = np.where(dt[:, None] > 1e-12, np.diff(p, axis=0) / np.where(dt > 1e-12, dt, 1.0)[:, None],
                 0.0)
    idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(dt) - 1)
    # a zero-length segment (junction) never carries the velocity: take the next real one
    out[:] = v[idx]
    return out


def write_csv(path: Path, file: FileName, dt: float | None = 0.05, *,
              warning: str | None = None) -> int:
    """Writes the trajectory CSV (header :data:`CSV_HEADER`, units in the names); returns the
    row count. A ``warning`` becomes a first line ``# WARNING: ...``."""
    rows = trajectory_rows(path, dt)
    with atomic_open(file, "w", newline="") as f:
        if warning:
            f.write(f"# WARNING: {warning}\n")
        w = csv.writer(f)
        w.writerow(CSV_HEADER)
        for r in rows:
            w.writerow([f"{v:.6f}" for v in r])
    return len(rows)


def export_warning(result: MissionResult, force: bool = False) -> str | None:
    """None for a completed, safe mission; else raises, or with ``force`` returns the warning.

    Raises:
      UnsafeExportError: the mission is not completed and safe and ``force`` is False.
    """
    if result.completed and result.safe:
        return None
    why = []
    if not result.completed:
        why.append(f"the mission ended {result.status!r}, not 'completed'")
    if not result.safe:
        why.append("the flown path broke a safety distance or a prism clearance (see the report)")
    reason = "; ".join(why)
    if not force:
        raise UnsafeExportError(result.status, result.safe,
                                f"{reason}: no flight plan or trajectory is written (force to "
                                f"write one anyway)")
    return f"NOT SAFE TO FLY: {reason}. Written only because it was forced."


def write_result_csv(result: MissionResult, file: FileName, dt: float | None = 0.05, *,
                     force: bool = False) -> int:
    """The path to fly of a :class:`~jaxavoid.mission.MissionResult` as CSV (its
    ``plan_path``: the plans, which a kinematic UAV flies exactly; see :func:`export_warning`
    for the safety rule); returns the row count."""
    return write_csv(result.plan_path, file, dt, warning=export_warning(result, force))


# ----------------------------------------------------------------------------- geodesy


def check_home(home_lat: float, home_lon: float) -> tuple[float, float]:
    """The home position as floats, degrees; raises :class:`ExportError` when out of range."""
    lat0, lon0 = float(home_lat), float(home_lon)
    if not (-90.0 < lat0 < 90.0) or not math.isfinite(lat0):
        raise ExportError(f"home_lat = {home_lat!r}: must lie in (-90, 90) degrees")
    if not (-180.0 <= lon0 <= 180.0) or not math.isfinite(lon0):
        raise ExportError(f"home_lon = {home_lon!r}: must lie in [-180, 180] degrees")
    return lat0, lon0


def parse_home(text: str) -> tuple[float, float]:
    """``"LAT,LON"`` (degrees) to a checked ``(lat, lon)``; raises :class:`ExportError`."""
    try:
        lat, lon = (float(v) for v in str(text).split(","))
    except ValueError:
        raise ExportError(f"--home = {text!r}: expected LAT,LON in degrees, e.g. "
                          f"{DEFAULT_HOME[0]},{DEFAULT_HOME[1]}") from None
    return check_home(lat, lon)


def local_to_geodetic(xyz: npt.ArrayLike, home_lat: float, home_lon: float,
                      home_alt: float = 0.0, heading_deg: float = 0.0) -> np.ndarray:
    """Local metres to ``(lat, lon, alt)`` degrees/metres (flat earth about the home).

    ``heading_deg`` rotates the room: its x axis points ``heading_deg`` degrees counter-clockwise
    from east (0: x east, y north). ``alt`` is ``home_alt + z`` (relative to home).
    """
    lat0, lon0 = check_home(home_lat, home_lon)
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    h = math.radians(heading_deg)
    east = math.cos(h) * xyz[:, 0] - math.sin(h) * xyz[:, 1]
    north = math.sin(h) * xyz[:, 0] + math.cos(h) * xyz[:, 1]
    phi = math.radians(lat0)
    s2 = math.sin(phi) ** 2
    r_meridian = WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * s2) ** 1.5
    r_normal = WGS84_A / math.sqrt(1 - WGS84_E2 * s2)
    lat = lat0 + np.degrees(north / r_meridian)
    lon = lon0 + np.degrees(east / (r_normal * math.cos(phi)))
    return np.stack([lat, lon, home_alt + xyz[:, 2]], axis=1)


# ----------------------------------------------------------------------------- plan


def mission_waypoints(path: Path, min_spacing: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints ``(n, 3)`` and hold times ``(n,)`` s from a flown path's nodes.

    Consecutive nodes closer than ``min_spacing`` metres are one waypoint whose hold time is the
    time spent there (a hover).
    """
    pts, holds = [path.positions[0]], [0.0]
    t_arrive = path.times[0]
    for t, p in zip(path.times[1:], path.positions[1:]):
        if np.linalg.norm(p - pts[-1]) < min_spacing:
            holds[-1] = float(t - t_arrive)
        else:
            pts.append(p)
            holds.append(0.0)
            t_arrive = t
    return np.asarray(pts), np.asarray(holds)


def plan_document(waypoints: npt.ArrayLike, *, home_lat: float, home_lon: float,
                  home_alt: float = 0.0, heading_deg: float = 0.0,
                  holds: npt.ArrayLike | None = None, acceptance_radius: float = 0.2,
                  firmware: str = "px4", cruise_speed: float = 2.0, hover_speed: float = 2.0,
                  fence: npt.ArrayLike | None = None) -> dict:
    """A QGroundControl plan (dict) flying ``waypoints`` ``(n, 3)`` local metres in order.

    Args:
      holds: ``(n,)`` hold times at the waypoints, s (default 0).
      acceptance_radius: metres (param 2 of each waypoint).
      firmware: ``"px4"`` or ``"ardupilot"``.
      fence: optional ``(m, 2)`` local x/y polygon written as an inclusion geofence.
    """
    if firmware not in FIRMWARE:
        raise ExportError(f"firmware = {firmware!r}: must be one of {sorted(FIRMWARE)}")
    wp = np.asarray(waypoints, float).reshape(-1, 3)
    if wp.shape[0] == 0:
        raise ExportError("waypoints: at least one waypoint is needed")
    if not np.all(np.isfinite(wp)):
        raise ExportError("waypoints: must be finite")
    if not acceptance_radius > 0:
        raise ExportError(f"acceptance_radius = {acceptance_radius!r}: must be > 0 metres")
    holds = np.zeros(len(wp)) if holds is None else np.asarray(holds, float).reshape(-1)
    geo = local_to_geodetic(wp, home_lat, home_lon, 0.0, heading_deg)
    items = []
    for i, (g, hold) in enumerate(zip(geo, holds)):
        lat, lon, alt = (float(v) for v in g)
        items.append({
            "AMSLAltAboveTerrain": None,
            "Altitude": round(alt, 3),
            "AltitudeMode": 1,
            "autoContinue": True,
            "command": MAV_CMD_NAV_WAYPOINT,
            "doJumpId": i + 1,
            "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT,
            "params": [round(float(hold), 3), float(acceptance_radius), 0, None,
                       round(lat, 9), round(lon, 9), round(alt, 3)],
            "type": "SimpleItem",
        })
    polygons = []
    if fence is not None:
        f = np.asarray(fence, float).reshape(-1, 2)
        g = local_to_geodetic(np.concatenate([f, np.zeros((len(f), 1))], axis=1), home_lat,
                              home_lon, 0.0, heading_deg)
        polygons.append({"inclusion": True, "polygon": [[round(float(a), 9), round(float(b), 9)]
                                                         for a, b, _ in g], "version": 1})
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "geoFence": {"circles": [], "polygons": polygons, "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "cruiseSpeed": float(cruise_speed),
            "firmwareType": FIRMWARE[firmware],
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": float(hover_speed),
            "items": items,
            "plannedHomePosition": [float(home_lat), float(home_lon), float(home_alt)],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "version": 2,
        },
    }


def room_outline(scenario: Scenario) -> np.ndarray | None:
    """The x/y bounding rectangle of the room's prisms (local metres), ``(4, 2)``."""
    c = np.reshape([p.center for p in scenario.room.prisms], (-1, 3))
    h = np.reshape([p.half for p in scenario.room.prisms], (-1, 3))
    if c.shape[0] == 0:
        return None
    lo, hi = (c - h).min(axis=0), (c + h).max(axis=0)
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def result_plan(result: MissionResult, *, home_lat: float = DEFAULT_HOME[0],
                home_lon: float = DEFAULT_HOME[1], home_alt: float = 0.0,
                heading_deg: float = 0.0, acceptance_radius: float = 0.2, firmware: str = "px4",
                avoidance_only: bool = False, force: bool = False) -> dict:
    """The plan of a :class:`~jaxavoid.mission.MissionResult`: the waypoints of its
    ``plan_path`` (the plans, which a kinematic UAV flies exactly).

    With ``avoidance_only`` only the avoidance leg (from the maneuver start to its arrival).
    The default home is the University of Vigo campus (the paper's site). A mission that is
    not completed and safe raises :class:`UnsafeExportError`, or with ``force`` gets a
    ``"warning"`` key (see :func:`export_warning`).
    """
    warning = export_warning(result, force)
    path = result.plan_path
    if avoidance_only:
        leg = result.avoidance_leg()
        if leg is not None:
            path = path.slice(min(result.t_origin, leg["t_end"]), leg["t_end"])
    wp, holds = mission_waypoints(path)
    doc = plan_document(wp, home_lat=home_lat, home_lon=home_lon, home_alt=home_alt,
                        heading_deg=heading_deg, holds=holds,
                        acceptance_radius=acceptance_radius, firmware=firmware,
                        cruise_speed=result.scenario.v_max, hover_speed=result.scenario.v_max,
                        fence=room_outline(result.scenario))
    if warning:
        doc = {"warning": warning, **doc}
    return doc


def write_plan(document: dict, file: FileName) -> None:
    """Writes a plan as JSON, atomically (NaN yaw already written as null)."""
    with atomic_open(file, "w") as f:
        json.dump(document, f, indent=2, allow_nan=False)
