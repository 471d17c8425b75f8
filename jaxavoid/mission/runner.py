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

Closed loop. The UAV is kinematic: it is where its plan says, linear between the plan's nodes.
The obstacles move by their ground truth (``ObstacleSpec.position``, piecewise changes
included), which may differ from the prediction. The sensors keep sampling at a fixed period
(the sensing rate) in flight. When a sample leaves its track's predicted corridor (per axis,
``corridor_sigmas`` standard deviations of measurement and prediction, plus
``corridor_margin``, on ``corridor_hits`` consecutive samples) the track is re-fitted from the
samples after the change, the remaining plan is checked against the new prediction and, on a
conflict, the leg is re-planned from the current position and velocity to the leg's end
(``tf_sched`` = remaining scheduled time), warm-started from the remaining current plan. An
obstacle first seen in flight is decided on once it has been sampled for a window.

Fallback. When no verified plan exists, the UAV brakes within ``a_max`` (along its current
path, or straight when that is predicted safer) and hovers, waits one sensing window, re-senses
and retries, at most ``max_retries`` times; then it aborts (hovers in place) and says so.

Time. Mission time ``T`` is 0 at the departure from the first waypoint (the UAV sensed there,
hovering, during ``[-window_s, 0]``). The scenario's obstacle motions are in maneuver time
``t = T - t_origin``, where ``t_origin`` is the nominal start of the scenario's avoidance
maneuver (departure from waypoint ``avoid_leg`` after its hover window, plus ``detect_time``).
For scenarios with ``detect_time`` the obstacles enter the sensors' view at
``t_origin - window_s`` (they were not seen before: the paper's obstacle is "detected between
the first and second waypoint").

Everything is logged as events with their mission time; :meth:`MissionResult.report` gives a
JSON-ready dict.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time

import jax
import numpy as np

from ..errors import InvalidProblemError, JaxavoidError
from ..perception.safety import SafetyParams
from ..perception.sensor import num_samples
from ..problem import Config, make_leg
from ..solver.interior import solve
from ..solver.solution import SolverOptions, Status
from ..world.preflight import preflight
from ..world.scenario import Route, Scenario
from . import tracks as mt
from .geometry import (
    Path,
    Prediction,
    brake_along,
    brake_straight,
    check_conflict,
    concat,
    hover,
    lateral_deviation,
    max_acceleration,
    prism_distances,
    straight,
    true_min_distance,
    vertical_deviation,
)

ROOM_PAD = 16  # prism slots: one padded shape for every room of the project (Hall 16, MTI 10)
MAX_RESTARTS = 3  # restarts of a nearly feasible, not converged solve from its own result
MIN_TRACK = 1 + mt.MIN_DOF + 2  # samples in the window that make a track at a waypoint decision


@dataclasses.dataclass(frozen=True)
class MissionOptions:
    """Settings of the mission runner.

    Attributes:
      nstep: collocation points of every solve (one compiled shape per room type).
      a, b: cost weights (None: the scenario's).
      seed: sensor noise seed.
      pad_prisms: prism slots P (None: ``max(ROOM_PAD, prisms)``). pad_obstacles: slots K.
      sense_period: in-flight sampling period, s (None: ``1 / sensing.rate_hz``).
      inflation: multiple of the prediction's standard deviation added to the safety distance.
      refit_period: in flight, every this many seconds the tracks are re-fitted and the
        remaining plan re-checked against the new prediction (re-planned on a conflict);
        ``None`` disables it (then only corridor exits and new obstacles trigger a check).
      recheck_tolerance: in flight, the current plan counts as conflicting with a re-fitted
        prediction only when it intrudes by more than this, metres (plans touch the inflated
        safety distance, so a refit would otherwise re-plan on every noise-level change).
      safety: safety-distance formula parameters. spec_floor: floor the safety distance at the
        scenario's ``d_safety`` (the paper's 1 m). safety_buffer: metres added to that floor, so
        that the error of the fitted centre (~sigma / sqrt(samples)) cannot bring the true
        distance below the scenario's ``d_safety``.
      history_s: longest sample history a track fit uses (since the last detected change of
        motion), s; at least ``window_s``. Longer histories reveal accelerations that a 2 s window
        cannot (a 0.15 m/s^2 curve moves 7.5 cm off a line in 1 s, ~1.5 sigma of the noise).
      max_order: highest track polynomial order. fit_alpha: false-raise probability of the order
        test.
      corridor_sigmas, corridor_margin, corridor_hits: corridor test (see module docstring).
      replan_policy: ``"conflict"`` re-plans after a corridor exit only when the remaining plan
        conflicts with the new prediction; ``"always"`` re-plans after every exit.
      occlusion: prisms block the sensors' line of sight (off by default, as in the paper: the
        shipped scenarios let people walk behind walls before the window). dropout_prob: sensor
        dropouts.
      hold_s: hover time of the fallback before re-sensing (None: ``window_s``).
      max_retries: fallback retries before aborting. brake_decel: m/s^2 (None: ``a_max``).
      starts: ``"auto"``: the scheduled line bent slightly to the side that passes behind the
        obstacle (and in 3D also one bent upward; the best verified solution is flown);
        ``"single"``: the scheduled line only (solver's own perturbation).
      max_time: mission time limit, s.
      solver: solver options (None: defaults).
      preflight: ``"refuse"`` raises :class:`~jaxavoid.errors.PreflightError` for a route that
        fails :func:`jaxavoid.world.preflight.preflight`; ``"plan"`` detours legs through prisms.
    """

    nstep: int = 40
    a: float | None = None
    b: float | None = None
    seed: int = 0
    pad_prisms: int | None = None
    pad_obstacles: int = 4
    sense_period: float | None = None
    inflation: float = 1.0
    refit_period: float | None = 0.5
    recheck_tolerance: float = 0.05
    safety: SafetyParams = SafetyParams()
    spec_floor: bool = True
    safety_buffer: float = 0.05
    history_s: float = 6.0
    max_order: int = 2
    fit_alpha: float = 0.01
    corridor_sigmas: float = 4.0
    corridor_margin: float = 0.1
    corridor_hits: int = 2
    replan_policy: str = "conflict"
    occlusion: bool = False
    dropout_prob: float = 0.0
    hold_s: float | None = None
    max_retries: int = 3
    brake_decel: float | None = None
    starts: str = "auto"
    max_time: float = 120.0
    solver: SolverOptions | None = None
    preflight: str = "refuse"


@dataclasses.dataclass
class MissionResult:
    """What :func:`run_mission` returns (see :meth:`report` for the JSON form)."""

    scenario: Scenario
    options: MissionOptions
    status: str  # "completed", "aborted" or "timeout"
    events: list
    solves: list
    path: Path
    t_origin: float
    legs: list
    obstacle_distances: list
    prism_distances: list
    conflicts: list
    plans: list  # adopted NLP plans: dict(kind, t0, path)
    wall_time: float
    config: Config

    @property
    def completed(self) -> bool:
        return self.status == "completed"

    @property
    def min_obstacle_distance(self) -> float:
        return min((d["min_distance"] for d in self.obstacle_distances), default=math.inf)

    @property
    def safe(self) -> bool:
        """No true distance below the scenario's safety distance and no prism penetrated."""
        ok_obs = all(d["min_distance"] >= d["d_safety_spec"] - 1e-6
                     for d in self.obstacle_distances)
        ok_prism = all(p["min_clearance_distance"] >= -1e-6 for p in self.prism_distances
                       if p["counts"])
        return ok_obs and ok_prism

    def avoidance_leg(self):
        """The summary of the scenario's avoidance leg (``scenario.avoid_leg``)."""
        for leg in self.legs:
            if leg["index"] == self.scenario.avoid_leg:
                return leg
        return None

    def obstacle_position(self, k, T):
        """Ground truth centre of obstacle ``k`` at mission times ``T``."""
        return self.scenario.obstacles[k].position(np.atleast_1d(T) - self.t_origin)

    def report(self) -> dict:
        sc = self.scenario
        leg = self.avoidance_leg()
        return _clean({
            "scenario": sc.name,
            "description": sc.description,
            "status": self.status,
            "safe": self.safe,
            "weights": {"a": _weight(self.options.a, sc.a), "b": _weight(self.options.b, sc.b)},
            "nstep": self.options.nstep,
            "horizontal_only": sc.horizontal_only,
            "t_origin": self.t_origin,
            "mission_time": self.path.end - self.path.start,
            "t_end": self.path.end,
            "final_position": self.path.positions[-1].tolist(),
            "wall_time_s": self.wall_time,
            "avoidance_leg": leg,
            "legs": self.legs,
            "solves": self.solves,
            "events": self.events,
            "obstacles": self.obstacle_distances,
            "prisms": self.prism_distances,
            "options": _options_dict(self.options),
        })


def _weight(opt, default):
    return float(default if opt is None else opt)


def _options_dict(o: MissionOptions):
    d = dataclasses.asdict(o)
    d["safety"] = dict(o.safety._asdict())
    d["solver"] = None if o.solver is None else dataclasses.asdict(o.solver)
    return d


def _clean(x):
    """JSON-ready: numpy to python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


def route_of(scenario: Scenario) -> Route:
    """The scenario's route, or a one-leg route over its avoidance leg."""
    if scenario.route is not None:
        return scenario.route
    return Route(waypoints=(scenario.start, scenario.end), tf_sched=(scenario.tf_sched,))


def maneuver_origin(scenario: Scenario) -> float:
    """Nominal mission time of the scenario's maneuver start (t = 0 of its obstacle motions)."""
    route = route_of(scenario)
    w = scenario.sensing.window_s
    t = 0.0
    for i in range(scenario.avoid_leg):
        t += route.tf_sched[i]
        if (i + 1) in route.hover_at:
            t += w
    return t + (scenario.detect_time or 0.0)


def mission_config(scenario: Scenario, options: MissionOptions) -> Config:
    return scenario.config(options.nstep)


def padded_prisms(scenario: Scenario, options: MissionOptions) -> int:
    n = len(scenario.room.prisms)
    return max(n, ROOM_PAD) if options.pad_prisms is None else options.pad_prisms


# ----------------------------------------------------------------------------- simulation


class _Abort(Exception):
    pass


class _Simulation:
    def __init__(self, scenario: Scenario, options: MissionOptions):
        self.sc = scenario
        self.opt = options
        self.route = route_of(scenario)
        self.wps = [np.asarray(w, float) for w in self.route.waypoints]
        sens = scenario.sensing
        self.window = sens.window_s
        self.period = options.sense_period or 1.0 / sens.rate_hz
        self.m_window = num_samples(1.0 / self.period, self.window)
        self.history = max(options.history_s, self.window)
        self.max_samples = num_samples(1.0 / self.period, self.history) + 2
        self.usable = max(self.m_window, 1 + mt.MIN_DOF)  # samples that make a new track
        self.t_origin = maneuver_origin(scenario)
        self.appear = (self.t_origin - self.window) if scenario.detect_time is not None else -np.inf
        self.config = mission_config(scenario, options)
        self.pad_prisms = padded_prisms(scenario, options)
        self.slots = max(options.pad_obstacles, 1)
        self.a = _weight(options.a, scenario.a)
        self.b = _weight(options.b, scenario.b)
        self.decel = options.brake_decel or scenario.a_max
        self.hold_s = options.hold_s if options.hold_s is not None else self.window
        centers = np.reshape([p.center for p in scenario.room.prisms], (-1, 3))
        halves = np.reshape([p.half for p in scenario.room.prisms], (-1, 3))
        self.prism_c, self.prism_h = centers, halves
        self.stream = mt.SensorStream(
            scenario.obstacles, t_origin=self.t_origin, t_first=-self.window, period=self.period,
            sigma=sens.sigma if sens.sigma > 0 else 1e-6, dropout_prob=options.dropout_prob,
            pad_to=self.slots, seed=options.seed,
        )
        floor = [o.d_safety if options.spec_floor else 0.0 for o in scenario.obstacles]
        self.tracks = [mt.Track(index=k, name=o.name, radius=o.radius, d_floor=floor[k])
                       for k, o in enumerate(scenario.obstacles)]
        self.events, self.solves, self.conflicts, self.plans = [], [], [], []
        self.pieces = []
        self.tick = 0  # next sensor tick index
        self.leg = 0
        self.retries = 0
        self.leg_start_time = {}
        self.leg_sched_end = 0.0
        self.status = "completed"
        self.detect_pending = scenario.detect_time is not None
        self.last_check = -np.inf
        self.problem_template = scenario.problem_with(
            mt.empty_obstacles(self.slots), pad_prisms=self.pad_prisms, a=self.a, b=self.b
        )

    # ------------------------------------------------------------------ logging and state

    def log(self, T, _event, **info):
        self.events.append({"time": round(float(T), 4), "event": _event, **_clean(info)})

    def set_plan(self, path: Path, kind: str, T: float):
        if getattr(self, "plan", None) is not None and T > self.plan_from + 1e-12:
            self.pieces.append(self.plan.slice(self.plan_from, T))
        self.plan, self.plan_kind, self.plan_from = path, kind, T

    def flown(self, T=None) -> Path:
        pieces = list(self.pieces)
        if getattr(self, "plan", None) is not None:
            end = self.plan.end if T is None else T
            if end > self.plan_from + 1e-12:
                pieces.append(self.plan.slice(self.plan_from, end))
        return concat(pieces) if pieces else hover(self.wps[0], -self.window, 0.0)

    def position(self, T):
        return self.plan.at(T)[0]

    def velocity(self, T):
        """Current velocity (left-continuous: the segment just flown)."""
        if T > self.plan_from + 1e-9:
            return self.plan.velocity(T)[0]
        if self.pieces:
            return self.pieces[-1].velocity(self.pieces[-1].end)[0]
        return np.zeros(3)

    # ------------------------------------------------------------------ sensing

    def sample(self, j):
        T = self.stream.time(j)
        uav = self.position(T)
        meas, ok, truth = self.stream.measure(j)
        if not self.tracks:
            return T, []
        in_range = np.linalg.norm(truth - uav, axis=-1) <= self.sc.sensing.range_m
        seen = ok & in_range & (T >= self.appear - 1e-9)
        if self.opt.occlusion and seen.any():
            seen &= mt.line_of_sight(uav, truth, self.prism_c, self.prism_h)
        got = []
        for k, tr in enumerate(self.tracks):
            if seen[k]:
                tr.add(T, meas[k])
                got.append(k)
        return T, got

    def corridor(self, T, got):
        """Corridor test of the fitted tracks sampled at T; returns tracks whose refit is due."""
        sig_m = self.sc.sensing.sigma
        due = []
        for k in got:
            tr = self.tracks[k]
            if tr.fit is None:
                continue
            z = tr.positions[-1]
            phi = np.array([(T - tr.fit["t_ref"]) ** i for i in range(tr.fit["coeffs"].shape[-1])])
            mean = tr.fit["coeffs"] @ phi
            var = np.einsum("d,ade,e->a", phi, tr.fit["cov"], phi)
            tol = self.opt.corridor_sigmas * np.sqrt(sig_m**2 + np.maximum(var, 0.0))
            tol = tol + self.opt.corridor_margin
            dev = np.abs(z - mean)
            if np.any(dev > tol):
                if tr.exceed == 0:
                    tr.first_exceed = T
                tr.exceed += 1
                if tr.exceed == self.opt.corridor_hits and not tr.pending_refit:
                    tr.prev_onset = tr.onset
                    tr.onset = tr.first_exceed - self.period
                    tr.pending_refit = True
                    self.log(T, "corridor_exit", obstacle=tr.name,
                             deviation=float(np.max(dev - tol + self.opt.corridor_margin)),
                             deviation_vector=(z - mean).tolist(), tolerance=tol.tolist(),
                             onset=tr.onset)
            else:
                tr.exceed = 0
            if tr.pending_refit and tr.samples_since(tr.onset) >= 1 + mt.MIN_DOF:
                due.append(k)
        return due

    def new_tracks(self):
        return [tr for tr in self.tracks if tr.fit is None and len(tr.times) >= self.usable]

    # ------------------------------------------------------------------ fitting

    def usable_tracks(self, T, at_waypoint=False):
        """Tracks that enter a fit: fitted before, sampled for a window, or (at a waypoint
        decision) sampled at least ``MIN_TRACK`` times in the last window."""
        out = []
        for tr in self.tracks:
            recent = tr.samples_since(T - self.window) if at_waypoint else 0
            if len(tr.times) >= self.usable or (tr.fit is not None and tr.times) or \
                    recent >= MIN_TRACK:
                out.append(tr)
        if len(out) > self.slots:  # keep the K closest to the UAV
            p = self.position(T)
            out.sort(key=lambda tr: np.linalg.norm(tr.positions[-1] - p))
            self.log(T, "too_many_tracks", kept=[tr.name for tr in out[: self.slots]],
                     dropped=[tr.name for tr in out[self.slots:]])
            out = out[: self.slots]
        return out

    def fit(self, T, horizon, at_waypoint=False, log=True):
        """Fits every usable track; returns ``(Obstacles, Prediction, tracks)`` or Nones.

        A track re-fitted after a corridor exit is first fitted over its history before the
        exit (a smooth motion, e.g. an acceleration the window could not reveal); when that fit
        is inconsistent with the sensor noise (chi-square), the exit is taken as a change of
        motion and the track is fitted from the samples after it.
        """
        tracks = self.usable_tracks(T, at_waypoint)
        if not tracks:
            return None, None, []
        kw = dict(window_s=self.history, sigma=self.sc.sensing.sigma or 1e-6, slots=self.slots,
                  max_samples=self.max_samples, params=self.opt.safety,
                  inflation=self.opt.inflation, horizon=horizon, alpha=self.opt.fit_alpha,
                  max_order=self.opt.max_order, buffer=self.opt.safety_buffer)
        smooth = [tr.prev_onset if tr.pending_refit else tr.onset for tr in tracks]
        obstacles, info, raw = mt.fit_tracks(tracks, T, onsets=smooth, **kw)
        change = [tr.pending_refit and not r["consistent"] for tr, r in zip(tracks, raw)]
        for tr, ch in zip(tracks, change):
            if tr.pending_refit:
                self.log(T, "motion_change" if ch else "motion_smooth", obstacle=tr.name,
                         onset=tr.onset if ch else tr.prev_onset)
                if not ch:
                    tr.onset = tr.prev_onset
        if any(change):
            obstacles, info, raw = mt.fit_tracks(tracks, T, onsets=[tr.onset for tr in tracks],
                                                 **kw)
        for tr, r in zip(tracks, raw):
            tr.fit = r
            tr.pending_refit = False
            tr.exceed = 0
        pred = Prediction.from_obstacles(obstacles, T, names=[tr.name for tr in tracks])
        if log:
            self.log(T, "track_fit", tracks=info)
        return obstacles, pred, tracks

    # ------------------------------------------------------------------ solving

    def side_normal(self, start, end, conflict: "object", pred: Prediction):
        """Unit horizontal normal of the leg, towards the side passing behind the obstacle."""
        d = np.asarray(end) - np.asarray(start)
        n = np.array([-d[1], d[0], 0.0])
        if np.linalg.norm(n) < 1e-9:
            n = np.array([1.0, 0.0, 0.0])
        n = n / np.linalg.norm(n)
        side = 0.0
        if conflict is not None and conflict.obstacle >= 0:
            j = conflict.obstacle
            v = pred.velocity(conflict.time)[0, j]
            if abs(v @ n) > 0.1:
                side = -np.sign(v @ n)
            else:
                off = (conflict.obstacle_position - conflict.uav_position) @ n
                if abs(off) > 0.05:
                    side = -np.sign(off)
        if side == 0.0:  # head-on or static on the line: the side with more room
            p = conflict.uav_position if conflict is not None else 0.5 * (start + end)
            free = []
            for s in (1.0, -1.0):
                q = p + s * 1.5 * n
                dist = np.min(_box_dist(q, self.prism_c, self.prism_h + self.sc.room.clearance))
                free.append(dist)
            side = 1.0 if free[0] >= free[1] else -1.0
        return side * n

    def initial_guesses(self, start, end, tf_sched, init_path, conflict, pred):
        """Warm starts: the remaining plan (re-plans), else the scheduled straight line.

        With ``starts="auto"`` the straight line is bent by 5 cm to the side that passes behind
        the obstacle and is offered flown in ``tf_sched`` and in ``1.5 tf_sched`` (slower: the
        solution that lets the obstacle cross first, which large ``b`` prefers, is only reached
        from a slower timing), and in 3D also bent upward. Returns ``[(name, positions, tf)]``.
        """
        n = self.config.nstep
        s = np.linspace(0.0, 1.0, n)
        guesses = []
        tf0 = tf_sched
        if init_path is not None and init_path.times.shape[0] > 2 and not _is_straight(init_path):
            t, p = init_path.resample(n)
            p[0], p[-1] = start, end
            guesses.append(("remaining plan", p, t[-1] - t[0]))
        elif init_path is not None:
            tf0 = max(init_path.end - init_path.start, 1e-3)
        line = np.asarray(start)[None] + s[:, None] * (np.asarray(end) - np.asarray(start))[None]
        if self.opt.starts == "single":
            return guesses or [("scheduled", line, tf0)]
        bump = 0.05 * np.sin(np.pi * s)[:, None]
        normal = self.side_normal(start, end, conflict, pred)
        guesses.append(("scheduled", line + bump * normal[None], tf0))
        guesses.append(("scheduled, slower", line + bump * normal[None], 1.5 * tf0))
        guesses.append(("scheduled, slower, other side", line - bump * normal[None], 1.5 * tf0))
        if not self.sc.horizontal_only:
            guesses.append(("scheduled, up", line + bump * np.array([0.0, 0.0, 1.0])[None], tf0))
        return guesses

    def solve_leg(self, T, start, end, v_start, tf_sched, obstacles, pred, conflict, init_path,
                  reason):
        """Solves the avoidance NLP for the leg from the current state; returns a Path or None."""
        leg = make_leg(start, end, tf_sched, v_start=v_start)
        problem = self.problem_template._replace(leg=leg, obstacles=obstacles)
        guesses = self.initial_guesses(start, end, tf_sched, init_path, conflict, pred)
        attempts, best = [], None
        total = 0.0
        queue = list(guesses)
        while queue:
            name, pos, tf0 = queue.pop(0)
            init = (np.asarray(pos, np.float64), np.asarray(tf0, np.float64))
            t0 = _time.perf_counter()
            try:
                sol = solve(problem, self.config, self.opt.solver, init=init)
                jax.block_until_ready(sol.x)
                status = Status(int(sol.status)).name
                msg = None
            except InvalidProblemError as e:
                sol, status, msg = None, "INVALID", str(e)
            wall = _time.perf_counter() - t0
            total += wall
            rec = {"start": name, "wall_time_s": wall, "status": status}
            if msg:
                rec["message"] = msg
            if sol is not None:
                pos_ = np.asarray(sol.positions)
                rec.update(
                    objective=float(sol.objective), tf=float(sol.tf),
                    iterations=int(sol.iterations), kkt_error=float(sol.kkt_error),
                    violation=float(sol.violation),
                    min_obstacle_clearance=float(sol.min_obstacle_clearance),
                    min_prism_clearance=float(sol.min_prism_clearance),
                    max_lateral_deviation=float(np.max(self.leg_lateral(pos_))),
                    max_vertical_deviation=float(np.max(self.leg_vertical(pos_))),
                    min_vertical_deviation=float(np.min(self.leg_vertical(pos_))),
                )
                better = best is None or rec["objective"] < best[0]["objective"]
                if status == "CONVERGED" and better:
                    best = (rec, sol)
                elif (status in ("INFEASIBLE", "ITERATION_LIMIT", "UNVERIFIED")
                      and name.count("(restarted)") < MAX_RESTARTS and rec["violation"] < 0.25
                      and np.isfinite(rec["objective"])
                      and (best is None or rec["objective"] < best[0]["objective"])):
                    # nearly feasible and better than what we have: restart from it (fresh
                    # slacks and multipliers), at most MAX_RESTARTS times
                    queue.insert(0, (name + " (restarted)", pos_, float(sol.tf)))
            attempts.append(rec)
            if status == "INVALID":
                break  # the problem itself is rejected: no start can help
            if name == "remaining plan" and best is not None:
                break  # a re-plan keeps the homotopy of the plan it continues
        record = {
            "time": T, "reason": reason, "start": list(map(float, start)),
            "end": list(map(float, end)), "v_start": list(map(float, v_start)),
            "tf_sched": float(tf_sched), "wall_time_s": total, "attempts": attempts,
        }
        if best is not None:
            record.update({k: best[0][k] for k in (
                "status", "objective", "tf", "iterations", "max_lateral_deviation",
                "max_vertical_deviation", "min_vertical_deviation", "min_obstacle_clearance",
                "min_prism_clearance")})
            record["chosen_start"] = best[0]["start"]
        else:
            last = attempts[-1]
            record.update(status=last["status"], objective=last.get("objective"),
                          tf=last.get("tf"), iterations=last.get("iterations"),
                          max_lateral_deviation=last.get("max_lateral_deviation"),
                          max_vertical_deviation=last.get("max_vertical_deviation"))
        self.solves.append(_clean(record))
        self.log(T, "solve", reason=reason, status=record["status"],
                 wall_time_s=total, objective=record.get("objective"), tf=record.get("tf"),
                 max_lateral_deviation=record.get("max_lateral_deviation"))
        if best is None:
            return None
        sol = best[1]
        path = Path(T + np.asarray(sol.times), np.asarray(sol.positions))
        self.plans.append({"kind": reason, "t0": T, "path": path})
        return path

    def leg_lateral(self, positions):
        return lateral_deviation(positions, self.wps[self.leg], self.wps[self.leg + 1])

    def leg_vertical(self, positions):
        return vertical_deviation(positions, self.wps[self.leg], self.wps[self.leg + 1])

    # ------------------------------------------------------------------ decisions

    def decide_leg(self, T, reason):
        """Waypoint (or retry) decision at rest or passing a waypoint: plans the rest of the leg."""
        start = self.position(T)
        end = self.wps[self.leg + 1]
        v0 = self.velocity(T)
        tf_nom = self.route.tf_sched[self.leg]
        length = np.linalg.norm(self.wps[self.leg + 1] - self.wps[self.leg])
        if reason == "waypoint":
            tf_sched = tf_nom
            self.leg_sched_end = T + tf_nom
        else:  # retry after a hold: the nominal speed of the leg for what is left
            rest = np.linalg.norm(end - start)
            tf_sched = max(self.leg_sched_end - T, rest * tf_nom / max(length, 1e-9))
        sched = straight(start, end, T, tf_sched)
        obstacles, pred, tracks = self.fit(T, tf_sched, at_waypoint=True)
        if pred is None:
            self.log(T, "no_obstacle", leg=self.leg)
            self.set_plan(sched, "scheduled", T)
            self.log(T, "fly_scheduled", leg=self.leg, tf_sched=tf_sched)
            return
        c = check_conflict(sched, pred)
        self.log(T, "conflict_check", path="scheduled leg", **c.as_dict(),
                 obstacle=pred.names[c.obstacle] if c.obstacle >= 0 else None)
        if not c.conflict:
            self.set_plan(sched, "scheduled", T)
            self.log(T, "fly_scheduled", leg=self.leg, tf_sched=tf_sched)
            return
        self.record_conflict(T, c, pred, sched)
        path = self.solve_leg(T, start, end, v0, tf_sched, obstacles, pred, c, None,
                              "avoid" if reason == "waypoint" else "retry")
        if path is not None:
            self.set_plan(path, "avoid", T)
            self.log(T, "fly_plan", kind="avoid", tf=path.end - T)
        else:
            self.fallback(T, pred, "no verified plan")

    def decide_inflight(self, T, reasons):
        """Decision in flight: a new track, a refit after a corridor exit, the detect time, or
        the periodic re-check."""
        self.last_check = T
        end = self.wps[self.leg + 1]
        start = self.position(T)
        v0 = self.velocity(T)
        rest = np.linalg.norm(end - start)
        v_max = self.sc.v_max
        tf_sched = max(self.leg_sched_end - T, rest / v_max, 1e-3)
        quiet = reasons == ["periodic"]
        obstacles, pred, _ = self.fit(T, tf_sched, at_waypoint="detect time" in reasons,
                                      log=not quiet)
        if pred is None:
            return
        remaining = self.plan.slice(T, self.plan.end)
        c = check_conflict(remaining, pred)
        if c.conflict and self.plan_kind != "scheduled" and c.margin > -self.opt.recheck_tolerance:
            c = dataclasses.replace(c, conflict=False)
        if not quiet or c.conflict:
            self.log(T, "conflict_check", path="remaining plan", reasons=reasons, **c.as_dict(),
                     obstacle=pred.names[c.obstacle] if c.obstacle >= 0 else None)
        want = c.conflict or (self.opt.replan_policy == "always" and "corridor" in reasons)
        if not want:
            if not quiet:
                self.log(T, "plan_clear", reasons=reasons)
            return
        if rest < 1e-3:
            self.fallback(T, pred, "conflict at the leg's end")
            return
        if c.conflict:
            self.record_conflict(T, c, pred, remaining)
        kind = "avoid" if self.plan_kind == "scheduled" else "replan"
        path = self.solve_leg(T, start, end, v0, tf_sched, obstacles, pred, c, remaining, kind)
        if path is not None:
            self.set_plan(path, kind, T)
            self.log(T, "fly_plan", kind=kind, tf=path.end - T)
        elif not c.conflict:
            self.log(T, "keep_plan", why="re-plan failed but the current plan is clear")
        else:
            self.fallback(T, pred, "no verified re-plan")

    def record_conflict(self, T, c, pred, path):
        k = self.tracks_by_name(pred.names[c.obstacle]) if c.obstacle >= 0 else None
        self.conflicts.append({
            "time": T, "conflict_time": c.time, "uav_position": c.uav_position.tolist(),
            "obstacle_position": c.obstacle_position.tolist(), "obstacle": k,
            "margin": c.margin, "leg": self.leg,
        })

    def tracks_by_name(self, name):
        for tr in self.tracks:
            if tr.name == name:
                return tr.index
        return None

    def fallback(self, T, pred, why):
        v = self.velocity(T)
        speed = float(np.linalg.norm(v))
        if speed > 1e-6:
            along = brake_along(self.plan, T, speed, self.decel)
            options = [("along path", along)]
            straight_brake = brake_straight(self.position(T), v, T, self.decel)
            options.append(("straight", straight_brake))
            scored = []
            for name, p in options:
                m = check_conflict(p, pred).margin if pred is not None else np.inf
                raw = np.min(prism_distances(p, self.prism_c, self.prism_h,
                                             self.sc.room.clearance)[1]) if len(self.prism_c) \
                    else np.inf
                scored.append((name, p, m, raw))
            # the path-following brake stays where the plan was cleared of prisms; the straight one
            # only when it is prism-clear and predicted safer
            choice = scored[0]
            if scored[0][2] < 0 and scored[1][3] >= 0 and scored[1][2] > scored[0][2]:
                choice = scored[1]
            name, p, margin, _ = choice
            self.set_plan(p, "brake", T)
            self.log(T, "fallback_brake", why=why, mode=name, speed=speed,
                     duration=p.end - T, distance=float(np.sum(np.linalg.norm(
                         np.diff(p.positions, axis=0), axis=-1))),
                     max_deceleration=max_acceleration(p), predicted_margin=margin)
        else:
            self.set_plan(hover(self.position(T), T, self.hold_s), "hold", T)
            self.log(T, "fallback_hold", why=why, duration=self.hold_s)

    # ------------------------------------------------------------------ flying

    def fly(self):
        """Advances along the current plan, sampling the sensors, until it ends.

        In-flight decisions may replace the plan on the way. Returns the plan's kind at its end.
        """
        while True:
            T_next = self.stream.time(self.tick)
            if T_next > self.opt.max_time:
                raise _Abort("timeout")
            if T_next > self.plan.end + 1e-9:
                break
            T, got = self.sample(self.tick)
            self.tick += 1
            due = self.corridor(T, got)
            if self.plan_kind not in ("scheduled", "avoid", "replan"):
                continue
            reasons = []
            if due:
                reasons.append("corridor")
            fresh = self.new_tracks()
            if fresh:
                for tr in fresh:
                    self.log(T, "new_obstacle", obstacle=tr.name, samples=len(tr.times),
                             first_seen=tr.times[0])
                reasons.append("new obstacle")
            if self.detect_pending and T >= self.t_origin - 1e-9 and self.leg == self.sc.avoid_leg:
                self.detect_pending = False
                self.log(T, "sense_window", where="mid-leg (detect time)", window=self.window)
                reasons.append("detect time")
            period = self.opt.refit_period
            if (not reasons and period and T >= self.last_check + period - 1e-9
                    and any(tr.fit is not None for tr in self.tracks)):
                reasons.append("periodic")
            if reasons and T < self.plan.end - 1e-9:
                self.decide_inflight(T, reasons)
        kind = self.plan_kind
        return kind

    def hover_window(self, T, duration, kind="window"):
        self.set_plan(hover(self.position(T), T, duration), kind, T)

    def run(self):
        w = self.window
        t_wall = _time.perf_counter()
        self.plan = None
        self.set_plan(hover(self.wps[0], -w, w), "window", -w)
        self.log(-w, "mission_start", waypoint=0, position=self.wps[0].tolist(), window=w,
                 t_origin=self.t_origin)
        nleg = len(self.route.tf_sched)
        try:
            self.fly()
            self.leg_start_time[0] = 0.0
            self.log(0.0, "sense_window", where="waypoint 0", window=w)
            self.decide_leg(0.0, "waypoint")
            while True:
                kind = self.fly()
                T = self.plan.end
                if kind in ("scheduled", "avoid", "replan"):
                    self.leg += 1
                    self.retries = 0
                    self.log(T, "waypoint_reached", waypoint=self.leg,
                             position=self.wps[self.leg].tolist())
                    if self.leg == nleg:
                        self.set_plan(hover(self.wps[-1], T, 0.0), "done", T)
                        self.log(T, "mission_complete")
                        break
                    if self.leg in self.route.hover_at:
                        self.hover_window(T, w)
                        self.log(T, "hover", waypoint=self.leg, duration=w)
                        self.fly()
                        T = self.plan.end
                        self.extend_window(T)
                        T = self.plan.end
                        self.log(T, "sense_window", where=f"waypoint {self.leg}", window=w)
                    else:
                        self.log(T, "sense_window", where=f"waypoint {self.leg} (in flight)",
                                 window=w)
                    self.leg_start_time[self.leg] = T
                    self.decide_leg(T, "waypoint")
                elif kind == "brake":
                    self.set_plan(hover(self.plan.positions[-1], T, self.hold_s), "hold", T)
                    self.log(T, "fallback_hold", why="stopped", duration=self.hold_s)
                elif kind == "hold":
                    if self.retries >= self.opt.max_retries:
                        self.status = "aborted"
                        self.set_plan(hover(self.plan.positions[-1], T, 0.0), "done", T)
                        self.log(T, "abort", why=f"no verified plan after {self.retries} retries",
                                 position=self.plan.positions[-1].tolist(), leg=self.leg)
                        break
                    self.retries += 1
                    self.log(T, "retry", attempt=self.retries, of=self.opt.max_retries)
                    self.decide_leg(T, "retry")
                else:  # pragma: no cover - defensive
                    raise _Abort(f"unexpected plan kind {kind}")
        except _Abort as e:
            self.status = "timeout" if str(e) == "timeout" else "aborted"
            T = self.stream.time(self.tick - 1) if self.tick else 0.0
            self.set_plan(self.plan.slice(self.plan_from, min(T, self.plan.end)), "done",
                          self.plan_from)
            self.log(T, "abort", why=str(e))
        wall = _time.perf_counter() - t_wall
        return self.result(wall)

    def extend_window(self, T):
        """At the end of a hover window: wait for obstacles seen only during part of it."""
        partial_ = [tr for tr in self.tracks if tr.fit is None and 0 < len(tr.times) < self.usable
                    and tr.times[-1] >= T - 2 * self.period]
        if partial_:
            need = max(self.usable - len(tr.times) for tr in partial_)
            extra = need * self.period
            self.log(T, "window_extended", by=extra, obstacles=[tr.name for tr in partial_])
            self.hover_window(T, extra)
            self.fly()

    # ------------------------------------------------------------------ results

    def result(self, wall) -> MissionResult:
        path = self.flown()
        self.pieces = [path]
        legs = self.leg_summaries(path)
        obs = []
        for k, spec in enumerate(self.sc.obstacles):
            breaks = [c.time + self.t_origin for c in spec.changes]
            d, t = true_min_distance(path, lambda T, s=spec: s.position(T - self.t_origin), breaks)
            fits = [e for e in self.events if e["event"] == "track_fit"]
            assigned = [f["d_safety"] for e in fits for f in e["tracks"]
                        if f["obstacle"] == spec.name]
            obs.append({
                "obstacle": spec.name, "min_distance": d, "time": t,
                "d_safety_spec": spec.d_safety,
                "d_safety_assigned_max": max(assigned) if assigned else None,
                "ok": d >= spec.d_safety - 1e-6,
                "uav_position": path.at(t)[0].tolist(),
                "obstacle_position": spec.position(np.array([t - self.t_origin]))[0].tolist(),
            })
        prisms = []
        if len(self.prism_c):
            raw, infl = prism_distances(path, self.prism_c, self.prism_h, self.sc.room.clearance)
            zrange = (self.prism_c[:, 2] + self.prism_h[:, 2] + self.sc.room.clearance)
            for j, p in enumerate(self.sc.room.prisms):
                prisms.append({
                    "prism": p.name, "min_distance": float(raw[j]),
                    "min_clearance_distance": float(infl[j]),
                    "counts": True,
                    "ok": bool(infl[j] >= -1e-6),
                    "inflated_top": float(zrange[j]),
                })
        return MissionResult(
            scenario=self.sc, options=self.opt, status=self.status, events=self.events,
            solves=self.solves, path=path, t_origin=self.t_origin, legs=legs,
            obstacle_distances=_clean(obs), prism_distances=_clean(prisms),
            conflicts=_clean(self.conflicts), plans=self.plans, wall_time=wall,
            config=self.config,
        )

    def leg_summaries(self, path):
        out = []
        reached = {e["waypoint"]: e["time"] for e in self.events
                   if e["event"] == "waypoint_reached"}
        for i, t0 in sorted(self.leg_start_time.items()):
            t1 = reached.get(i + 1, path.end)
            seg = path.slice(t0, t1)
            a, b = self.wps[i], self.wps[i + 1]
            nominal = self.route.tf_sched[i]
            out.append({
                "index": i, "from": a.tolist(), "to": b.tolist(), "t_start": t0, "t_end": t1,
                "completed": (i + 1) in reached,
                "duration": t1 - t0, "tf_sched": nominal,
                "max_lateral_deviation": float(np.max(lateral_deviation(seg.positions, a, b))),
                "max_vertical_deviation": float(np.max(vertical_deviation(seg.positions, a, b))),
                "min_vertical_deviation": float(np.min(vertical_deviation(seg.positions, a, b))),
                "max_height": float(np.max(seg.positions[:, 2])),
                "max_speed": float(np.max(seg.speed_profile()[1], initial=0.0)),
                "avoidance_tf": (t1 - self.t_origin) if i == self.sc.avoid_leg else None,
            })
        return out


def _box_dist(q, centers, halves):
    d = np.abs(np.asarray(q)[None] - centers) - halves
    return np.sqrt(np.sum(np.maximum(d, 0.0) ** 2, axis=-1)) + np.minimum(np.max(d, axis=-1), 0.0)


def _is_straight(path: Path) -> bool:
    p = path.positions
    if p.shape[0] <= 2:
        return True
    dev = lateral_deviation(p, p[0], p[-1])
    vert = np.abs(vertical_deviation(p, p[0], p[-1]))
    return float(max(dev.max(), vert.max())) < 1e-6


def run_mission(scenario: Scenario, options: MissionOptions | None = None) -> MissionResult:
    """Flies ``scenario``'s route in closed loop (see the module docstring).

    Raises:
      PreflightError: a leg of the route fails the pre-flight check (nothing is flown).
      JaxavoidError: invalid scenario data (e.g. a route whose legs cannot be built).
    """
    options = options or MissionOptions()
    scenario = preflight(scenario, mode=options.preflight)
    if not jax.config.jax_enable_x64:
        raise JaxavoidError("run_mission needs float64: call "
                            "jax.config.update('jax_enable_x64', True) first")
    if options.replan_policy not in ("conflict", "always"):
        raise JaxavoidError(f"options.replan_policy = {options.replan_policy!r}: "
                            "must be 'conflict' or 'always'")
    if options.starts not in ("auto", "single"):
        raise JaxavoidError(f"options.starts = {options.starts!r}: must be 'auto' or 'single'")
    return _Simulation(scenario, options).run()


def warmup(scenario: Scenario, options: MissionOptions | None = None) -> float:
    """Compiles the solver for the scenario's shape (one solve); returns the wall time, s."""
    options = options or MissionOptions()
    sim = _Simulation(scenario, options)
    t0 = _time.perf_counter()
    leg = make_leg(scenario.start, scenario.end, scenario.tf_sched,
                   v_start=np.zeros(3))
    problem = sim.problem_template._replace(leg=leg)
    n = sim.config.nstep
    s = np.linspace(0, 1, n)[:, None]
    line = np.asarray(scenario.start) + s * (np.asarray(scenario.end) - np.asarray(scenario.start))
    sol = solve(problem, sim.config, options.solver,
                init=(np.asarray(line, np.float64), np.asarray(scenario.tf_sched, np.float64)))
    jax.block_until_ready(sol.x)
    return _time.perf_counter() - t0
