"""Could any flight have avoided it? An oracle check of a closed-loop collision or violation.

A mission's collision says little until it is known whether any planner could have avoided it.
:func:`oracle` answers from the UAV's flown state at a mission time ``T0`` (the obstacle's
change of motion plus the time a sensor needs to notice it), knowing the obstacles' *true*
future motion exactly, with the UAV's limits ``v_max`` and ``a_max``:

* **certified unavoidable** (:attr:`Avoidance.certified`): at some time ``t`` after ``T0``
  every position the UAV can reach, the ball of radius ``a_max t^2 / 2`` around its ballistic
  position ``p0 + v0 t``, lies closer than its threshold to one obstacle's true centre. This is
  sound: no flight within ``a_max`` keeps the threshold (the speed limit, the walls and the
  height band only shrink the reachable set);
* **avoidable** (:attr:`Avoidance.best_distance` at least ``threshold``): a maneuver of the
  family (steer at ``a_max`` to ``v_max`` along one of 24 horizontal headings, in 3D also 45
  degrees up and down, for 0-6 s, then brake straight; or keep flying the flown path), clear of
  the room's inflated prisms and inside the height band, keeps every obstacle's true centre at
  least its threshold away (:attr:`Avoidance.best_margin` >= 0);
* otherwise undecided (neither holds).

Everything is numpy on the host; lengths in metres, times in seconds of mission time.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..mission.geometry import evade, headings, prism_distances
from ..world.path import Path, concat, hover
from ..world.scenario import Scenario

HEADINGS = 24
PUSHES = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0)
"""Steer durations of the oracle's maneuvers before the brake, s."""
STEP = 0.01
"""Sampling period of the true distances, s."""


class Avoidance(NamedTuple):
    """The oracle's answer (see the module docstring).

    Attributes:
      start: mission time ``T0`` the oracle flies from, s.
      best_margin: over the maneuvers, the largest smallest true centre distance minus the
        obstacle's threshold, m.
      best_maneuver: its name (``"flown path"`` or ``"<heading> deg[ up|down], <push> s"``).
      certified: no flight within ``a_max`` keeps ``threshold``.
    """

    start: float
    best_margin: float
    best_maneuver: str
    certified: bool

    @property
    def verdict(self) -> str:
        """``"unavoidable"``, ``"avoidable"`` or ``"undecided"``."""
        if self.certified:
            return "unavoidable"
        return "avoidable" if self.best_margin >= 0.0 else "undecided"


def _true_centres(scenario: Scenario, times: np.ndarray, t_origin: float) -> np.ndarray:
    """``(K, len(times), 3)`` true obstacle centres at mission ``times``."""
    return np.stack([o.position(times - t_origin) for o in scenario.obstacles])


def _allowed(scenario: Scenario, path: Path) -> bool:
    z = path.positions[:, 2]
    if np.any(z < 0.0) or np.any(z > scenario.room.h_max):
        return False
    prisms = scenario.room.prisms
    if not prisms:
        return True
    centers = np.reshape([p.center for p in prisms], (-1, 3))
    halves = np.reshape([p.half for p in prisms], (-1, 3))
    return float(np.min(prism_distances(path, centers, halves,
                                        scenario.room.clearance)[1])) >= 0.0


def oracles(scenario: Scenario, flown: Path, T0: float, threshold_sets: np.ndarray,
            t_origin: float, horizon: float = 8.0) -> tuple[Avoidance, ...]:
    """The oracle check of ``flown`` (the UAV's path, mission time) from ``T0`` s over
    ``horizon`` s against the true motion of ``scenario``'s K obstacles (maneuver time
    ``T - t_origin``), once for each row of ``threshold_sets (J, K)`` m (the distances each
    obstacle is to be kept away); the maneuvers are built and flown once for all J. See the
    module docstring."""
    sets = np.atleast_2d(np.asarray(threshold_sets, float))
    T0 = float(np.clip(T0, flown.start, flown.end))
    p0 = flown.at(np.array([T0]))[0]
    v0 = flown.velocity(np.array([T0]))[0]
    times = np.arange(T0, T0 + horizon + STEP / 2, STEP)
    centres = _true_centres(scenario, times, t_origin)
    if centres.shape[0] == 0:
        return tuple(Avoidance(T0, np.inf, "flown path", False) for _ in sets)
    thr = np.broadcast_to(sets, (sets.shape[0], centres.shape[0]))  # (J, K)
    tau = times - T0
    ballistic = p0[None] + tau[:, None] * v0[None]
    reach = 0.5 * scenario.a_max * tau ** 2
    gap = np.min(np.linalg.norm(centres - ballistic[None], axis=-1) + reach[None], axis=1)
    certified = np.any(gap[None] < thr, axis=1)  # (J,)

    def closest(path: Path) -> np.ndarray:
        """``(K,)`` smallest true centre distance of each obstacle to ``path``, m."""
        ahead = concat([path, hover(path.positions[-1], path.end,
                                    max(times[-1] - path.end, 0.0))])
        pos = ahead.at(np.minimum(times, ahead.end))
        return np.min(np.linalg.norm(centres - pos[None], axis=-1), axis=1)

    flown_closest = closest(flown.slice(T0, flown.end))
    maneuvers = [(closest(path), f"{name}, {push:g} s", path)
                 for name, u in headings(HEADINGS, scenario.horizontal_only) for push in PUSHES
                 for path in [evade(p0, v0, T0, scenario.v_max * u, push, scenario.a_max)]]
    allowed: dict[str, bool] = {}
    out = []
    for j, row in enumerate(thr):
        best = (float(np.min(flown_closest - row)), "flown path")
        # The best allowed maneuver: the prisms are checked in order of margin, each once.
        for margin, name, path in sorted(((float(np.min(c - row)), name, path)
                                          for c, name, path in maneuvers), key=lambda m: -m[0]):
            if margin <= best[0]:
                break
            if allowed.setdefault(name, _allowed(scenario, path)):
                best = (margin, name)
                break
        out.append(Avoidance(T0, best[0], best[1], bool(certified[j])))
    return tuple(out)


def oracle(scenario: Scenario, flown: Path, T0: float, thresholds: np.ndarray,
           t_origin: float, horizon: float = 8.0) -> Avoidance:
    """:func:`oracles` for one set of ``thresholds (K,)`` m."""
    return oracles(scenario, flown, T0, np.asarray(thresholds, float)[None], t_origin,
                   horizon)[0]
