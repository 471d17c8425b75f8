"""Obstacles that break their prediction: seeded changes of a scenario's ground truth.

The mission's planner predicts each obstacle from its sensed past. A :class:`Deviation` changes
the *true* motion after the decision (maneuver time ``t > 0``), so the prediction becomes wrong
in a way the planner cannot know in advance. Kinds (:data:`KINDS`):

* ``"none"``: the scenario as it is;
* ``"stop"``: the obstacle stops at ``time``;
* ``"turn"``: it keeps its speed and turns by ``angle`` radians in the horizontal plane (its
  acceleration ends);
* ``"faster"`` / ``"slower"``: its velocity is multiplied by ``factor`` (1.5 / 0.5);
* ``"walk"``: the obstacle starts walking at 1 m/s towards the UAV's leg, turned by ``angle``
  (the kinds above leave a static obstacle as it is: :func:`draw_deviation` gives static
  obstacles this kind instead);
* ``"late_crosser"``: a second person, standing 4 m beside the leg, starts at ``time`` to walk
  across it at 1 m/s and reaches the leg when the scheduled UAV does.

:func:`draw_deviation` draws one from a seed; :func:`deviate` applies it. Both work on plain
:class:`~jaxavoid.world.scenario.Scenario` values (numpy, host side).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import InvalidProblemError
from ..world.scenario import MotionChange, ObstacleSpec, Scenario

KINDS = ("none", "stop", "turn", "faster", "slower", "walk", "late_crosser")
WALK_SPEED = 1.0
"""Speed of a person who starts walking, m/s."""
CROSSER_OFFSET = 4.0
"""Distance of the late crosser from the leg when it starts, m."""


@dataclasses.dataclass(frozen=True)
class Deviation:
    """A change of one obstacle's true motion after the decision.

    Attributes:
      kind: one of :data:`KINDS`.
      obstacle: index of the scenario obstacle it changes (ignored by ``none`` and
        ``late_crosser``).
      time: maneuver time of the change, s (> 0).
      angle: turn angle, radians (``turn``, ``walk``); the late crosser's side (sign).
      factor: velocity multiplier (``faster``, ``slower``).
    """

    kind: str = "none"
    obstacle: int = 0
    time: float = 1.0
    angle: float = 0.0
    factor: float = 1.0

    def describe(self) -> str:
        """One line for a report, e.g. ``turn obstacle 0 by 60 deg at t = 1.8 s``."""
        if self.kind == "none":
            return "none"
        if self.kind == "late_crosser":
            return f"late crosser starts at t = {self.time:.2f} s"
        what = {"stop": "stops", "turn": f"turns by {math.degrees(self.angle):.0f} deg",
                "faster": f"speeds up x{self.factor:g}", "slower": f"slows down x{self.factor:g}",
                "walk": f"starts walking ({math.degrees(self.angle):.0f} deg off the leg)"}
        return f"obstacle {self.obstacle} {what[self.kind]} at t = {self.time:.2f} s"


def _velocity(spec: ObstacleSpec, t: float, h: float = 1e-4) -> np.ndarray:
    """True velocity ``(3,)`` m/s of ``spec`` at maneuver time ``t`` (central difference)."""
    p = spec.position(np.array([t - h, t + h]))
    return (p[1] - p[0]) / (2.0 * h)


def _rotate(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def leg_point(scenario: Scenario, t: float) -> np.ndarray:
    """The scheduled UAV position ``(3,)`` on the avoidance leg at maneuver time ``t``."""
    start, end = np.asarray(scenario.start, float), np.asarray(scenario.end, float)
    return start + np.clip(t / scenario.tf_sched, 0.0, 1.0) * (end - start)


def _leg_normal(scenario: Scenario) -> np.ndarray:
    d = np.asarray(scenario.end, float) - np.asarray(scenario.start, float)
    n = np.array([-d[1], d[0], 0.0])
    return n / max(np.linalg.norm(n), 1e-12)


def _with_change(spec: ObstacleSpec, time: float, velocity: np.ndarray) -> ObstacleSpec:
    changes = tuple(c for c in spec.changes if c.time < time)
    change = MotionChange(time=float(time), velocity=tuple(float(v) for v in velocity))
    return dataclasses.replace(spec, changes=changes + (change,))


def _late_crosser(scenario: Scenario, deviation: Deviation) -> ObstacleSpec:
    """A person standing :data:`CROSSER_OFFSET` m beside the leg who walks across it, reaching
    it when the scheduled UAV does (``CROSSER_OFFSET / WALK_SPEED`` s after ``time``)."""
    t_cross = deviation.time + CROSSER_OFFSET / WALK_SPEED
    cross = leg_point(scenario, t_cross)
    side = 1.0 if deviation.angle >= 0 else -1.0
    normal = side * _leg_normal(scenario)
    z = cross[2] if scenario.obstacles == () else float(scenario.obstacles[0].position(0.0)[0, 2])
    start = cross + CROSSER_OFFSET * normal
    start[2] = z
    coeffs = tuple((float(p), 0.0) for p in start)
    spec = ObstacleSpec(name="late crosser", coeffs=coeffs, radius=0.3, d_safety=1.0)
    return _with_change(spec, deviation.time, -WALK_SPEED * normal)


def deviate(scenario: Scenario, deviation: Deviation) -> Scenario:
    """``scenario`` with the true motions changed by ``deviation`` (see the module docstring).

    Raises:
      InvalidProblemError: an unknown kind, an obstacle index out of range or a time <= 0.
    """
    if deviation.kind not in KINDS:
        raise InvalidProblemError("deviation.kind", deviation.kind, f"must be one of {KINDS}")
    if deviation.kind == "none":
        return scenario
    if not deviation.time > 0.0:
        raise InvalidProblemError("deviation.time", deviation.time,
                                  "must be > 0 (after the decision, in maneuver time)")
    obstacles = list(scenario.obstacles)
    if deviation.kind == "late_crosser":
        return dataclasses.replace(
            scenario, obstacles=tuple(obstacles) + (_late_crosser(scenario, deviation),))
    if not 0 <= deviation.obstacle < len(obstacles):
        raise InvalidProblemError("deviation.obstacle", deviation.obstacle,
                                  f"must index one of the {len(obstacles)} obstacles")
    spec = obstacles[deviation.obstacle]
    v = _velocity(spec, deviation.time)
    kind = deviation.kind
    if kind == "stop":
        new_v = np.zeros(3)
    elif kind == "turn":
        new_v = _rotate(v, deviation.angle)
    elif kind in ("faster", "slower"):
        new_v = deviation.factor * v
    else:
        here = spec.position(np.array([deviation.time]))[0]
        towards = leg_point(scenario, deviation.time + 2.0) - here
        towards[2] = 0.0
        if np.linalg.norm(towards) < 0.1:  # standing on the leg: walk across it
            towards = _leg_normal(scenario)
        towards = towards / np.linalg.norm(towards)
        new_v = WALK_SPEED * _rotate(towards, deviation.angle)
    obstacles[deviation.obstacle] = _with_change(spec, deviation.time, new_v)
    return dataclasses.replace(scenario, obstacles=tuple(obstacles))


def draw_deviation(scenario: Scenario, rng: np.random.Generator,
                   kinds: tuple[str, ...] = KINDS) -> Deviation:
    """One deviation, uniform over ``kinds``: a change time uniform in [0.5, 4] s, a turn of
    45-135 degrees to either side, factors 1.5 (faster) and 0.5 (slower); a static obstacle
    drawn for ``stop``, ``turn``, ``faster`` or ``slower`` walks instead (0-60 degrees off the
    direction to the leg), and a moving one drawn for ``walk`` turns."""
    kind = str(rng.choice(kinds))
    obstacle = int(rng.integers(max(len(scenario.obstacles), 1)))
    time = float(rng.uniform(0.5, 4.0))
    if kind in ("stop", "turn", "faster", "slower", "walk") and scenario.obstacles:
        static = float(np.linalg.norm(_velocity(scenario.obstacles[obstacle], time))) < 1e-6
        kind = "walk" if static else ("turn" if kind == "walk" else kind)
    side = float(rng.choice([-1.0, 1.0]))
    angle = side * float(rng.uniform(math.radians(45.0), math.radians(135.0)))
    if kind == "walk":
        angle = side * float(rng.uniform(0.0, math.radians(60.0)))
    factor = {"faster": 1.5, "slower": 0.5}.get(kind, 1.0)
    return Deviation(kind=kind, obstacle=obstacle, time=time, angle=angle, factor=factor)
