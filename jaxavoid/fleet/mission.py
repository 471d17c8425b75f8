"""A fleet flying its scenario in closed loop: every UAV senses the people, plans each leg
against the others' shared plans, and waits in a hover when it cannot.

The fleet clock T starts at 0. Every UAV waits at its first waypoint until its start delay,
then flies its route leg by leg, stopping at each waypoint to sense (the paper's pipeline:
at a waypoint it senses, fits the people's tracks and plans the next leg). A *decision* takes
every UAV that is at a waypoint and due at the same time T:

1. it senses every person over the last sensing window (noisy samples of the true motion at
   the scenario's rate and noise) and fits a track (:func:`jaxavoid.perception.perceive`,
   safety distance the scenario's ``d_safety`` plus ``inflation`` standard deviations);
2. the deciders plan their next legs together with :func:`~jaxavoid.fleet.plan.plan_fleet`
   (``scheme``), against the people's predictions and the *committed* plans of every other
   UAV (:class:`~jaxavoid.fleet.members.FixedPlan`);
3. a decider commits its plan only when it converged, verified, and keeps clear, by the
   exact pairwise check, of every other commitment, the current hovers of the deciders that
   do not commit included. A UAV that does not commit keeps hovering at its waypoint and tries
   again ``wait`` seconds later, at most ``max_retries`` times, then aborts there.

Why this is safe between UAVs: a commitment is a leg's plan held at its end (the UAV hovers at
the waypoint until it commits its next leg), and a new commitment must keep clear of all the
others, so the committed plans are pairwise clear at every time, including the hovers of the
UAVs that could not plan. Every UAV's flown path is the chain of its commitments.

Scored afterwards, by code independent of the planner: the exact pairwise closest approach of
the flown paths against the required separations, and the distance of each UAV to each
person's *true* motion (a lower bound from samples every 5 ms) against the safety distance and
against the two radii (a collision). The people's true motion may differ from the fitted
tracks (a person who turns); the fleet loop re-senses at waypoints only, not in flight.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import FleetError
from ..perception.motion import Motion, motion_from_spec, position, stack_motions, velocity
from ..perception.pipeline import perceive
from ..perception.sensor import make_sensor
from ..problem import Obstacles, make_leg, make_obstacles, make_problem
from ..world.fleet_scenario import FleetScenario, obstacle_coeffs_at, shift_polynomial
from ..world.route import path_length
from .members import FixedPlan, FleetMember, required_separation
from .plan import SCHEMES, FleetPlan, plan_fleet
from .separation import TimedPath, conflicts, pairwise_approaches


@dataclasses.dataclass(frozen=True)
class FleetMissionOptions:
    """Settings of :func:`run_fleet_mission`.

    Attributes:
      scheme: deconfliction scheme of each decision (:data:`~jaxavoid.fleet.plan.SCHEMES`).
      nstep: collocation points per leg.
      wait: seconds a UAV that could not commit hovers before it tries again.
      max_retries: tries after the first before a UAV aborts.
      inflation: standard deviations of the track prediction added to the safety distance.
      seed: seed of the sensor noise.
    """

    scheme: str = "priority"
    nstep: int = 30
    wait: float = 1.0
    max_retries: int = 10
    inflation: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise FleetError("options.scheme", self.scheme, f"must be one of {SCHEMES}")
        if isinstance(self.nstep, bool) or not isinstance(self.nstep, int) or self.nstep < 4:
            raise FleetError("options.nstep", self.nstep, "must be an integer >= 4")
        if not (np.isfinite(self.wait) and self.wait > 0):
            raise FleetError("options.wait", self.wait, "must be > 0 s")
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int) \
                or self.max_retries < 0:
            raise FleetError("options.max_retries", self.max_retries, "must be an integer >= 0")
        if not (np.isfinite(self.inflation) and self.inflation >= 0):
            raise FleetError("options.inflation", self.inflation, "must be >= 0")


@dataclasses.dataclass(frozen=True)
class Decision:
    """One decision: its time (s), the deciders, the planner's rounds (batch size and wall
    time in seconds of each), its whole planning time (s), who committed and why the others
    did not."""

    time: float
    deciders: tuple[str, ...]
    batches: tuple[int, ...]
    solve_seconds: float
    committed: tuple[str, ...]
    waiting: dict
    round_seconds: tuple[float, ...] = ()


@dataclasses.dataclass(frozen=True)
class FleetMissionResult:
    """The flown fleet and its scores (metres, seconds).

    Attributes:
      scenario, scheme: what was flown, and how it deconflicted.
      names: the UAVs' names.
      flown: each UAV's flown path on the fleet clock (waits and hovers included).
      outcome: per UAV ``"completed"`` or ``"aborted: <reason>"``.
      arrivals: per UAV its arrival at its last waypoint (``nan`` if it aborted).
      decisions: every :class:`Decision`.
      distances, required: ``(U, U)`` exact minimum distances of the flown paths and the
        required separations.
      people_clearance: ``(U, K)`` smallest distance to each person's true motion minus the
        person's safety distance.
      people_gap: ``(U, K)`` smallest distance to each person minus the two radii (below 0 is
        a collision).
      wall_seconds: the run's wall time.
      route_lengths: per UAV the length of its straight route, metres.
    """

    scenario: str
    scheme: str
    names: tuple[str, ...]
    flown: tuple[TimedPath, ...]
    outcome: tuple[str, ...]
    arrivals: np.ndarray
    decisions: tuple[Decision, ...]
    distances: np.ndarray
    required: np.ndarray
    people_clearance: np.ndarray
    people_gap: np.ndarray
    wall_seconds: float
    route_lengths: tuple[float, ...] = ()

    @property
    def separation_violations(self) -> int:
        """Pairs of UAVs that came closer than their separation."""
        gap = self.distances - self.required
        return int(np.sum(np.triu(gap < -1e-6, 1)))

    @property
    def collisions(self) -> int:
        """(UAV, person) pairs that touched."""
        return int(np.sum(self.people_gap < 0))

    @property
    def safe(self) -> bool:
        """No separation violation and no collision."""
        return self.separation_violations == 0 and self.collisions == 0

    def report(self) -> dict:
        """A JSON-ready summary."""
        gap = self.distances - self.required
        np.fill_diagonal(gap, np.inf)
        lengths = [path_length(p.nodes) for p in self.flown]
        rounds = [t for d in self.decisions for t in d.round_seconds]
        return dict(
            scenario=self.scenario, scheme=self.scheme, safe=self.safe,
            separation_violations=self.separation_violations, collisions=self.collisions,
            min_separation_margin_m=float(np.min(gap)),
            min_people_clearance_m=float(np.min(self.people_clearance, initial=np.inf)),
            mission_s=float(np.nanmax(self.arrivals)) if np.any(np.isfinite(self.arrivals))
            else None,
            solve_s=float(sum(d.solve_seconds for d in self.decisions)),
            decisions=len(self.decisions), rounds=len(rounds),
            round_s_mean=float(np.mean(rounds)) if rounds else 0.0,
            round_s_max=float(np.max(rounds)) if rounds else 0.0,
            added_m=float(sum(lengths) - sum(self.route_lengths)), wall_s=self.wall_seconds,
            uavs=[dict(name=n, outcome=o, arrival_s=None if not np.isfinite(a) else float(a),
                       path_m=length, added_m=length - route)
                  for n, o, a, length, route in zip(self.names, self.outcome, self.arrivals,
                                                    lengths, self.route_lengths, strict=True)])


def _shifted(motion: Motion, t0: float) -> Motion:
    """The motion on a clock whose 0 is the fleet time ``t0`` (seconds)."""
    coeffs = np.asarray(motion.coeffs).copy()
    coeffs[0] = shift_polynomial(coeffs[0], t0)
    breaks = np.asarray(motion.breaks) - t0
    return Motion(breaks=jnp.asarray(breaks), coeffs=jnp.asarray(coeffs))


class _Loop:
    """The mission's state: commitments, flown paths, legs, retries, the decision log."""

    def __init__(self, scenario: FleetScenario, options: FleetMissionOptions):
        self.scenario, self.options = scenario, options
        self.uavs = scenario.uavs
        count = len(self.uavs)
        self.config = scenario.config(options.nstep)
        self.room = scenario.room.to_room()
        self.required = required_separation([], scenario.margin, [u.radius for u in self.uavs])
        self.commit = [TimedPath([0.0], np.asarray(u.waypoints[0], float)[None])
                       for u in self.uavs]
        self.flown = [([0.0], [np.asarray(u.waypoints[0], float)]) for u in self.uavs]
        self.leg = [0] * count
        self.due = [float(u.start_delay) for u in self.uavs]
        self.retries = [0] * count
        self.outcome: list[str | None] = [None] * count
        self.arrivals = np.full(count, np.nan)
        self.decisions: list[Decision] = []
        segments = 1 + max([len(o.changes) for o in scenario.obstacles] + [0])
        self.motions = [motion_from_spec(o, max_segments=segments) for o in scenario.obstacles]
        self.capacity = 1 << (count - 1).bit_length()
        self.key = jax.random.PRNGKey(options.seed)

    def run(self) -> None:
        while any(o is None for o in self.outcome):
            now = min(d for d, o in zip(self.due, self.outcome, strict=True) if o is None)
            deciders = [k for k, o in enumerate(self.outcome)
                        if o is None and self.due[k] <= now + 1e-9]
            self.decide(now, deciders)

    def people(self, now: float) -> Obstacles:
        """The people's fitted tracks at fleet time ``now``, on the clock of ``now``."""
        spec = self.scenario.obstacles
        if not spec:
            return make_obstacles()
        sensing = self.scenario.sensing
        self.key, sub = jax.random.split(self.key)
        return perceive(sub, stack_motions([_shifted(m, now) for m in self.motions]),
                        [o.radius for o in spec], rate_hz=sensing.rate_hz,
                        window_s=sensing.window_s, end_time=0.0,
                        sensor=make_sensor(sensing.sigma), inflation=self.options.inflation,
                        d_safety=[o.d_safety for o in spec]).obstacles

    def member(self, k: int, now: float, people: Obstacles) -> FleetMember:
        uav, leg = self.uavs[k], self.leg[k]
        rest = np.zeros(3)
        problem = make_problem(
            self.room, make_leg(uav.waypoints[leg], uav.waypoints[leg + 1], uav.tf_sched[leg],
                                v_start=rest, v_end=rest),
            v_max=uav.v_max, a_max=uav.a_max, a=uav.a, b=uav.b, obstacles=people)
        return FleetMember(problem, start_time=now, radius=uav.radius, name=uav.name)

    def decide(self, now: float, deciders: list[int]) -> None:
        people = self.people(now)
        others = [k for k in range(len(self.uavs)) if k not in deciders]
        fixed = [FixedPlan(self.commit[k], self.uavs[k].radius, self.uavs[k].name)
                 for k in others]
        members = [self.member(k, now, people) for k in deciders]
        start = time.perf_counter()
        plan = plan_fleet(members, self.config, scheme=self.options.scheme,
                          margin=self.scenario.margin, fixed=fixed, capacity=self.capacity)
        seconds = time.perf_counter() - start
        accepted, waiting = self.accepted(plan, deciders)
        for i, k in enumerate(deciders):
            if i in accepted:
                self.fly(k, plan.paths[i])
            else:
                self.hold(k, now)
        self.decisions.append(Decision(
            now, tuple(self.uavs[k].name for k in deciders),
            tuple(r.batch_size for r in plan.rounds), seconds,
            tuple(self.uavs[deciders[i]].name for i in sorted(accepted)),
            {self.uavs[deciders[i]].name: why for i, why in waiting.items()},
            tuple(r.solve_seconds for r in plan.rounds)))

    def accepted(self, plan: FleetPlan, deciders: list[int]) -> tuple[set[int], dict]:
        """The deciders (indices into ``deciders``) that may commit, and why the others may
        not: each committed plan keeps clear of every commitment and of the hovers of the
        deciders that stay."""
        waiting: dict[int, str] = {}
        for i in range(len(deciders)):
            if plan.aborted[i]:
                waiting[i] = "no verified plan"
            elif i in plan.refused:
                waiting[i] = "refused: " + plan.refused[i]
        for i, j, _, _ in plan.conflicts:
            waiting.setdefault(i if j >= len(deciders) else j, "conflict after the rounds")
        while True:
            paths = [plan.paths[i] if i not in waiting else self.commit[k]
                     for i, k in enumerate(deciders)]
            count = len(self.uavs)
            everyone = [self.commit[k] for k in range(count)]
            for i, k in enumerate(deciders):
                everyone[k] = paths[i]
            clash = conflicts(everyone, self.required, hold=True)
            moved = {deciders.index(k) for c in clash for k in c[:2]
                     if k in deciders and deciders.index(k) not in waiting}
            if not moved:
                return set(range(len(deciders))) - set(waiting), waiting
            waiting[max(moved)] = "its plan meets a UAV that stays"

    def fly(self, k: int, path: TimedPath) -> None:
        times, nodes = self.flown[k]
        times.extend(path.times.tolist())
        nodes.extend(list(path.nodes))
        self.commit[k] = path
        self.leg[k] += 1
        self.retries[k] = 0
        self.due[k] = float(path.times[-1])
        if self.leg[k] == self.uavs[k].legs:
            self.outcome[k] = "completed"
            self.arrivals[k] = self.due[k]

    def hold(self, k: int, now: float) -> None:
        self.retries[k] += 1
        if self.retries[k] > self.options.max_retries:
            self.outcome[k] = (f"aborted: no clear plan for leg {self.leg[k]} after "
                               f"{self.options.max_retries} retries")
        self.due[k] = now + self.options.wait

    def result(self, wall: float) -> FleetMissionResult:
        flown = tuple(TimedPath(*_strictly_increasing(t, q)) for t, q in self.flown)
        dist, _ = pairwise_approaches(list(flown), hold=True)
        clearance, gap = _people_scores(self.scenario, flown, self.motions)
        return FleetMissionResult(
            self.scenario.name, self.options.scheme, tuple(u.name for u in self.uavs), flown,
            tuple(self.outcome), self.arrivals, tuple(self.decisions), dist, self.required,
            clearance, gap, wall,
            tuple(path_length(u.waypoints) for u in self.uavs))


def _strictly_increasing(times: list, nodes: list) -> tuple[np.ndarray, np.ndarray]:
    """A flown path's nodes with repeated times merged (a commitment starts where the wait
    before it ended)."""
    t = np.asarray(times, float)
    q = np.asarray(nodes, float)
    keep = np.r_[np.diff(t) > 1e-9, True]
    return t[keep], q[keep]


def _people_scores(scenario: FleetScenario, flown: tuple[TimedPath, ...],
                   motions: list[Motion]) -> tuple[np.ndarray, np.ndarray]:
    """``(U, K)`` smallest distance minus the safety distance, and minus the two radii, of each
    flown path to each person's true motion: a lower bound, the smallest of samples every 5 ms
    less the distance the two can close in one sample step at their top speeds."""
    count, people = len(flown), len(motions)
    clearance = np.full((count, people), np.inf)
    gap = np.full((count, people), np.inf)
    if not people:
        return clearance, gap
    end = max(p.times[-1] for p in flown)
    t = np.linspace(0.0, end, int(end / 0.005) + 2)
    step = t[1] - t[0]
    for j, (spec, motion) in enumerate(zip(scenario.obstacles, motions, strict=True)):
        truth = np.asarray(position(motion, t))
        person_speed = float(np.max(np.linalg.norm(np.asarray(velocity(motion, t)), axis=1)))
        for k, path in enumerate(flown):
            own = np.diff(path.nodes, axis=0) / np.diff(path.times)[:, None]
            speed = float(np.max(np.linalg.norm(own, axis=1), initial=0.0)) + person_speed
            low = float(np.min(np.linalg.norm(path.position(t) - truth, axis=1))) - speed * step
            clearance[k, j] = low - spec.d_safety
            gap[k, j] = low - spec.radius - scenario.uavs[k].radius
    return clearance, gap


def run_fleet_mission(scenario: FleetScenario,
                      options: FleetMissionOptions | None = None) -> FleetMissionResult:
    """Flies ``scenario`` in closed loop (see the module docstring) and scores it."""
    options = FleetMissionOptions() if options is None else options
    loop = _Loop(scenario, options)
    start = time.perf_counter()
    loop.run()
    return loop.result(time.perf_counter() - start)


def mission_plan(result: FleetMissionResult, scenario: FleetScenario) -> FleetPlan:
    """The flown mission as a :class:`~jaxavoid.fleet.plan.FleetPlan` for the figures of
    :mod:`jaxavoid.fleet.figures` (the people on the fleet clock; no solutions)."""
    members = scenario.members(0)
    # The figures draw the people from member 0's obstacles on its clock: put it at T = 0.
    members = [dataclasses.replace(m, start_time=0.0) if i == 0 else m
               for i, m in enumerate(members)]
    if scenario.obstacles:
        first = members[0]
        obstacles = make_obstacles([obstacle_coeffs_at(o, 0.0) for o in scenario.obstacles],
                                   [o.d_safety for o in scenario.obstacles])
        members[0] = dataclasses.replace(first, problem=first.problem._replace(
            obstacles=obstacles))
    aborted = np.array([o.startswith("aborted") for o in result.outcome])
    clashes = tuple(conflicts(list(result.flown), result.required, hold=True))
    return FleetPlan(result.scheme, tuple(members), (None,) * len(members), result.flown,
                     aborted, result.distances, result.required, clashes, ())
