"""The outcome of a mission: :class:`MissionResult`, its JSON report, and how it is scored.

The flown path is scored against the ground truth in continuous time: the true minimum distance
to every obstacle (:func:`obstacle_summaries`), the clearance to every prism
(:func:`prism_summaries`) and, per leg of the route, the deviations from the straight leg and
the speeds (:func:`leg_summaries`). Units are metres and seconds. Options are annotated
``object`` (a :class:`~jaxavoid.mission.MissionOptions`, defined in :mod:`.runner`, which
imports this module).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..problem import Config
from ..world.path import Path
from ..world.scenario import Route, Scenario
from .geometry import lateral_deviation, prism_distances, true_min_distance, vertical_deviation
from .log import MissionLog, json_ready


@dataclasses.dataclass
class MissionResult:
    """What :func:`~jaxavoid.mission.run_mission` returns (see :meth:`report` for the JSON form).

    Attributes:
      scenario, options: what was flown (``options`` a :class:`~jaxavoid.mission.MissionOptions`).
      status: ``"completed"``, ``"aborted"`` or ``"timeout"``.
      events, solves, conflicts, plans: the mission's records (see
        :class:`~jaxavoid.mission.log.MissionLog`).
      path: the flown path (mission time). t_origin: mission time of the maneuver's t = 0, s.
      legs, obstacle_distances, prism_distances: the scores (see the module docstring).
      wall_time: seconds the simulation took. config: the NLP's static configuration.
      dynamics: with a simulated UAV, its flight figures (tracking error, tilt, thrust,
        contacts; :func:`~jaxavoid.dynamics.flight_report`) and the plans' own clearances
        (``planned_obstacles``, ``planned_prisms``); else None. planned: with a simulated
        UAV, the plans as flown by a kinematic UAV (what an autopilot is given); else None.
      flight: with a simulated UAV, its time series per control step (``times`` s,
        ``positions``, ``velocities``, ``planned`` ``(n, 3)``, ``tilts`` rad, ``thrusts`` N,
        ``saturated``, ``tracking_errors`` m); else None.
    """

    scenario: Scenario
    options: object
    status: str
    events: list
    solves: list
    path: Path
    t_origin: float
    legs: list
    obstacle_distances: list
    prism_distances: list
    conflicts: list
    plans: list
    wall_time: float
    config: Config
    dynamics: dict | None = None
    planned: Path | None = None
    flight: dict | None = None

    @property
    def plan_path(self) -> Path:
        """The path to give an autopilot: the plans (with a simulated UAV), else the flown
        path (the kinematic UAV flies its plans exactly)."""
        return self.path if self.planned is None else self.planned

    @property
    def completed(self) -> bool:
        """The route was flown to its last waypoint."""
        return self.status == "completed"

    @property
    def min_obstacle_distance(self) -> float:
        """Smallest true centre distance to any obstacle, m (inf without obstacles)."""
        return min((d["min_distance"] for d in self.obstacle_distances), default=math.inf)

    @property
    def safe(self) -> bool:
        """No true distance below the scenario's safety distance, no prism penetrated and, with
        a simulated UAV, no contact."""
        ok_obs = all(d["min_distance"] >= d["d_safety_spec"] - 1e-6
                     for d in self.obstacle_distances)
        ok_prism = all(p["min_clearance_distance"] >= -1e-6 for p in self.prism_distances
                       if p["counts"])
        no_contact = self.dynamics is None or not self.dynamics["contacts"]
        return ok_obs and ok_prism and no_contact

    def avoidance_leg(self) -> dict | None:
        """The summary of the scenario's avoidance leg (``scenario.avoid_leg``)."""
        for leg in self.legs:
            if leg["index"] == self.scenario.avoid_leg:
                return leg
        return None

    def obstacle_position(self, k: int, T: ArrayLike) -> np.ndarray:
        """Ground truth centre ``(n, 3)`` m of obstacle ``k`` at mission times ``T`` ``(n,)`` s."""
        return self.scenario.obstacles[k].position(np.atleast_1d(T) - self.t_origin)

    def report(self) -> dict:
        """The JSON-ready report: settings, outcome, legs, solves, events and distances."""
        sc = self.scenario
        return json_ready({
            "scenario": sc.name,
            "description": sc.description,
            "status": self.status,
            "safe": self.safe,
            "weights": {"a": weight(self.options.a, sc.a), "b": weight(self.options.b, sc.b)},
            "nstep": self.options.nstep,
            "horizontal_only": sc.horizontal_only,
            "t_origin": self.t_origin,
            "mission_time": self.path.end - self.path.start,
            "t_end": self.path.end,
            "final_position": self.path.positions[-1].tolist(),
            "wall_time_s": self.wall_time,
            "avoidance_leg": self.avoidance_leg(),
            "legs": self.legs,
            "solves": self.solves,
            "events": self.events,
            "obstacles": self.obstacle_distances,
            "prisms": self.prism_distances,
            "options": options_dict(self.options),
            "dynamics": self.dynamics,
        })


def weight(option: float | None, default: float) -> float:
    """A cost weight: the option when given, else the scenario's."""
    return float(default if option is None else option)


def options_dict(options: object) -> dict:
    """Mission options as plain JSON values (nested safety and solver settings included)."""
    d = dataclasses.asdict(options)
    d["safety"] = dict(options.safety._asdict())
    d["solver"] = None if options.solver is None else dataclasses.asdict(options.solver)
    return d


def obstacle_summaries(scenario: Scenario, path: Path, t_origin: float,
                       log: MissionLog) -> list[dict]:
    """Per obstacle: the true minimum distance of ``path``, when and where, and the check."""
    out = []
    assigned_by = {}
    for e in log.events_of("track_fit"):
        for f in e["tracks"]:
            assigned_by.setdefault(f["obstacle"], []).append(f["d_safety"])
    for spec in scenario.obstacles:
        breaks = [c.time + t_origin for c in spec.changes]
        d, t = true_min_distance(path, lambda T, s=spec: s.position(T - t_origin), breaks)
        assigned = assigned_by.get(spec.name, [])
        out.append({
            "obstacle": spec.name, "min_distance": d, "time": t,
            "d_safety_spec": spec.d_safety,
            "d_safety_assigned_max": max(assigned) if assigned else None,
            "ok": d >= spec.d_safety - 1e-6,
            "uav_position": path.at(t)[0].tolist(),
            "obstacle_position": spec.position(np.array([t - t_origin]))[0].tolist(),
        })
    return json_ready(out)


def prism_summaries(scenario: Scenario, path: Path, centers: np.ndarray,
                    halves: np.ndarray) -> list[dict]:
    """Per prism ``(P, 3)`` boxes: the path's distance to it and to it grown by the clearance."""
    if not len(centers):
        return []
    clearance = scenario.room.clearance
    raw, infl = prism_distances(path, centers, halves, clearance)
    top = centers[:, 2] + halves[:, 2] + clearance
    return json_ready([{
        "prism": p.name, "min_distance": float(raw[j]),
        "min_clearance_distance": float(infl[j]),
        "counts": True,
        "ok": bool(infl[j] >= -1e-6),
        "inflated_top": float(top[j]),
    } for j, p in enumerate(scenario.room.prisms)])


def leg_summaries(scenario: Scenario, route: Route, waypoints: Sequence[np.ndarray], path: Path,
                  t_origin: float, leg_start: dict, log: MissionLog) -> list[dict]:
    """Per leg started (``leg_start``: index to mission time, s): times, deviations, speeds."""
    out = []
    reached = {e["waypoint"]: e["time"] for e in log.events_of("waypoint_reached")}
    for i, t0 in sorted(leg_start.items()):
        t1 = reached.get(i + 1, path.end)
        seg = path.slice(t0, t1)
        a, b = waypoints[i], waypoints[i + 1]
        out.append({
            "index": i, "from": a.tolist(), "to": b.tolist(), "t_start": t0, "t_end": t1,
            "completed": (i + 1) in reached,
            "duration": t1 - t0, "tf_sched": route.tf_sched[i],
            "max_lateral_deviation": float(np.max(lateral_deviation(seg.positions, a, b))),
            "max_vertical_deviation": float(np.max(vertical_deviation(seg.positions, a, b))),
            "min_vertical_deviation": float(np.min(vertical_deviation(seg.positions, a, b))),
            "max_height": float(np.max(seg.positions[:, 2])),
            "max_speed": float(np.max(seg.speed_profile()[1], initial=0.0)),
            "avoidance_tf": (t1 - t_origin) if i == scenario.avoid_leg else None,
        })
    return out
