"""Generated rooms as missions: the solver campaign's cases flown through the mission runner.

:func:`generated_scenarios` turns the cases of :func:`~jaxavoid.campaign.generator.generate`
into :class:`~jaxavoid.world.Scenario` values: the case's walls and boxes become the room's
prisms (with the case's clearance and height band), its leg the one-leg route (the UAV starts
at rest at the leg's start, as after a sensing hover), its obstacles the true motions, each
with the case's safety distance and :data:`OBSTACLE_RADIUS`. The limits and weights are the
case's; the sensor is the default :class:`~jaxavoid.world.scenario.SensingSpec`. The mission
then senses, fits and plans for itself: the case's exact obstacle motions are the truth, not
the prediction.

Not every case is a mission: :func:`unflyable` says why one is not (a route that preflight
refuses even with ``mode="plan"``, e.g. braking at the goal runs into a wall; or an obstacle
that passes within its safety distance of the UAV hovering at the start while it senses,
before any decision). Missions are flown with ``MissionOptions(preflight="plan")``: a leg whose
straight line crosses a box is replaced by the voxel planner's detour, as a route planner
would.

A case that is infeasible by construction (a closed wall whose only opening holds a static
obstacle) must end without a collision: hovering short of the wall, or an abort.

:func:`deviation_for` draws a :class:`~jaxavoid.campaign.Deviation` that the case can take: a
late crosser where it has no obstacle.
"""

from __future__ import annotations

import numpy as np

from ..batch.trees import take
from ..errors import RouteError
from ..problem import Problem
from ..world.preflight import preflight
from ..world.scenario import ObstacleSpec, Prism, RoomSpec, Scenario, SensingSpec
from .deviations import KINDS, Deviation, draw_deviation
from .generator import CaseInfo, generate

OBSTACLE_RADIUS = 0.3
"""Body radius of a generated case's obstacles (a person), m."""
NOISE_LEVELS = (0.02, 0.05, 0.1)
"""Sensor noise levels a generated mission is flown at, m."""


def as_scenario(problems: Problem, infos: list[CaseInfo], i: int, horizontal_only: bool,
                name: str) -> Scenario:
    """Member ``i`` of a generated batch (``problems`` with a leading axis, ``infos``) as a
    one-leg mission :class:`Scenario` named ``name`` (see the module docstring)."""
    p = take(problems, i)
    room, leg = p.room, p.leg
    mask = np.asarray(room.mask, bool)
    prisms = tuple(Prism(name=f"box {k}", center=tuple(map(float, c)), half=tuple(map(float, h)))
                   for k, (c, h) in enumerate(zip(np.asarray(room.centers)[mask],
                                                  np.asarray(room.halves)[mask], strict=True)))
    spec = RoomSpec(h_max=float(room.h_max), clearance=float(room.clearance), prisms=prisms)
    obs = p.obstacles
    keep = np.asarray(obs.mask, bool)
    obstacles = tuple(
        ObstacleSpec(name=f"obstacle {k}", coeffs=tuple(tuple(map(float, row)) for row in c),
                     radius=OBSTACLE_RADIUS, d_safety=float(d))
        for k, (c, d) in enumerate(zip(np.asarray(obs.coeffs)[keep],
                                       np.asarray(obs.d_safety)[keep], strict=True)))
    info = infos[i]
    described = ", ".join(info.obstacles) or "no obstacle"
    return Scenario(
        name=name,
        description=f"generated case {info.index}: {info.room[0]:.1f} x {info.room[1]:.1f} m, "
                    f"{len(info.boxes)} boxes, leg {info.leg_length:.1f} m, {described} "
                    f"(expectation: {info.expectation})",
        room=spec, start=tuple(map(float, leg.start)), end=tuple(map(float, leg.end)),
        tf_sched=float(leg.tf_sched), v_start=(0.0, 0.0, 0.0), v_end=None,
        v_max=float(p.limits.v_max), a_max=float(p.limits.a_max), a=float(p.weights.a),
        b=float(p.weights.b),
        horizontal_only=horizontal_only, obstacles=obstacles, sensing=SensingSpec(),
        route=None, avoid_leg=0, detect_time=None)


def generated_scenarios(count: int, seed: int = 0, *,
                        horizontal_only: bool = False) -> tuple[list[Scenario], list[CaseInfo]]:
    """``count`` seeded generated cases as mission scenarios, named
    ``"generated <2d|3d> <seed>:<index>"``, with their :class:`CaseInfo`."""
    problems, _, infos = generate(count, seed=seed, horizontal_only=horizontal_only)
    tag = "2d" if horizontal_only else "3d"
    return [as_scenario(problems, infos, i, horizontal_only, f"generated {tag} {seed}:{i}")
            for i in range(count)], infos


def deviation_for(scenario: Scenario, rng: np.random.Generator) -> Deviation:
    """A seeded deviation for ``scenario``: any of :data:`~jaxavoid.campaign.KINDS` but
    ``"none"``, or a late crosser when the scenario has no obstacle."""
    kinds = tuple(k for k in KINDS if k != "none") if scenario.obstacles else ("late_crosser",)
    return draw_deviation(scenario, rng, kinds)


def draw_flight(scenario: Scenario, seed: int, horizontal_only: bool,
                index: int) -> tuple[float, Deviation]:
    """The seeded noise (one of :data:`NOISE_LEVELS`, m) and :func:`deviation_for` of generated
    case ``index`` of draw ``seed``: the one convention ``bench/closed_loop_generated.py``, its
    replays and the tests fly a case by."""
    rng = np.random.default_rng([seed, int(horizontal_only), index])
    sigma = float(rng.choice(NOISE_LEVELS))
    return sigma, deviation_for(scenario, rng)


def unflyable(scenario: Scenario) -> str:
    """Why ``scenario`` is not a mission (see the module docstring), or ``""``."""
    try:
        preflight(scenario, mode="plan")
    except RouteError as e:  # a PreflightError too
        return f"route: {e}"
    window = scenario.sensing.window_s
    t = np.linspace(-window, 0.0, int(round(window * scenario.sensing.rate_hz)) * 4 + 1)
    for o in scenario.obstacles:
        gap = np.linalg.norm(o.position(t) - np.asarray(scenario.start)[None], axis=1)
        if np.min(gap) < o.d_safety:
            return (f"{o.name} passes {np.min(gap):.2f} m from the hovering UAV at "
                    f"t = {t[np.argmin(gap)]:.2f} s, before the decision")
    return ""
