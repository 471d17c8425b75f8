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


CONTACT_DRAWS = 256
"""Draws of the predicted obstacles' coefficients that score a fallback's probability of
contact."""

GUARD_PROBABILITY = 2.0 / CONTACT_DRAWS
"""Probability of contact a new fallback must save over the one being flown to replace it
(two of the :data:`CONTACT_DRAWS`)."""

CONTACT_STEP = 0.05
"""Time step at which a fallback's distance to each draw is sampled, s."""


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


def drawn_centres(pred: Prediction, times: np.ndarray, count: int = CONTACT_DRAWS,
                  seed: int = 0) -> np.ndarray:
    """``(K, count, n, 3)`` centres, m, of ``pred``'s obstacles at ``times`` ``(n,)`` s, each
    of ``count`` draws of the polynomial coefficients from their Gaussian (mean
    ``pred.coeffs``, covariance ``pred.cov`` per slot and axis), from a fixed ``seed`` so that a
    fallback's choice is reproducible. Unused slots are left at zero. A covariance that
    rounding leaves slightly indefinite is drawn from at its eigenvalues' magnitudes."""
    rng = np.random.default_rng(seed)
    k, _, d = pred.coeffs.shape
    phi = (np.asarray(times, float)[:, None] - pred.t_ref) ** np.arange(d)[None]
    centres = np.zeros((k, count, phi.shape[0], 3))
    for slot in np.flatnonzero(pred.mask):
        for axis in range(3):
            draws = rng.multivariate_normal(pred.coeffs[slot, axis], pred.cov[slot, axis],
                                            size=count, method="eigh", check_valid="ignore")
            centres[slot, :, :, axis] = draws @ phi.T
    return centres


def contact_probability(path: Path, pred: Prediction, contact: np.ndarray, times: np.ndarray,
                        centres: np.ndarray) -> float:
    """Fraction of the draws ``centres`` ``(K, S, n, 3)`` m at ``times`` ``(n,)`` s (see
    :func:`drawn_centres`) in which some active obstacle of ``pred`` comes within its
    ``contact`` ``(K,)`` distance, m (the UAV's radius plus the obstacle's), of ``path`` (its
    last position after its end)."""
    at = path.at(np.clip(times, path.start, path.end))
    hit = np.zeros(centres.shape[1], bool)
    for slot in np.flatnonzero(pred.mask):
        gap = np.min(np.linalg.norm(centres[slot] - at[None], axis=-1), axis=1)
        hit |= gap < contact[slot]
    return float(np.mean(hit))


def choose_brake(setup: MissionSetup, plan: Path, T: float, velocity: np.ndarray,
                 pred: Prediction | None, keep: Path | None = None,
                 at: np.ndarray | None = None,
                 contact: np.ndarray | None = None) -> tuple[str, Path, float]:
    """The braking path from ``plan`` at ``T`` s with ``velocity`` ``(3,)`` m/s:
    ``(mode, path, predicted margin m)``.

    The brake along ``plan`` stays where the plan was cleared of prisms and is kept when it is
    predicted safe. Otherwise the straight brake and the :func:`evasions` compete, each scored
    over the same time span (braking, then the fallback's hold), among those that keep clear of
    the inflated prisms and inside the height band: the lowest probability of contact wins
    (:func:`contact_probability` over :data:`CONTACT_DRAWS` draws of the prediction, with the
    ``contact`` ``(K,)`` distances, m, the UAV's radius plus each slot's), and among equally
    likely ones the largest predicted margin. Ranking by the margin alone lets the first
    moments decide, which every candidate shares once the UAV is inside the safety distance;
    the draws weigh where the obstacle may be later. Without ``contact`` the margin alone
    ranks. With ``keep`` (the rest of a fallback being flown) that path competes first, named
    ``"keep"``, and a new one must lower the probability by :data:`GUARD_PROBABILITY`, or
    match it and beat the margin by :data:`GUARD_GAIN`. ``at`` ``(3,)`` m: where the UAV is
    (a simulated one is off its plan by its tracking error), the start of the straight brake
    and the evasive stops (default: the plan's position at ``T``).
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

    def extended(p: Path) -> Path:
        return concat([p, hover(p.positions[-1], p.end, until - p.end)])

    def margin(p: Path) -> float:
        if pred is None:
            return np.inf
        return float(path_conflict(extended(p), pred).margin)

    if pred is None or contact is None:
        def probability(p: Path) -> float:
            return 0.0
    else:
        times = np.arange(T, until + CONTACT_STEP / 2, CONTACT_STEP)
        centres = drawn_centres(pred, times)

        def probability(p: Path) -> float:
            return contact_probability(extended(p), pred, np.asarray(contact, float), times,
                                       centres)

    def allowed(p: Path) -> bool:
        z = p.positions[:, 2]
        return bool(np.all(z >= 0.0) and np.all(z <= s.scenario.room.h_max)
                    and prism_clear(s, p))

    if keep is not None:
        m = margin(keep)
        best = ("keep", keep, m)
        rank = (max(probability(keep) - GUARD_PROBABILITY, 0.0), -(m + GUARD_GAIN))
        rivals = candidates
    else:
        m = margin(along)
        best = ("along path", along, m)
        if m >= 0.0:
            return best
        rank = (probability(along), -m)
        rivals = candidates[1:]
    scored = sorted(((probability(p), -m, name, p) for name, p in rivals if p.end > T + 1e-6
                     for m in [margin(p)]), key=lambda c: c[:2])
    for pc, neg_m, name, p in scored:  # the prisms are checked in order of rank, each once
        if (pc, neg_m) >= rank:
            break
        if allowed(p):
            return name, p, -neg_m
    return best
