"""The mission's planner: warm starts for a leg's avoidance NLP, and the solve over them.

A decision that needs a maneuver hands the planner the leg from the current state, the fitted
obstacles and the predicted conflict. The planner builds the starts (:meth:`Planner.guesses`:
the remaining plan, and the scheduled line bent to the side that passes behind the obstacle,
from :func:`jaxavoid.nlp.seeds.bent_line`), solves the NLP from each, restarts nearly feasible
results, and returns the best verified plan as a :class:`~jaxavoid.world.path.Path` in mission
time (or None). Every solve is recorded in the mission's log.
"""

from __future__ import annotations

import dataclasses
import time as _time
from typing import NamedTuple

import jax
import numpy as np

from ..errors import InvalidProblemError
from ..nlp.numerics import leg_frame
from ..nlp.seeds import bent_line, straight_line
from ..perception.conflict import Conflict
from ..perception.prediction import Prediction
from ..problem import Config, Obstacles, Problem, make_leg
from ..solver import solve
from ..solver.solution import Solution, SolverOptions, Status
from ..world.path import Path
from .geometry import lateral_deviation, point_box_distance, vertical_deviation
from .log import MissionLog, json_ready

MAX_RESTARTS = 3  # restarts of a nearly feasible, not converged solve from its own result
BEND = 0.05  # metres: how far the scheduled line is bent for a start
SLOWER = 1.5  # duration factor of the slower starts
REMAINING = "remaining plan"


@dataclasses.dataclass(frozen=True)
class PlannerSettings:
    """What the planner needs to know of the mission.

    Attributes:
      config: the NLP's static configuration. template: the room's problem (weights, limits,
        prisms; empty obstacles), of which each solve replaces the leg and the obstacles.
      starts: ``"auto"`` (bent lines, slower ones, and in 3D one bent upward) or ``"single"``.
      solver: solver options (None: defaults).
      prism_centers, prism_halves: ``(P, 3)`` the room's prisms, m. clearance: their growth, m.
    """

    config: Config
    template: Problem
    starts: str
    solver: SolverOptions | None
    prism_centers: np.ndarray
    prism_halves: np.ndarray
    clearance: float


class Leg(NamedTuple):
    """The leg a solve plans: from the current state to the leg's waypoint.

    Attributes:
      start, end: ``(3,)`` m. v_start: ``(3,)`` m/s. tf_sched: scheduled duration, s.
      origin, target: ``(3,)`` the route leg's waypoints (for the deviations), m.
      stop: the plan must end at rest (``v_end = 0``); otherwise its end velocity is free.
    """

    start: np.ndarray
    end: np.ndarray
    v_start: np.ndarray
    tf_sched: float
    origin: np.ndarray
    target: np.ndarray
    stop: bool = False


class Planner:
    """Solves a leg's avoidance NLP from several starts (see the module docstring)."""

    def __init__(self, settings: PlannerSettings, log: MissionLog):
        self.settings = settings
        self.log = log

    def side_normal(self, start: np.ndarray, end: np.ndarray, conflict: Conflict | None,
                    pred: Prediction) -> np.ndarray:
        """Unit horizontal normal ``(3,)`` of the leg, towards the side passing behind the
        obstacle (or, head-on, towards the side with more room)."""
        n = np.asarray(leg_frame(np.asarray(start, float), np.asarray(end, float))[1])
        side = 0.0
        if conflict is not None and conflict.obstacle >= 0:
            v = pred.velocity(conflict.time)[0, conflict.obstacle]
            if abs(v @ n) > 0.1:
                side = -np.sign(v @ n)
            else:
                off = (conflict.obstacle_position - conflict.uav_position) @ n
                if abs(off) > 0.05:
                    side = -np.sign(off)
        if side == 0.0:  # head-on or static on the line: the side with more room
            p = conflict.uav_position if conflict is not None else 0.5 * (start + end)
            free = [self._room_at(p + s * 1.5 * n) for s in (1.0, -1.0)]
            side = 1.0 if free[0] >= free[1] else -1.0
        return side * n

    def _room_at(self, q: np.ndarray) -> float:
        s = self.settings
        if not len(s.prism_centers):
            return np.inf
        return float(np.min(point_box_distance(q[None], s.prism_centers,
                                               s.prism_halves + s.clearance)))

    def guesses(self, problem: Problem, leg: Leg, init_path: Path | None,
                conflict: Conflict | None, pred: Prediction) -> list[tuple[str, tuple]]:
        """Warm starts ``[(name, (positions (nstep, 3) m, tf s))]``: the remaining plan
        (re-plans), else the scheduled straight line.

        With ``starts="auto"`` the straight line is bent by 5 cm to the side that passes behind
        the obstacle and is offered flown in ``tf_sched`` and in ``1.5 tf_sched`` (slower: the
        solution that lets the obstacle cross first, which large ``b`` prefers, is only reached
        from a slower timing), and in 3D also bent upward.
        """
        config = self.settings.config
        out = []
        tf0 = leg.tf_sched
        if init_path is not None and init_path.times.shape[0] > 2 and not _is_straight(init_path):
            t, p = init_path.resample(config.nstep)
            p[0], p[-1] = leg.start, leg.end
            out.append((REMAINING, _init(p, t[-1] - t[0])))
        elif init_path is not None:
            tf0 = max(init_path.end - init_path.start, 1e-3)
        if self.settings.starts == "single":
            return out or [("scheduled", _init(straight_line(problem, config), tf0))]
        normal = self.side_normal(leg.start, leg.end, conflict, pred)
        bent = bent_line(problem, config, normal, BEND)
        out.append(("scheduled", _init(bent, tf0)))
        out.append(("scheduled, slower", _init(bent, SLOWER * tf0)))
        out.append(("scheduled, slower, other side",
                    _init(bent_line(problem, config, -normal, BEND), SLOWER * tf0)))
        if not config.horizontal_only:
            up = leg_frame(leg.start, leg.end)[2]
            out.append(("scheduled, up", _init(bent_line(problem, config, up, BEND), tf0)))
        return out

    def solve_leg(self, T: float, leg: Leg, obstacles: Obstacles, pred: Prediction,
                  conflict: Conflict | None, init_path: Path | None, reason: str,
                  keep_homotopy: bool = True) -> Path | None:
        """Solves the avoidance NLP of ``leg`` at mission time ``T`` s; the best verified plan
        as a path in mission time, or None. ``reason`` names the decision in the records.

        A re-plan from ``init_path`` keeps its homotopy (the side it passes the obstacles on):
        once it converges the other starts are not tried. With ``keep_homotopy=False`` (an
        obstacle changed its motion, so the side chosen for the old motion may be the wrong
        one) every start competes."""
        problem = self.settings.template._replace(
            leg=make_leg(leg.start, leg.end, leg.tf_sched, v_start=leg.v_start,
                         v_end=np.zeros(3) if leg.stop else None),
            obstacles=obstacles)
        attempts, best, total = self._run_starts(
            problem, leg, self.guesses(problem, leg, init_path, conflict, pred), keep_homotopy)
        record = _solve_record(T, reason, leg, total, attempts, best)
        self.log.solves.append(json_ready(record))
        self.log.event(T, "solve", reason=reason, status=record["status"], wall_time_s=total,
                       objective=record.get("objective"), tf=record.get("tf"),
                       max_lateral_deviation=record.get("max_lateral_deviation"))
        if best is None:
            return None
        sol = best[1]
        path = Path(T + np.asarray(sol.times), np.asarray(sol.positions))
        self.log.plans.append({"kind": reason, "t0": T, "path": path})
        return path

    def _run_starts(self, problem: Problem, leg: Leg, guesses: list, keep_homotopy: bool):
        """Solves from each start (restarting nearly feasible results); returns
        ``(attempt records, (record, solution) of the best verified one or None, wall s)``."""
        attempts, best, total = [], None, 0.0
        queue = list(guesses)
        while queue:
            name, init = queue.pop(0)
            rec, sol = self._attempt(problem, leg, name, init)
            total += rec["wall_time_s"]
            if sol is not None:
                better = best is None or rec["objective"] < best[0]["objective"]
                if rec["status"] == "CONVERGED" and better:
                    best = (rec, sol)
                elif better and _restartable(name, rec):
                    # nearly feasible and better than what we have: restart from it (fresh
                    # slacks and multipliers), at most MAX_RESTARTS times
                    queue.insert(0, (name + " (restarted)",
                                     _init(np.asarray(sol.positions), float(sol.tf))))
            attempts.append(rec)
            if rec["status"] == "INVALID":
                break  # the problem itself is rejected: no start can help
            if name == REMAINING and best is not None and keep_homotopy:
                break  # a re-plan keeps the homotopy of the plan it continues
        return attempts, best, total

    def _attempt(self, problem: Problem, leg: Leg, name: str,
                 init: tuple) -> tuple[dict, Solution | None]:
        """One solve from one start: its record and solution (None when rejected)."""
        s = self.settings
        t0 = _time.perf_counter()
        try:
            sol = solve(problem, s.config, s.solver, init=init)
            jax.block_until_ready(sol.x)
            status, msg = Status(int(sol.status)).name, None
        except InvalidProblemError as e:
            sol, status, msg = None, "INVALID", str(e)
        rec = {"start": name, "wall_time_s": _time.perf_counter() - t0, "status": status}
        if msg:
            rec["message"] = msg
        if sol is not None:
            pos = np.asarray(sol.positions)
            vert = vertical_deviation(pos, leg.origin, leg.target)
            rec.update(
                objective=float(sol.objective), tf=float(sol.tf),
                iterations=int(sol.iterations), solver_starts=int(sol.starts),
                kkt_error=float(sol.kkt_error),
                violation=float(sol.violation),
                min_obstacle_clearance=float(sol.min_obstacle_clearance),
                min_prism_clearance=float(sol.min_prism_clearance),
                max_lateral_deviation=float(np.max(lateral_deviation(pos, leg.origin,
                                                                     leg.target))),
                max_vertical_deviation=float(np.max(vert)),
                min_vertical_deviation=float(np.min(vert)),
            )
            if s.config.smoothness > 0.0:  # the optional term's share of the objective
                bend = pos[2:] - 2.0 * pos[1:-1] + pos[:-2]
                rec["smoothness_term"] = float(s.config.smoothness / len(pos)
                                               * np.sum(bend * bend))
        return rec, sol


def _init(positions, tf) -> tuple[np.ndarray, np.ndarray]:
    """A solver start ``(positions (nstep, 3), tf)`` in float64 numpy."""
    return np.asarray(positions, np.float64), np.asarray(tf, np.float64)


def _restartable(name: str, rec: dict) -> bool:
    return (rec["status"] in ("INFEASIBLE", "ITERATION_LIMIT", "UNVERIFIED")
            and name.count("(restarted)") < MAX_RESTARTS and rec["violation"] < 0.25
            and np.isfinite(rec["objective"]))


_BEST_FIELDS = ("status", "objective", "tf", "iterations", "max_lateral_deviation",
                "max_vertical_deviation", "min_vertical_deviation", "min_obstacle_clearance",
                "min_prism_clearance")
_LAST_FIELDS = ("objective", "tf", "iterations", "max_lateral_deviation",
                "max_vertical_deviation")


def _solve_record(T: float, reason: str, leg: Leg, total: float, attempts: list,
                  best: tuple | None) -> dict:
    """The record of one decision's solve: the leg, every attempt, and the outcome."""
    record = {
        "time": T, "reason": reason, "start": list(map(float, leg.start)),
        "end": list(map(float, leg.end)), "v_start": list(map(float, leg.v_start)),
        "tf_sched": float(leg.tf_sched), "wall_time_s": total, "attempts": attempts,
    }
    if best is not None:
        record.update({k: best[0][k] for k in _BEST_FIELDS})
        record["chosen_start"] = best[0]["start"]
    else:
        last = attempts[-1]
        record["status"] = last["status"]
        record.update({k: last.get(k) for k in _LAST_FIELDS})
    return record


def _is_straight(path: Path) -> bool:
    p = path.positions
    if p.shape[0] <= 2:
        return True
    dev = lateral_deviation(p, p[0], p[-1])
    vert = np.abs(vertical_deviation(p, p[0], p[-1]))
    return float(max(dev.max(), vert.max())) < 1e-6
