"""Fleet scenario files (TOML): several UAVs, each with its own route, in one room with people.

A fleet scenario file::

    name = "corridor_head_on"
    description = "Two UAVs fly head-on along a corridor."
    room = "../rooms/corridor.toml"   # relative to this file
    horizontal_only = true
    margin = 0.2                      # metres added to r_i + r_j between two UAVs

    [limits]                          # optional fleet-wide defaults of every [[uav]]
    v_max = 2.0                       # m/s
    a_max = 1.0                       # m/s^2

    [weights]                         # optional fleet-wide defaults (a: time, b: schedule)
    a = 1.0
    b = 0.0

    [[uav]]
    name = "west"
    waypoints = [[2.0, 1.5, 1.5], [17.0, 1.5, 1.5]]   # metres
    tf_sched = [12.0]                 # seconds, one per leg
    radius = 0.3                      # metres (default 0.3)
    start_delay = 0.0                 # seconds on the fleet clock before its first leg
    hover_at = []                     # waypoint indices where the UAV stops (v = 0)
    # v_max, a_max, a, b here override [limits] / [weights]

    [[obstacle]]                      # people, exactly as in a single-UAV scenario, but on
    name = "walker"                   # the FLEET clock: t = 0 when the fleet starts
    position = [7.0, 0.8, 1.2]
    velocity = [0.0, 0.9, 0.0]

Clock convention: the fleet clock starts at 0; UAV ``i`` waits (hovering) at its first waypoint
until ``start_delay`` and then flies its legs back to back, leg ``k`` starting at
``start_delay + sum(tf_sched[:k])``. A hover waypoint costs no extra time in the schedule: the
UAV arrives there at rest and leaves at once (the stop is a boundary condition, not a pause).
The first and the last waypoint of every route are always hovers; a waypoint listed in
``hover_at`` is flown to and from at rest; every other waypoint is passed with a free velocity.

The people's polynomials are on the fleet clock; :meth:`FleetScenario.members` gives every UAV
the people's motion on its own maneuver clock (t = 0 at the start of its leg) with
:func:`obstacle_coeffs_at` (an exact binomial shift of the polynomial).

Keys are strict (see :func:`~jaxavoid.world.scenario.check_keys`) and every error is a
:class:`~jaxavoid.errors.ScenarioFileError` naming the field, e.g. ``uav[2].radius``.
Units: metres, seconds, m/s, m/s^2.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ..errors import FleetError, ScenarioFileError
from ..fleet.members import FleetMember
from ..problem import Config, make_leg, make_obstacles, make_problem
from ..validate import check_problem
from .fields import load_toml, number_field, table_field, text_field, vector_field
from .route import inflated_boxes
from .scenario import (
    SCENARIO_DIR,
    ObstacleSpec,
    RoomSpec,
    SensingSpec,
    check_keys,
    named_room,
    obstacle_spec,
    sensing_spec,
)

FLEET_DIR = SCENARIO_DIR / "fleet"
MIN_UAVS, MAX_UAVS = 2, 8
FLEET_KEYS = ("name", "description", "room", "horizontal_only", "margin", "limits", "weights",
              "sensing", "uav", "obstacle")
FLEET_TABLE_KEYS = {
    "limits": ("v_max", "a_max"),
    "weights": ("a", "b"),
    "sensing": ("rate_hz", "window_s", "sigma", "range_m"),
}
UAV_KEYS = ("name", "waypoints", "tf_sched", "v_max", "a_max", "radius", "start_delay",
            "hover_at", "a", "b")
SPEED_TOL = 1e-9
"""Relative tolerance of the scheduled-speed check (a leg scheduled at exactly ``v_max``)."""


@dataclasses.dataclass(frozen=True)
class UavSpec:
    """One UAV of a fleet scenario.

    Attributes:
      name: unique label.
      waypoints: ``((x, y, z), ...)`` metres, at least two.
      tf_sched: scheduled duration of each leg, seconds (``len(waypoints) - 1`` of them).
      v_max: speed limit, m/s. a_max: acceleration limit, m/s^2.
      radius: the UAV's radius, metres.
      start_delay: fleet-clock time its first leg starts, seconds (it hovers at its first
        waypoint before).
      hover_at: indices of the waypoints it reaches and leaves at rest (the first and last
        waypoints are always at rest).
      a, b: objective weights (time, schedule) of its problems.
    """

    name: str
    waypoints: tuple
    tf_sched: tuple
    v_max: float
    a_max: float
    radius: float = 0.3
    start_delay: float = 0.0
    hover_at: tuple = ()
    a: float = 1.0
    b: float = 0.0

    @property
    def legs(self) -> int:
        """Number of legs of its route."""
        return len(self.tf_sched)

    def at_rest(self, waypoint: int) -> bool:
        """Whether the UAV is at rest (velocity 0) at waypoint index ``waypoint``."""
        last = len(self.waypoints) - 1
        return waypoint in (0, last) or waypoint in self.hover_at

    def leg_start_times(self) -> tuple[float, ...]:
        """Fleet-clock start time of each leg, seconds: ``start_delay + sum(tf_sched[:k])``
        (hover waypoints add no time)."""
        return tuple(self.start_delay + float(x)
                     for x in np.concatenate([[0.0], np.cumsum(self.tf_sched)[:-1]]))


@dataclasses.dataclass(frozen=True)
class FleetScenario:
    """A fleet scenario file's content.

    Attributes:
      name, description: labels.
      room: the room (:class:`~jaxavoid.world.scenario.RoomSpec`).
      horizontal_only: whether every UAV flies at constant height.
      margin: metres added to ``r_i + r_j`` between two UAVs.
      uavs: the UAVs (2 to 8 :class:`UavSpec`).
      obstacles: the people (:class:`~jaxavoid.world.scenario.ObstacleSpec`), fleet clock.
      sensing: sensing settings shared by the UAVs.
      path: the file it was read from.
    """

    name: str
    description: str
    room: RoomSpec
    horizontal_only: bool
    uavs: tuple
    obstacles: tuple = ()
    margin: float = 0.2
    sensing: SensingSpec = SensingSpec()
    path: str = ""

    @property
    def max_legs(self) -> int:
        """Number of legs of the longest route."""
        return max(u.legs for u in self.uavs)

    def leg_start_times(self) -> tuple[tuple[float, ...], ...]:
        """For each UAV the fleet-clock start time of each of its legs, seconds.

        Leg ``k`` of a UAV starts at ``start_delay + sum(tf_sched[:k])``: a hover waypoint
        costs no extra time in the schedule.
        """
        return tuple(u.leg_start_times() for u in self.uavs)

    def config(self, nstep: int = 50, **kw: Any) -> Config:
        """Static configuration at ``nstep`` collocation points (``kw`` go to
        :class:`~jaxavoid.problem.Config`)."""
        return Config(nstep=nstep, horizontal_only=self.horizontal_only, **kw)

    def members(self, leg: int = 0, config: Config | None = None,
                dtype: npt.DTypeLike = "float64") -> list[FleetMember]:
        """Every UAV's leg ``leg`` (its last leg if it has fewer) as a :class:`FleetMember`.

        Each member's problem holds the room, its leg (at rest at a waypoint where
        :meth:`UavSpec.at_rest`, free velocity elsewhere), its limits and weights, and the
        people on its own maneuver clock (t = 0 at its leg's fleet-clock start time, seconds):
        the motion segment active then, shifted exactly (:func:`obstacle_coeffs_at`). All
        members have arrays of the same shapes, so they batch. With ``config`` every problem
        is checked with :func:`~jaxavoid.validate.check_problem` (raising
        :class:`~jaxavoid.errors.InvalidProblemError`).

        The fleet planner takes every member as waiting at its leg's start before its
        ``start_time``; for ``leg > 0`` the UAV is really still flying its earlier legs then,
        so those waits are extra (conservative) obstacles for the others.
        """
        if isinstance(leg, bool) or not isinstance(leg, int) or not 0 <= leg < self.max_legs:
            raise FleetError("leg", leg, f"must be an integer in [0, {self.max_legs - 1}]")
        room = self.room.to_room(dtype=dtype)
        width = max([3] + [len(o.coeffs[0]) for o in self.obstacles])
        out = []
        for uav in self.uavs:
            k = min(leg, uav.legs - 1)
            t0 = uav.leg_start_times()[k]
            coeffs = [_pad(obstacle_coeffs_at(o, t0), width) for o in self.obstacles]
            obstacles = make_obstacles(coeffs, [o.d_safety for o in self.obstacles],
                                       dtype=dtype)
            rest = np.zeros(3)
            problem = make_problem(
                room,
                make_leg(uav.waypoints[k], uav.waypoints[k + 1], uav.tf_sched[k],
                         v_start=rest if uav.at_rest(k) else None,
                         v_end=rest if uav.at_rest(k + 1) else None, dtype=dtype),
                v_max=uav.v_max, a_max=uav.a_max, a=uav.a, b=uav.b, obstacles=obstacles,
                dtype=dtype)
            if config is not None:
                check_problem(problem, config)
            out.append(FleetMember(problem, start_time=t0, radius=uav.radius, name=uav.name))
        return out


def _pad(coeffs: np.ndarray, width: int) -> np.ndarray:
    out = np.zeros((coeffs.shape[0], width))
    out[:, : coeffs.shape[1]] = coeffs
    return out


def shift_polynomial(coeffs: npt.ArrayLike, t0: float) -> np.ndarray:
    """Coefficients of ``q(tau) = p(tau + t0)``, exactly (binomial expansion), numpy.

    Args:
      coeffs: ``(..., D)`` coefficients of ``p(t)``, lowest order first (t in seconds).
      t0: the shift, seconds: ``tau = t - t0``, so ``q(0) = p(t0)``.

    Returns:
      ``(..., D)`` coefficients of ``q``: ``q_j = sum_{k >= j} C(k, j) t0^(k - j) p_k``.
    """
    c = np.asarray(coeffs, dtype=float)
    d = c.shape[-1]
    m = np.zeros((d, d))
    for k in range(d):
        for j in range(k + 1):
            m[j, k] = math.comb(k, j) * float(t0) ** (k - j)
    return c @ m.T


def obstacle_coeffs_at(obstacle: ObstacleSpec, t0: float) -> np.ndarray:
    """The ``(3, D)`` polynomial of the motion segment active at fleet-clock time ``t0``
    (seconds), on the clock of a leg starting then (tau = t - t0, metres).

    Before the first change this is the file's polynomial shifted by ``t0``; from a change at
    ``tc <= t0`` on it is ``p(tc) + v (t - tc) + a (t - tc)^2 / 2`` shifted by ``t0 - tc``
    (``D = 3``). Like a single-UAV scenario, a later change is not predicted.
    """
    active = [c for c in obstacle.changes if c.time <= t0]
    if not active:
        return shift_polynomial(np.asarray(obstacle.coeffs, dtype=float), t0)
    change = active[-1]
    p0 = obstacle.position(np.array([change.time]))[0]
    local = np.stack([p0, np.asarray(change.velocity, float),
                      0.5 * np.asarray(change.acceleration, float)], axis=1)
    return shift_polynomial(local, t0 - change.time)


def is_fleet_scenario(data: dict) -> bool:
    """Whether a parsed TOML document is a fleet scenario (it has ``[[uav]]`` tables)."""
    return isinstance(data, dict) and "uav" in data


def _bool(path: Path, data: dict, key: str) -> bool:
    value = data.get(key, False)
    if not isinstance(value, bool):
        raise ScenarioFileError(path, key, value, "must be true or false")
    return value


def _uav_waypoints(path: Path, uav: dict, field: str) -> tuple:
    wps = uav.get("waypoints")
    if not isinstance(wps, list) or len(wps) < 2:
        raise ScenarioFileError(path, f"{field}.waypoints", wps, "needs at least 2 waypoints")
    wps = tuple(vector_field(path, {"w": w}, "w", f"{field}.waypoints[{k}]")
                for k, w in enumerate(wps))
    for k in range(len(wps) - 1):
        if np.linalg.norm(np.subtract(wps[k + 1], wps[k])) < 1e-6:
            raise ScenarioFileError(path, f"{field}.waypoints[{k + 1}]", list(wps[k + 1]),
                                    f"leg {k} has zero length (equals waypoint {k})")
    return wps


def _uav_schedule(path: Path, uav: dict, field: str, wps: tuple, v_max: float) -> tuple:
    tfs = uav.get("tf_sched")
    if not isinstance(tfs, list) or len(tfs) != len(wps) - 1:
        raise ScenarioFileError(path, f"{field}.tf_sched", tfs,
                                f"needs one duration per leg ({len(wps) - 1}), seconds")
    tfs = tuple(number_field(path, {"t": t}, "t", f"{field}.tf_sched[{k}]", positive=True)
                for k, t in enumerate(tfs))
    for k, tf in enumerate(tfs):
        length = float(np.linalg.norm(np.subtract(wps[k + 1], wps[k])))
        if length / tf > v_max * (1 + SPEED_TOL):
            raise ScenarioFileError(
                path, f"{field}.tf_sched[{k}]", tf,
                f"scheduled speed {length / tf:.3f} m/s over the {length:.3f} m leg exceeds "
                f"v_max = {v_max} m/s (needs tf_sched >= {length / v_max:.3f} s)")
    return tfs


def _uav(path: Path, i: int, uav: Any, limits: dict, weights: dict) -> UavSpec:
    """One ``[[uav]]`` table; ``limits``/``weights`` are the fleet-wide defaults."""
    field = f"uav[{i}]"
    if not isinstance(uav, dict):
        raise ScenarioFileError(path, field, uav, "must be a table [[uav]]")
    check_keys(path, uav, UAV_KEYS, field)
    wps = _uav_waypoints(path, uav, field)
    for key in ("v_max", "a_max"):
        if key not in uav and key not in limits:
            raise ScenarioFileError(path, f"{field}.{key}", None,
                                    "is required (here or in [limits])")
    v_max = number_field(path, uav, "v_max", f"{field}.v_max", default=limits.get("v_max"),
                    positive=True)
    hover = uav.get("hover_at", [])
    if not isinstance(hover, list) or not all(
        isinstance(h, int) and not isinstance(h, bool) and 0 <= h < len(wps) for h in hover
    ):
        raise ScenarioFileError(path, f"{field}.hover_at", hover,
                                f"must list waypoint indices (0 to {len(wps) - 1})")
    return UavSpec(
        name=text_field(path, uav, "name", f"{field}.name", f"uav{i}"),
        waypoints=wps,
        tf_sched=_uav_schedule(path, uav, field, wps, v_max),
        v_max=v_max,
        a_max=number_field(path, uav, "a_max", f"{field}.a_max", default=limits.get("a_max"),
                      positive=True),
        radius=number_field(path, uav, "radius", f"{field}.radius", default=0.3, positive=True),
        start_delay=number_field(path, uav, "start_delay", f"{field}.start_delay", default=0.0,
                            nonneg=True),
        hover_at=tuple(sorted(set(hover))),
        a=number_field(path, uav, "a", f"{field}.a", default=weights.get("a", 1.0), nonneg=True),
        b=number_field(path, uav, "b", f"{field}.b", default=weights.get("b", 0.0), nonneg=True),
    )


def _check_waypoints_in_room(path: Path, room: RoomSpec, uavs: tuple) -> None:
    """Every waypoint in the height band ``[0, h_max]`` and outside every inflated prism
    (open boxes, as :func:`~jaxavoid.validate.check_problem` tests end points)."""
    lo, hi = inflated_boxes(room)
    for i, uav in enumerate(uavs):
        for k, w in enumerate(uav.waypoints):
            field = f"uav[{i}].waypoints[{k}]"
            if not 0.0 <= w[2] <= room.h_max:
                raise ScenarioFileError(path, field, list(w),
                                        f"height outside the band [0, h_max = {room.h_max}] m")
            inside = np.all((np.asarray(w) > lo) & (np.asarray(w) < hi), axis=1)
            if inside.any():
                j = int(np.argmax(inside))
                p = room.prisms[j]
                raise ScenarioFileError(
                    path, field, list(w),
                    f"inside prism {j} {p.name!r} inflated by the clearance {room.clearance} m "
                    f"(centre {list(p.center)}, half {list(p.half)})")


def _check_separations(path: Path, uavs: tuple, margin: float) -> None:
    """Distinct names; start points (where the UAVs wait) and end points (where they hover
    for good) pairwise at least ``r_i + r_j + margin`` apart, metres."""
    seen: dict[str, int] = {}
    for j, uav in enumerate(uavs):
        if uav.name in seen:
            raise ScenarioFileError(path, f"uav[{j}].name", uav.name,
                                    f"is also the name of uav[{seen[uav.name]}]")
        seen[uav.name] = j
    for which, what in ((0, "start"), (-1, "end")):
        for j, uj in enumerate(uavs):
            for i, ui in enumerate(uavs[:j]):
                need = ui.radius + uj.radius + margin
                dist = float(np.linalg.norm(np.subtract(uj.waypoints[which], ui.waypoints[which])))
                if dist < need:
                    k = len(uj.waypoints) - 1 if which == -1 else 0
                    raise ScenarioFileError(
                        path, f"uav[{j}].waypoints[{k}]", list(uj.waypoints[which]),
                        f"{what} point {dist:.3f} m from uav[{i}]'s ({ui.name!r}); needs "
                        f"r_i + r_j + margin = {need:.3f} m")


def _uav_list(path: Path, data: dict) -> list:
    uavs = data.get("uav")
    if not isinstance(uavs, list):
        raise ScenarioFileError(path, "uav", uavs, "must be an array of tables [[uav]]")
    if not MIN_UAVS <= len(uavs) <= MAX_UAVS:
        raise ScenarioFileError(path, "uav", len(uavs),
                                f"needs {MIN_UAVS} to {MAX_UAVS} UAVs ([[uav]] tables)")
    return uavs


def parse_fleet_scenario(data: dict, path: str | Path = "<fleet scenario>",
                         room: RoomSpec | None = None) -> FleetScenario:
    """Validates a parsed fleet scenario document; ``room`` overrides its ``room`` file.

    Unknown keys are errors; every bad field raises :class:`~jaxavoid.errors.ScenarioFileError`
    naming it (``uav[2].radius``): 2 to 8 UAVs with distinct names, every waypoint in the
    height band and outside every inflated prism, scheduled speeds at most ``v_max``, start
    points and end points pairwise at least ``r_i + r_j + margin`` apart (metres).
    """
    path = Path(path)
    if not isinstance(data, dict):
        raise ScenarioFileError(path, None, None, "must be a TOML table")
    check_keys(path, data, FLEET_KEYS)
    tables = {}
    for key, allowed in FLEET_TABLE_KEYS.items():
        tables[key] = table_field(path, data, key, key, required=False)
        check_keys(path, tables[key], allowed, key)
    limits = {key: number_field(path, tables["limits"], key, f"limits.{key}", positive=True)
              for key in ("v_max", "a_max") if key in tables["limits"]}
    weights = {key: number_field(path, tables["weights"], key, f"weights.{key}", nonneg=True)
               for key in ("a", "b") if key in tables["weights"]}
    uav_tables = _uav_list(path, data)  # before the room: a count error needs no room file
    if room is None:
        room = named_room(path, data.get("room"))
    margin = number_field(path, data, "margin", "margin", default=0.2, nonneg=True)
    uavs = tuple(_uav(path, i, u, limits, weights) for i, u in enumerate(uav_tables))
    _check_separations(path, uavs, margin)
    _check_waypoints_in_room(path, room, uavs)
    obstacles = data.get("obstacle", [])
    if not isinstance(obstacles, list):
        raise ScenarioFileError(path, "obstacle", obstacles,
                                "must be an array of tables [[obstacle]]")
    return FleetScenario(
        name=text_field(path, data, "name", "name", path.stem),
        description=text_field(path, data, "description", "description", ""),
        room=room,
        horizontal_only=_bool(path, data, "horizontal_only"),
        uavs=uavs,
        obstacles=tuple(obstacle_spec(path, i, o) for i, o in enumerate(obstacles)),
        margin=margin,
        sensing=sensing_spec(path, tables["sensing"]),
        path=str(path),
    )


def load_fleet_scenario(path: str | Path) -> FleetScenario:
    """Reads and validates a fleet scenario file (and the room file it names); a bare name
    such as ``"corridor_head_on"`` is looked up in ``scenarios/fleet/``."""
    path = Path(path)
    if not path.exists() and not path.suffix and (FLEET_DIR / f"{path}.toml").exists():
        path = FLEET_DIR / f"{path}.toml"
    return parse_fleet_scenario(load_toml(path), path)


def fleet_scenario_names() -> list[str]:
    """The names of the fleet scenarios shipped in ``scenarios/fleet/``, sorted."""
    return sorted(p.stem for p in FLEET_DIR.glob("*.toml"))
