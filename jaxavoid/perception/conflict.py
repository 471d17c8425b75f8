"""Conflict detection: the closest predicted approach of a UAV trajectory to K obstacles.

One checker, :func:`closest_approach`, serves every caller. It samples the margin

    m_k(t) = |p(t) - o_k(t)| - d_k(t)        (metres; d_k with the prediction's inflation)

on a time grid, refines each obstacle's smallest sample by golden-section search on the two
neighbouring intervals (each smooth: grids include a path's nodes), and finds the first time
the margin turns negative by bisection. It is written once for both array libraries
(:func:`jaxavoid.nlp.numerics.array_module`): with JAX arrays it is pure and jittable, with
numpy arrays it runs on the host. Its callers only choose the trajectory and the grid:

* :func:`detect_conflict` (jittable) and :func:`find_conflict` (checked, host): the scheduled
  leg, straight at constant speed over ``[0, horizon]``, against
  :class:`~jaxavoid.problem.Obstacles`;
* :func:`path_conflict` (host): a piecewise-linear :class:`~jaxavoid.world.path.Path` in
  mission time against a :class:`~jaxavoid.perception.prediction.Prediction` (the mission).

All return a :class:`Conflict`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from ..errors import PerceptionError
from ..nlp.model import obstacle_positions, obstacle_safety
from ..nlp.numerics import array_module, bisect_root, golden_section
from ..problem import Leg, Obstacles
from ..world.path import Path
from .prediction import Prediction

Trajectory = Callable[..., object]
"""``T (N,) -> (N, 3)`` UAV positions, metres, at times ``T`` seconds."""


class Conflict(NamedTuple):
    """Closest predicted approach of a trajectory to K obstacles (JAX or numpy values).

    Attributes:
      conflict: ``()`` bool, True when some margin is negative (a maneuver is needed).
      obstacle: ``()`` int index of the obstacle with the smallest margin (-1: none active).
      time: ``()`` seconds, when that smallest margin occurs.
      uav_position, obstacle_position: ``(3,)`` metres, at that time.
      distance: ``()`` centre distance there, metres.
      safety: ``()`` safety distance there (``d_safety + inflation sigma``), metres.
      margin: ``()`` ``distance - safety``, metres (inf when no obstacle is active).
      entry_time: ``()`` first time the margin of any obstacle drops below 0, s (NaN if never).
      margins: ``(K,)`` smallest margin per obstacle, metres (inf for masked slots).
      times: ``(K,)`` time of each obstacle's smallest margin, seconds.
    """

    conflict: jnp.ndarray
    obstacle: jnp.ndarray
    time: jnp.ndarray
    uav_position: jnp.ndarray
    obstacle_position: jnp.ndarray
    distance: jnp.ndarray
    safety: jnp.ndarray
    margin: jnp.ndarray
    entry_time: jnp.ndarray
    margins: jnp.ndarray
    times: jnp.ndarray

    def as_dict(self) -> dict:
        """JSON-ready summary (non-finite values as None, positions rounded to micrometres)."""
        return {
            "conflict": bool(self.conflict),
            "obstacle_slot": int(self.obstacle),
            "conflict_time": _finite_or_none(self.time),
            "margin": _finite_or_none(self.margin),
            "distance": _finite_or_none(self.distance),
            "safety": _finite_or_none(self.safety),
            "entry_time": _finite_or_none(self.entry_time),
            "uav_position": [round(float(x), 6) for x in np.asarray(self.uav_position).ravel()],
            "obstacle_position": [round(float(x), 6)
                                  for x in np.asarray(self.obstacle_position).ravel()],
        }


def _finite_or_none(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def margins(uav: Trajectory, centres: Trajectory, safety: Trajectory, mask: ArrayLike,
            T: ArrayLike) -> ArrayLike:
    """``|uav(T) - centres(T)| - safety(T)``: ``(N, K)`` metres at times ``T (N,)``.

    ``centres(T)`` is ``(N, K, 3)`` metres, ``safety(T)`` ``(N, K)`` metres and ``mask (K,)``
    the active slots; masked slots get ``inf``.
    """
    xp = array_module(T)
    gap = uav(T)[:, None, :] - centres(T)
    m = xp.linalg.norm(gap, axis=-1) - safety(T)
    return xp.where(mask[None], m, xp.inf)


def closest_approach(uav: Trajectory, centres: Trajectory, safety: Trajectory, mask: ArrayLike,
                     grid: ArrayLike, *,
                     refine_steps: int = 40, refine_below: float = math.inf,
                     entry_steps: int = 40) -> Conflict:
    """The one conflict checker (see the module docstring); JAX or numpy by ``grid``'s type.

    Args:
      uav, centres, safety, mask: the trajectory and the obstacles, as in :func:`margins`.
      grid: ``(N,)`` increasing sample times, s (N >= 2; include a path's nodes).
      refine_steps: golden-section steps on each of the two intervals beside an obstacle's
        smallest sample (static).
      refine_below: only obstacles whose smallest sample is below this margin (metres) are
        refined; the others keep their sample (it is far from deciding anything).
      entry_steps: bisection steps of the entry time; 0 keeps the first negative sample (or the
        closest approach when no sample is negative).
    """
    xp = array_module(grid)
    margin = partial(margins, uav, centres, safety, mask)
    m = margin(grid)
    n, k = m.shape
    idx = xp.argmin(m, axis=0)
    slots = xp.arange(k)
    best_t, best_m = grid[idx], m[idx, slots]
    left, right = xp.clip(idx - 1, 0, n - 1), xp.clip(idx + 1, 0, n - 1)
    here, beside = xp.concatenate([idx, idx]), xp.concatenate([left, right])
    lo, hi = xp.minimum(grid[here], grid[beside]), xp.maximum(grid[here], grid[beside])
    slot, rows = xp.concatenate([slots, slots]), xp.arange(2 * k)
    x, fx = golden_section(lambda q: margin(q)[rows, slot], lo, hi, refine_steps)
    near = mask & (best_m < refine_below)
    for half in (slice(0, k), slice(k, 2 * k)):  # the left interval first, then the right one
        take = near & (fx[half] < best_m)
        best_m, best_t = xp.where(take, fx[half], best_m), xp.where(take, x[half], best_t)
    best_m = xp.where(mask, best_m, xp.inf)
    worst = xp.argmin(best_m)
    t_star = best_t[worst]
    p = uav(t_star[None])[0]
    o = centres(t_star[None])[0, worst]
    active = xp.any(mask)
    conflict = (best_m[worst] < 0) & active
    neg = xp.min(m, axis=1) < 0
    found, first = xp.any(neg), xp.argmax(neg)
    a = xp.where(found, grid[xp.maximum(first - 1, 0)], grid[left[worst]])
    b = xp.where(found, grid[first], t_star)
    entry = bisect_root(lambda s: xp.min(margin(xp.reshape(s, (1,)))[0]), a, b, entry_steps)
    return Conflict(
        conflict=conflict,
        obstacle=xp.where(active, worst, -1).astype(xp.int32),
        time=t_star,
        uav_position=p,
        obstacle_position=o,
        distance=xp.linalg.norm(p - o),
        safety=safety(t_star[None])[0, worst],
        margin=best_m[worst],
        entry_time=xp.where(conflict, entry, xp.nan),
        margins=best_m,
        times=best_t,
    )


# ----------------------------------------------------------------------------- the scheduled leg


def scheduled_position(leg: Leg, t: ArrayLike) -> jax.Array:
    """UAV on the scheduled leg (straight, constant speed) at times ``t (N,)`` s: ``(N, 3)`` m."""
    s = jnp.clip(t / leg.tf_sched, 0.0, 1.0)[:, None]
    return leg.start[None] + s * (leg.end - leg.start)[None]


def _leg_parts(leg: Leg, obstacles: Obstacles):
    return (partial(scheduled_position, leg), partial(obstacle_positions, obstacles),
            partial(obstacle_safety, obstacles), obstacles.mask)


def leg_margins(leg: Leg, obstacles: Obstacles, t: ArrayLike) -> jax.Array:
    """Margins of the scheduled leg, ``(N, K)`` metres at times ``t (N,)`` s (inf if masked).

    The function :func:`detect_conflict` minimises (jittable; a public testing hook too).
    """
    return margins(*_leg_parts(leg, obstacles), jnp.asarray(t))


def detect_conflict(leg: Leg, obstacles: Obstacles, *, num_samples: int = 257,
                    refine_steps: int = 40, horizon: ArrayLike | None = None) -> Conflict:
    """Does the scheduled leg come closer than the safety distance to a predicted obstacle?

    The margin is sampled at ``num_samples`` times over ``[0, horizon]`` (default
    ``leg.tf_sched``), each obstacle's smallest sample refined by golden-section search on its
    two neighbouring intervals (a dip between samples is found to ~1e-8 of the interval) and
    the entry time by bisection. Jittable; ``num_samples`` and ``refine_steps`` are static.
    """
    dtype = leg.start.dtype
    horizon = leg.tf_sched if horizon is None else jnp.asarray(horizon, dtype)
    t = jnp.linspace(0.0, 1.0, num_samples, dtype=dtype) * horizon
    return closest_approach(*_leg_parts(leg, obstacles), t, refine_steps=refine_steps,
                            entry_steps=refine_steps)


_detect_jit = jax.jit(detect_conflict, static_argnames=("num_samples", "refine_steps"))


def find_conflict(leg: Leg, obstacles: Obstacles, *, num_samples: int = 257,
                  horizon: float | None = None) -> Conflict:
    """Checked, jitted :func:`detect_conflict` (host).

    Raises:
      PerceptionError: a non-positive ``tf_sched`` or ``horizon``, too few samples, or
        non-finite active obstacle coefficients.
    """
    tf = float(np.asarray(leg.tf_sched))
    if not tf > 0 or not np.isfinite(tf):
        raise PerceptionError("leg.tf_sched", tf, "must be finite and > 0 (seconds)")
    if not isinstance(num_samples, int) or num_samples < 3:
        raise PerceptionError("conflict.num_samples", num_samples, "must be an integer >= 3")
    if horizon is not None and not float(horizon) > 0:
        raise PerceptionError("conflict.horizon", horizon, "must be > 0 (seconds)")
    coeffs = np.asarray(obstacles.coeffs)[np.asarray(obstacles.mask)]
    if not np.all(np.isfinite(coeffs)):
        raise PerceptionError("obstacles.coeffs", "non-finite", "must be finite")
    return _detect_jit(leg, obstacles, num_samples=num_samples, horizon=horizon)


# ----------------------------------------------------------------------------- any flown path


def path_conflict(path: Path, prediction: Prediction, t0: float | None = None,
                  t1: float | None = None, step: float = 0.02) -> Conflict:
    """Closest approach of ``path`` over ``[t0, t1]`` (mission time, s) to ``prediction`` (host).

    The margin is sampled every ``step`` seconds and at the path's nodes; obstacles within 1 m
    of conflict are refined (24 golden-section steps); the entry time is the first negative
    sample. Values are numpy scalars and arrays.
    """
    t0 = path.start if t0 is None else max(float(t0), path.start)
    t1 = path.end if t1 is None else float(t1)
    n = max(int(np.ceil((t1 - t0) / step)) + 1, 2)
    nodes = path.times[(path.times > t0) & (path.times < t1)]
    grid = np.unique(np.concatenate([np.linspace(t0, t1, n), nodes]))
    return closest_approach(path.at, prediction.centres, prediction.safety, prediction.mask,
                            grid, refine_steps=24, refine_below=1.0, entry_steps=0)
