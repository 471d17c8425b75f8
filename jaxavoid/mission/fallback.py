"""The fallback's braking path: a brake along the plan, a straight brake or an evasive stop.

:func:`choose_brake` scores every candidate against the prediction over the same time span
(the braking, then the fallback's hold) and keeps the one with the largest predicted margin
that stays clear of the inflated prisms and inside the height band. Everything is numpy on the
host; units are metres and seconds.
"""

from __future__ import annotations

import numpy as np

from ..perception.conflict import path_conflict
from ..perception.prediction import Prediction
from ..world.path import Path, concat, hover
from .geometry import brake_along, brake_straight, evade, headings, prism_distances
from .setup import MissionSetup

GUARD_GAIN = 0.01
"""Metres of predicted margin a new fallback must gain over the one being flown to replace it."""


EVASION_PUSHES = (0.5, 1.0, 1.5, 2.5, 4.0)
"""Durations of the evasive steer (and flight on at the target velocity) before the brake, s."""


def evasions(v_max: float, horizontal_only: bool) -> list[tuple[str, np.ndarray, float]]:
    """Evasive stops: ``(name, target velocity (3,) m/s, push s)``: fly off at ``v_max``
    towards 12 horizontal headings (and, in 3D, 45 degrees up and down from them, and straight
    up and down) for each of :data:`EVASION_PUSHES` (see :func:`.geometry.evade`).

    Long pushes flee: a walker heading for the UAV is outrun, not waited for at rest."""
    dirs = headings(12, horizontal_only)
    if not horizontal_only:
        dirs += [("up", np.array([0.0, 0.0, 1.0])), ("down", np.array([0.0, 0.0, -1.0]))]
    return [(f"{name}, {push:g} s", v_max * u, push) for name, u in dirs
            for push in EVASION_PUSHES]


def prism_clear(setup: MissionSetup, path: Path) -> bool:
    """``path`` keeps clear of every prism inflated by the room's clearance."""
    return not len(setup.prism_centers) or float(np.min(prism_distances(
        path, setup.prism_centers, setup.prism_halves, setup.scenario.room.clearance)[1])) >= 0.0


def choose_brake(setup: MissionSetup, plan: Path, T: float, velocity: np.ndarray,
                 pred: Prediction | None, keep: Path | None = None,
                 at: np.ndarray | None = None) -> tuple[str, Path, float]:
    """The braking path from ``plan`` at ``T`` s with ``velocity`` ``(3,)`` m/s:
    ``(mode, path, predicted margin m)``.

    The brake along ``plan`` stays where the plan was cleared of prisms and is kept when it is
    predicted safe. Otherwise the straight brake and the :func:`evasions` compete, each scored
    over the same time span (braking, then the fallback's hold), and the one with the largest
    predicted margin that keeps clear of the inflated prisms and inside the height band wins.
    With ``keep`` (the rest of a fallback being flown) that path competes first, named
    ``"keep"``, and a new one must beat it by :data:`GUARD_GAIN`. ``at`` ``(3,)`` m: where the
    UAV is (a simulated one is off its plan by its tracking error), the start of the straight
    brake and the evasive stops (default: the plan's position at ``T``).
    """
    s = setup
    speed = float(np.linalg.norm(velocity))
    along = brake_along(plan, T, speed, s.decel)
    point = plan.at(T)[0] if at is None else np.asarray(at, float)
    candidates = [("along path", along),
                  ("straight", brake_straight(point, velocity, T, s.decel))]
    if pred is not None:
        candidates += [(f"evade {name}", evade(point, velocity, T, target, push, s.decel))
                       for name, target, push in evasions(s.scenario.v_max,
                                                          s.scenario.horizontal_only)]
    until = max(p.end for _, p in candidates + ([("keep", keep)] if keep else [])) + s.hold_s

    def margin(p: Path) -> float:
        if pred is None:
            return np.inf
        return float(path_conflict(concat([p, hover(p.positions[-1], p.end, until - p.end)]),
                                   pred).margin)

    def allowed(p: Path) -> bool:
        z = p.positions[:, 2]
        return bool(np.all(z >= 0.0) and np.all(z <= s.scenario.room.h_max)
                    and prism_clear(s, p))

    if keep is not None:
        best = ("keep", keep, margin(keep) + GUARD_GAIN)
        rivals = candidates
    else:
        best = ("along path", along, margin(along))
        if best[2] >= 0.0:
            return best
        rivals = candidates[1:]
    for name, p in rivals:
        m = margin(p)
        if m > best[2] and p.end > T + 1e-6 and allowed(p):
            best = (name, p, m)
    return best
