"""Mission runner: the decision tree of the paper's Figure 1 flown in a closed-loop simulation.

The UAV flies the scenario's route waypoint by waypoint. At each waypoint (and mid-leg at
``sensing.detect_time`` for the cases detected in flight) it decides on the next leg:

1. fit a polynomial track to the last ``window_s`` of sensor samples of every obstacle seen
   (:mod:`jaxavoid.tracking`), and give it a safety distance from its size and speed
   (:mod:`jaxavoid.safety`, floored at the scenario's ``d_safety``), inflated by
   ``inflation`` times the prediction's standard deviation;
2. check the scheduled leg (straight line, constant speed, ``tf_sched``) for a predicted
   conflict; without one, fly the scheduled leg;
3. with one, build the avoidance NLP (``scenario.problem_with`` with the fitted obstacles, the
   leg from the current state) and solve it warm-started from the scheduled trajectory; a
   verified solution (status CONVERGED) is flown, anything else leads to the fallback.

A plan counts as clear only when the hover window at its waypoint (where the route hovers to
sense) is predicted clear too; otherwise the UAV holds where it is (or brakes) and decides again
after the hold, since no re-plan of the leg can move that hover. The in-flight checks below
include it as well.

Closed loop. By default the UAV is kinematic: it is where its plan says, linear between the
plan's nodes. With ``dynamics="mujoco"`` a simulated quadrotor tracks the plans instead
(:mod:`.uav`): decisions and re-plans start from its true state, and its flown path is scored.
The obstacles move by their ground truth (``ObstacleSpec.position``, piecewise changes
included), which may differ from the prediction. The sensors keep sampling at a fixed period
(the sensing rate) in flight. When a sample leaves its track's predicted corridor (per axis,
``corridor_sigmas`` standard deviations of measurement and prediction, plus
``corridor_margin``, on ``corridor_hits`` consecutive samples) the track is re-fitted from the
samples after the change, the remaining plan is checked against the new prediction and, on a
conflict, the leg is re-planned from the current position and velocity to the leg's end
(``tf_sched`` = remaining scheduled time), warm-started from the remaining current plan. An
obstacle first seen in flight is decided on once it has been sampled for a window.

Fallback. With no verified plan the UAV brakes within ``a_max`` and holds, re-senses after
one window and retries, at most ``max_retries`` times; then it aborts (hovers in place) and
says so. It brakes along its path when that is predicted safe, otherwise it flies, of a
straight brake and the evasive stops (:func:`.fallback.evasions`) that keep clear of the
inflated prisms and inside the height band, the one least likely to touch an obstacle under the
prediction's uncertainty (:func:`.fallback.choose_brake`). While it brakes, holds or hovers
at a waypoint to sense, the tracks are still re-fitted (corridor exits, new tracks, the
periodic refit); when an obstacle is predicted to reach the UAV there, an evasive stop is
flown from where it is.

Time. Mission time ``T`` is 0 at the departure from the first waypoint (the UAV sensed there,
hovering, during ``[-window_s, 0]``). The scenario's obstacle motions are in maneuver time
``t = T - t_origin``, where ``t_origin`` is the nominal start of the scenario's avoidance
maneuver (departure from waypoint ``avoid_leg`` after its hover window, plus ``detect_time``).
For scenarios with ``detect_time`` the obstacles enter the sensors' view at
``t_origin - window_s`` (they were not seen before: the paper's obstacle is "detected between
the first and second waypoint").

Events are logged with their mission time (:meth:`MissionResult.report`: a JSON-ready dict).
The other parts are in :mod:`jaxavoid.mission`; this module holds the loop (the options
are in :mod:`.options`).
"""

from __future__ import annotations

import enum
import time as _time

import jax
import numpy as np

from ..errors import InvalidProblemError
from ..nlp.seeds import straight_line
from ..perception.conflict import Conflict, path_conflict
from ..perception.prediction import Prediction
from ..problem import make_leg
from ..solver import solve
from ..world.path import Path, concat, hover
from ..world.preflight import preflight
from ..world.route import path_length
from ..world.scenario import Scenario
from . import tracks as mt
from .fallback import choose_brake, prism_clear
from .geometry import max_acceleration
from .log import MissionLog, json_ready
from .options import MissionOptions, check_options
from .plan import PlanKind, PlanState
from .planner import Leg, Planner
from .setup import MissionSetup
from .summary import MissionResult, leg_summaries, obstacle_summaries, prism_summaries
from .uav import uav_for


class MissionStatus(enum.Enum):
    """How a mission ended (its value is :attr:`MissionResult.status`)."""

    COMPLETED = "completed"
    ABORTED = "aborted"
    TIMEOUT = "timeout"


# ----------------------------------------------------------------------------- the closed loop


class ClosedLoop:
    """One mission in flight: fly the plan, decide at waypoints and in flight, fall back.

    Attributes:
      setup: the mission's fixed settings. log: its records. tracks: the obstacle tracks.
      planner: the avoidance solver. plan: the plan flown now and the path flown so far.
      leg: index of the leg being flown. retries: fallback retries on this leg.
      leg_start: mission time each leg started, s. leg_sched_end: the leg's scheduled end, s.
      detect_pending: the in-flight detection of the avoidance leg is still to come.
      last_check: mission time of the last in-flight decision, s.
    """

    def __init__(self, setup: MissionSetup):
        self.setup = setup
        self.log = MissionLog()
        self.tracks = setup.track_set(self.log)
        self.planner = Planner(setup.planner_settings(), self.log)
        self.uav = uav_for(setup)
        w = setup.window
        self.plan = PlanState(hover(setup.waypoints[0], -w, w), PlanKind.WINDOW, -w)
        self.leg = 0
        self.retries = 0
        self.leg_start: dict[int, float] = {}
        self.leg_sched_end = 0.0
        self.detect_pending = setup.scenario.detect_time is not None
        self.last_check = -np.inf

    # ------------------------------------------------------------------ flying

    def run(self) -> MissionResult:
        """Flies the route to its end, an abort or the time limit; returns the result."""
        t_wall = _time.perf_counter()
        status = self._fly_route()
        return self._result(status, _time.perf_counter() - t_wall)

    def _fly_route(self) -> MissionStatus:
        s, w = self.setup, self.setup.window
        self.log.event(-w, "mission_start", waypoint=0, position=s.waypoints[0].tolist(),
                       window=w, t_origin=s.t_origin)
        if not self.fly():
            return self._timeout()
        self.leg_start[0] = 0.0
        if self.plan.kind is PlanKind.WINDOW:  # else an evasive stop broke off the window
            self.log.event(0.0, "sense_window", where="waypoint 0", window=w)
            self.decide_leg(0.0)
        while True:
            if not self.fly():
                return self._timeout()
            T, kind = self.plan.end, self.plan.kind
            if kind.to_waypoint:
                status = self._at_waypoint(T)
                if status is not None:
                    return status
            elif kind is PlanKind.BRAKE:
                self._hold(self.plan.plan.positions[-1], T, "stopped")
            elif kind is PlanKind.HOLD:
                if self.retries >= s.options.max_retries:
                    return self._abort(T)
                self.retries += 1
                self.log.event(T, "retry", attempt=self.retries, of=s.options.max_retries)
                self.decide_leg(T, retry=True)
            else:
                raise AssertionError(f"a {kind} plan does not end in flight")

    def fly(self) -> bool:
        """Advances along the current plan, sampling the sensors, until it ends.

        In-flight decisions may replace the plan on the way. Returns False when the mission's
        time limit comes first.
        """
        while True:
            T_next = self.tracks.next_time()
            if T_next > self.setup.options.max_time:
                return False
            if T_next > self.plan.end + 1e-9:
                self.uav.advance(self.plan, self.plan.end)
                return True
            self.uav.advance(self.plan, T_next)
            T, got = self.tracks.sample(self.where)
            due = self.tracks.corridor(T, got)
            if not self.plan.kind.to_waypoint:
                if T < self.plan.end and self.plan.kind in (PlanKind.BRAKE, PlanKind.HOLD,
                                                            PlanKind.WINDOW):
                    self._guard_fallback(T, due)
                continue
            reasons = self._reasons(T, due)
            if reasons and T < self.plan.end - 1e-9:
                self.decide_inflight(T, reasons)

    def where(self, T: float) -> np.ndarray:
        """The UAV's position ``(3,)`` m at ``T`` s (the simulation, if any, stands at ``T``)."""
        return self.uav.position(self.plan, T)

    def _reasons(self, T: float, due: list) -> list[str]:
        """Why the plan is re-checked at ``T``: a corridor exit, a new obstacle, the detect
        time, or the periodic re-check."""
        s = self.setup
        reasons = []
        if due:
            reasons.append("corridor")
        fresh = self.tracks.new_tracks()
        if fresh:
            for tr in fresh:
                self.log.event(T, "new_obstacle", obstacle=tr.name, samples=len(tr.times),
                               first_seen=tr.times[0])
            reasons.append("new obstacle")
        if self.detect_pending and T >= s.t_origin - 1e-9 and self.leg == s.scenario.avoid_leg:
            self.detect_pending = False
            self.log.event(T, "sense_window", where="mid-leg (detect time)", window=s.window)
            reasons.append("detect time")
        period = s.options.refit_period
        if (not reasons and period and T >= self.last_check + period - 1e-9
                and self.tracks.any_fitted()):
            reasons.append("periodic")
        return reasons

    def _at_waypoint(self, T: float) -> MissionStatus | None:
        """The leg's waypoint is reached at ``T``: the end, or a hover and the next decision."""
        s, w = self.setup, self.setup.window
        self.leg += 1
        self.retries = 0
        self.log.event(T, "waypoint_reached", waypoint=self.leg,
                       position=s.waypoints[self.leg].tolist())
        if self.leg == len(s.route.tf_sched):
            self.plan.set(hover(s.waypoints[-1], T, 0.0), PlanKind.DONE, T)
            self.log.event(T, "mission_complete")
            return MissionStatus.COMPLETED
        if self.leg in s.route.hover_at:
            self.plan.set(hover(self.plan.position(T), T, w), PlanKind.WINDOW, T)
            self.log.event(T, "hover", waypoint=self.leg, duration=w)
            self.last_check = -np.inf  # the guard checks the hover at its first sample
            if not (self.fly() and self._extend_window(self.plan.end)):
                return self._timeout()
            T = self.plan.end
            if self.plan.kind is not PlanKind.WINDOW:  # an evasive stop broke off the hover
                self.leg_start[self.leg] = T
                return None
            self.log.event(T, "sense_window", where=f"waypoint {self.leg}", window=w)
        else:
            self.log.event(T, "sense_window", where=f"waypoint {self.leg} (in flight)", window=w)
        self.leg_start[self.leg] = T
        self.decide_leg(T)
        return None

    def _extend_window(self, T: float) -> bool:
        """At the end of a hover window: wait for obstacles seen only during part of it.
        Returns False when the time limit comes first."""
        partial_ = self.tracks.partial(T)
        if not partial_ or self.plan.kind is not PlanKind.WINDOW:
            return True
        need = max(self.tracks.rules.usable - len(tr.times) for tr in partial_)
        extra = need * self.setup.period
        self.log.event(T, "window_extended", by=extra, obstacles=[tr.name for tr in partial_])
        self.plan.set(hover(self.plan.position(T), T, extra), PlanKind.WINDOW, T)
        return self.fly()

    def _timeout(self) -> MissionStatus:
        T = self.tracks.last_time()
        self.plan.truncate(T)
        self.log.event(T, "abort", why="timeout")
        return MissionStatus.TIMEOUT

    def _abort(self, T: float) -> MissionStatus:
        at = self.plan.plan.positions[-1]
        self.plan.set(hover(at, T, 0.0), PlanKind.DONE, T)
        self.log.event(T, "abort", why=f"no verified plan after {self.retries} retries",
                       position=at.tolist(), leg=self.leg)
        return MissionStatus.ABORTED

    # ------------------------------------------------------------------ decisions

    def _stops_at_target(self) -> bool:
        """The UAV must come to rest at the leg's waypoint (a hover there or the route's end)
        and its plans must end at rest (only for a UAV with dynamics)."""
        target = self.leg + 1
        return self.uav.stops_at_hover and (target in self.setup.route.hover_at
                                            or target == len(self.setup.route.tf_sched))

    def _leg(self, T: float, tf_sched: float) -> Leg:
        wps = self.setup.waypoints
        return Leg(start=self.where(T), end=wps[self.leg + 1],
                   v_start=self.uav.velocity(self.plan, T), tf_sched=tf_sched,
                   origin=wps[self.leg], target=wps[self.leg + 1],
                   stop=self._stops_at_target())

    def _hover_conflict(self, path: Path, pred: Prediction) -> Conflict | None:
        """The predicted conflict of the hover window after ``path`` when the leg's waypoint has
        one, or None: a plan is only clear when the UAV may also hover at its end (a walker
        that crosses the waypoint just after the arrival meets a UAV at rest, too late for an
        evasive stop, and a re-plan of the leg cannot move the hover)."""
        target = self.leg + 1
        if target not in self.setup.route.hover_at or target == len(self.setup.route.tf_sched):
            return None  # no hover there (the route's end completes the mission)
        c = path_conflict(hover(path.positions[-1], path.end, self.setup.window), pred)
        return c if c.conflict else None

    def decide_leg(self, T: float, retry: bool = False) -> None:
        """Waypoint (or retry) decision at rest or passing a waypoint: plans the rest of the leg."""
        s = self.setup
        start, end = self.where(T), s.waypoints[self.leg + 1]
        tf_nom = s.route.tf_sched[self.leg]
        if not retry:
            tf_sched = tf_nom
            self.leg_sched_end = T + tf_nom
        else:  # retry after a hold: the nominal speed of the leg for what is left
            length = np.linalg.norm(end - s.waypoints[self.leg])
            rest = np.linalg.norm(end - start)
            tf_sched = max(self.leg_sched_end - T, rest * tf_nom / max(length, 1e-9))
        sched = self.uav.scheduled(start, end, T, tf_sched, self.uav.velocity(self.plan, T),
                                   self._stops_at_target())
        # A retry starts where the fallback stopped, off the checked route: its straight line
        # to the waypoint may cut an inflated prism, and then needs a plan even without a
        # predicted conflict.
        blocked = retry and not prism_clear(s, sched)
        if blocked:
            self.log.event(T, "leg_blocked", leg=self.leg, start=start.tolist())
        est = self.tracks.fit(T, start, tf_sched, at_waypoint=True)
        if est is None:
            if not blocked:
                self.log.event(T, "no_obstacle", leg=self.leg)
                return self._fly_scheduled(T, sched, tf_sched)
            empty = mt.empty_obstacles(s.slots)
            est = mt.Estimate(empty, Prediction.from_obstacles(empty, T), [])
            c = None
        else:
            c = path_conflict(sched, est.prediction)
            at_hover = None if c.conflict else self._hover_conflict(sched, est.prediction)
            self._log_check(T, c if at_hover is None else at_hover, est.prediction,
                            path="scheduled leg" if at_hover is None else "hover after the leg")
            if not (c.conflict or at_hover is not None or blocked):
                return self._fly_scheduled(T, sched, tf_sched)
            if c.conflict:
                self._record_conflict(T, c, est.prediction)
            elif at_hover is not None and not blocked:
                return self.fallback(T, est.prediction, "the hover at the waypoint conflicts")
        path = self.planner.solve_leg(T, self._leg(T, tf_sched), est.obstacles, est.prediction,
                                      c, None, "retry" if retry else "avoid")
        late = None if path is None else self._hover_conflict(path, est.prediction)
        if late is not None:
            self._log_check(T, late, est.prediction, path="hover after the plan")
            self.fallback(T, est.prediction, "the hover at the waypoint conflicts")
        elif path is not None:
            self.plan.set(path, PlanKind.AVOID, T)
            self.log.event(T, "fly_plan", kind=PlanKind.AVOID.value, tf=path.end - T)
        else:
            self.fallback(T, est.prediction, "no verified plan")

    def _fly_scheduled(self, T: float, sched: Path, tf_sched: float) -> None:
        self.plan.set(sched, PlanKind.SCHEDULED, T)
        self.log.event(T, "fly_scheduled", leg=self.leg, tf_sched=tf_sched)

    def decide_inflight(self, T: float, reasons: list[str]) -> None:
        """Decision in flight: a new track, a refit after a corridor exit, the detect time, or
        the periodic re-check."""
        o = self.setup.options
        self.last_check = T
        start, end = self.where(T), self.setup.waypoints[self.leg + 1]
        rest = np.linalg.norm(end - start)
        tf_sched = max(self.leg_sched_end - T, rest / self.setup.scenario.v_max, 1e-3)
        quiet = reasons == ["periodic"]
        est = self.tracks.fit(T, start, tf_sched, at_waypoint="detect time" in reasons,
                              log=not quiet)
        if est is None:
            return
        remaining = self.plan.remaining(T)
        c = path_conflict(remaining, est.prediction)
        if (c.conflict and self.plan.kind is not PlanKind.SCHEDULED
                and c.margin > -o.recheck_tolerance):
            c = c._replace(conflict=False)
        at_hover = None if c.conflict else self._hover_conflict(remaining, est.prediction)
        c = c if at_hover is None else at_hover
        if not quiet or c.conflict:
            self._log_check(T, c, est.prediction, reasons=reasons,
                            path="remaining plan" if at_hover is None else "hover after the leg")
        if not (c.conflict or (o.replan_policy == "always" and "corridor" in reasons)):
            if not quiet:
                self.log.event(T, "plan_clear", reasons=reasons)
        elif rest < 1e-3 or at_hover is not None:
            self.fallback(T, est.prediction, "conflict at the leg's end"
                          if rest < 1e-3 else "the hover at the waypoint conflicts")
        else:
            self._replan(T, tf_sched, est, c, remaining, changed="corridor" in reasons)

    def _replan(self, T: float, tf_sched: float, est: mt.Estimate, c: Conflict,
                remaining: Path, changed: bool = False) -> None:
        if c.conflict:
            self._record_conflict(T, c, est.prediction)
        kind = PlanKind.AVOID if self.plan.kind is PlanKind.SCHEDULED else PlanKind.REPLAN
        path = self.planner.solve_leg(T, self._leg(T, tf_sched), est.obstacles, est.prediction,
                                      c, remaining, kind.value, keep_homotopy=not changed)
        if path is not None:
            self.plan.set(path, kind, T)
            self.log.event(T, "fly_plan", kind=kind.value, tf=path.end - T)
        elif not c.conflict:
            self.log.event(T, "keep_plan", why="re-plan failed but the current plan is clear")
        else:
            self.fallback(T, est.prediction, "no verified re-plan")

    def _log_check(self, T: float, c: Conflict, pred: Prediction, **where) -> None:
        self.log.event(T, "conflict_check", **where, **c.as_dict(),
                       obstacle=pred.names[c.obstacle] if c.obstacle >= 0 else None)

    def _record_conflict(self, T: float, c: Conflict, pred: Prediction) -> None:
        k = self.tracks.index_of(pred.names[c.obstacle]) if c.obstacle >= 0 else None
        self.log.conflicts.append({
            "time": T, "conflict_time": c.time, "uav_position": c.uav_position.tolist(),
            "obstacle_position": c.obstacle_position.tolist(), "obstacle": k,
            "margin": c.margin, "leg": self.leg,
        })

    # ------------------------------------------------------------------ fallback

    def _guard_fallback(self, T: float, due: list) -> None:
        """While braking, holding or hovering to sense: on a corridor exit, a new track or the
        periodic refit, checks the rest of that plan (and a hold after it) against the new
        prediction; when it conflicts and a brake or evasive stop from where the UAV is is
        predicted safer over the same span (:func:`.fallback.choose_brake`), flies that one."""
        s = self.setup
        period = s.options.refit_period
        if not (due or self.tracks.new_tracks()
                or (period and T >= self.last_check + period - 1e-9)):
            return
        self.last_check = T
        at = self.plan.position(T)
        est = self.tracks.fit(T, at, s.hold_s + s.scenario.v_max / s.decel, log=False)
        if est is None:
            return
        rest = self.plan.remaining(T)
        if self.plan.kind is not PlanKind.HOLD:  # the UAV may have to hold after it
            rest = concat([rest, hover(rest.positions[-1], rest.end, s.hold_s)])
        c = path_conflict(rest, est.prediction)
        if not c.conflict:
            return
        name, p, margin = choose_brake(s, self.plan.plan, T, self.uav.velocity(self.plan, T),
                                       est.prediction, keep=rest, at=self.where(T),
                                       contact=self.contact(est.prediction))
        if name != "keep":
            hovering = self.plan.kind is PlanKind.WINDOW
            self._log_check(T, c, est.prediction, path="hover" if hovering else "fallback")
            self._fly_brake(T, name, p, margin, "an obstacle approaches the "
                            + ("hovering UAV" if hovering else "fallback"))

    def fallback(self, T: float, pred: Prediction | None, why: str) -> None:
        """No verified plan: brake to rest (along the plan, or an evasive stop when that is
        predicted safer), or hold where the UAV is at rest when holding is predicted safe."""
        s = self.setup
        speed = float(np.linalg.norm(self.plan.velocity(T)))  # at rest: the plan hovers
        at = self.plan.position(T)
        if speed <= 1e-6 and (pred is None or path_conflict(
                hover(at, T, s.hold_s), pred).margin >= 0.0):
            return self._hold(at, T, why)
        self._fly_brake(T, *choose_brake(s, self.plan.plan, T, self.uav.velocity(self.plan, T),
                                         pred, at=self.where(T), contact=self.contact(pred)),
                        why)

    def contact(self, pred: Prediction | None) -> np.ndarray | None:
        """``(K,)`` contact distance of each of ``pred``'s slots, m: the UAV's radius plus the
        body radius of the track in that slot (unused slots: the UAV's radius)."""
        if pred is None:
            return None
        radius = {tr.name: tr.radius for tr in self.tracks.tracks}
        bodies = [radius[n] for n in pred.names] + [0.0] * (pred.mask.size - len(pred.names))
        return self.setup.options.safety.uav_radius + np.asarray(bodies, float)

    def _fly_brake(self, T: float, mode: str, path: Path, margin: float, why: str) -> None:
        speed = float(np.linalg.norm(self.plan.velocity(T)))
        self.plan.set(path, PlanKind.BRAKE, T)
        self.log.event(T, "fallback_brake", why=why, mode=mode, speed=speed,
                       duration=path.end - T,
                       distance=path_length(path.positions),
                       max_deceleration=max_acceleration(path), predicted_margin=margin)

    def _hold(self, at: np.ndarray, T: float, why: str) -> None:
        s = self.setup
        self.plan.set(hover(at, T, s.hold_s), PlanKind.HOLD, T)
        self.log.event(T, "fallback_hold", why=why, duration=s.hold_s)

    # ------------------------------------------------------------------ result

    def _result(self, status: MissionStatus, wall: float) -> MissionResult:
        s, log = self.setup, self.log
        path = self.uav.flown(self.plan)
        dynamics = self.uav.report(self.plan, log)
        return MissionResult(
            scenario=s.scenario, options=s.options, status=status.value, events=log.events,
            solves=log.solves, path=path, t_origin=s.t_origin,
            legs=leg_summaries(s.scenario, s.route, s.waypoints, path, s.t_origin,
                               self.leg_start, log),
            obstacle_distances=obstacle_summaries(s.scenario, path, s.t_origin, log),
            prism_distances=prism_summaries(s.scenario, path, s.prism_centers, s.prism_halves),
            conflicts=json_ready(log.conflicts), plans=log.plans, wall_time=wall,
            config=s.config, dynamics=dynamics,
            planned=None if dynamics is None else self.plan.flown(),
            flight=self.uav.flight(),
        )

def run_mission(scenario: Scenario, options: MissionOptions | None = None) -> MissionResult:
    """Flies ``scenario``'s route in closed loop (see the module docstring).

    Raises:
      JaxavoidError: invalid scenario data (e.g. a route whose legs cannot be built).
      MissionOptionsError: an option the runner cannot use (:func:`check_options`).
      PreflightError: a route leg that fails :func:`jaxavoid.world.preflight.preflight` (with
        ``options.preflight="refuse"``).
    """
    options = options or MissionOptions()
    if not jax.config.jax_enable_x64:
        raise InvalidProblemError("jax_enable_x64", False, "run_mission needs float64: call "
                                  "jax.config.update('jax_enable_x64', True) first")
    check_options(options)
    scenario = preflight(scenario, mode=options.preflight)
    return ClosedLoop(MissionSetup.build(scenario, options)).run()


def warmup(scenario: Scenario, options: MissionOptions | None = None) -> float:
    """Compiles the solver for the scenario's shape (one solve); returns the wall time, s."""
    options = options or MissionOptions()
    planner = MissionSetup.build(scenario, options).planner_settings()
    t0 = _time.perf_counter()
    leg = make_leg(scenario.start, scenario.end, scenario.tf_sched, v_start=np.zeros(3))
    problem = planner.template._replace(leg=leg)
    line = np.asarray(straight_line(problem, planner.config), np.float64)
    sol = solve(problem, planner.config, options.solver,
                init=(line, np.asarray(scenario.tf_sched, np.float64)))
    jax.block_until_ready(sol.x)
    return _time.perf_counter() - t0


def warmup_tracks(scenario: Scenario, options: MissionOptions | None = None) -> float:
    """Compiles the sensing and fitting of the scenario's missions; returns the wall time, s."""
    rules = MissionSetup.build(scenario, options or MissionOptions()).track_rules()
    t0 = _time.perf_counter()
    mt.warmup(slots=rules.fit.slots, max_samples=rules.fit.max_samples)
    return _time.perf_counter() - t0
