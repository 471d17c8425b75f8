"""Ground-truth obstacle motion for simulation, as a fixed-shape pytree.

A :class:`Motion` is a piecewise polynomial in maneuver time ``t`` (seconds; t = 0 when the
avoidance maneuver starts, the sensing window lies before it at negative times):

* segment 0 is valid for every ``t < breaks[1]`` (also before the window) and its coefficients
  are in maneuver time ``t``; ``breaks[0]`` is always ``-inf``;
* segment ``s >= 1`` is valid on ``breaks[s] <= t < breaks[s + 1]`` and its coefficients are in
  local time ``tau = t - breaks[s]``;
* padding segments have ``breaks = +inf`` and are never selected.

``coeffs[s, axis, i]`` multiplies ``tau**i`` (metres / s^i). Static, constant-velocity,
constant-acceleration, general polynomial and piecewise motions (walks, stops, turns) are all
this one shape, so motions with equal ``(S, D)`` stack into a batch and ``vmap`` over both
motions and times. :func:`position` and :func:`velocity` are pure ``jax.numpy``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from ..errors import PerceptionError
from ..world.scenario import ObstacleSpec


class Motion(NamedTuple):
    """Piecewise polynomial obstacle motion (see the module docstring for the time convention).

    Attributes:
      breaks: ``(S,)`` segment start times, seconds; ``breaks[0] = -inf``, padding ``+inf``.
      coeffs: ``(S, 3, D)`` coefficients per segment and axis, lowest order first.
    """

    breaks: jnp.ndarray
    coeffs: jnp.ndarray


def _segment(motion: Motion, t):
    """Index ``(...)`` of the segment valid at times ``t`` and the local time there (seconds)."""
    t = jnp.asarray(t, dtype=motion.coeffs.dtype)
    later = motion.breaks[1:]
    idx = jnp.sum(later <= t[..., None], axis=-1).astype(jnp.int32)
    origin = jnp.where(idx == 0, jnp.zeros((), t.dtype), motion.breaks[idx])
    return idx, t - origin


def _horner(coeffs, tau):
    """``sum_i coeffs[..., i] * tau**i`` with coeffs ``(..., 3, D)`` and tau ``(...)``."""
    out = coeffs[..., -1]
    for i in range(coeffs.shape[-1] - 2, -1, -1):
        out = out * tau[..., None] + coeffs[..., i]
    return out


def position(motion: Motion, t: ArrayLike) -> jax.Array:
    """Obstacle centre at maneuver times ``t`` (any shape, seconds): ``t.shape + (3,)`` metres."""
    idx, tau = _segment(motion, t)
    return _horner(motion.coeffs[idx], tau)


def velocity(motion: Motion, t: ArrayLike) -> jax.Array:
    """Obstacle velocity at maneuver times ``t`` (any shape, seconds): ``t.shape + (3,)`` m/s."""
    idx, tau = _segment(motion, t)
    c = motion.coeffs[idx]
    d = c.shape[-1]
    if d == 1:
        return jnp.zeros(c.shape[:-1], c.dtype)
    deriv = c[..., 1:] * jnp.arange(1, d, dtype=c.dtype)
    return _horner(deriv, tau)


# ----------------------------------------------------------------------------- constructors


def piecewise(segments: Sequence, *, max_segments: int | None = None, num_coeffs: int = 3,
              dtype: str = "float64") -> Motion:
    """Builds a :class:`Motion` from ``[(start_time, coeffs (3, d)), ...]`` (host, numpy).

    The first entry's ``start_time`` is ignored (segment 0 extends to ``-inf`` and is in
    maneuver time); later entries are in local time ``t - start_time``, whose start times must
    not decrease (of equal start times the later segment wins). Padded to ``max_segments``
    segments and ``num_coeffs`` coefficients per axis (at least the largest given).
    """
    if len(segments) == 0:
        raise PerceptionError("motion.segments", [], "needs at least one segment")
    starts = [float(s) for s, _ in segments]
    if any(b < a for a, b in zip(starts[1:], starts[2:])):
        raise PerceptionError("motion.breaks", starts[1:], "segment start times must not decrease")
    cs = [np.asarray(c, dtype=float).reshape(3, -1) for _, c in segments]
    d = max([num_coeffs] + [c.shape[1] for c in cs])
    size = len(cs) if max_segments is None else int(max_segments)
    if size < len(cs):
        raise PerceptionError(
            "motion.max_segments", max_segments, f"smaller than the {len(cs)} segments given"
        )
    breaks = np.full(size, np.inf)
    breaks[0] = -np.inf
    breaks[1 : len(cs)] = starts[1:]
    coeffs = np.zeros((size, 3, d))
    for s, c in enumerate(cs):
        coeffs[s, :, : c.shape[1]] = c
    coeffs[len(cs) :] = coeffs[len(cs) - 1]
    return Motion(breaks=jnp.asarray(breaks, dtype=dtype), coeffs=jnp.asarray(coeffs, dtype=dtype))


def polynomial(coeffs: ArrayLike, **kw: Any) -> Motion:
    """Any polynomial motion, ``coeffs (3, d)`` in maneuver time (metres / s^i)."""
    return piecewise([(0.0, coeffs)], **kw)


def constant_acceleration(position0: ArrayLike, velocity0: ArrayLike = (0.0, 0.0, 0.0),
                          acceleration: ArrayLike = (0.0, 0.0, 0.0), **kw: Any) -> Motion:
    """``p(t) = p0 + v0 t + a t^2 / 2`` with ``p0, v0, a`` the ``(3,)`` state at t = 0."""
    p, v, a = (np.asarray(x, dtype=float).reshape(3) for x in (position0, velocity0, acceleration))
    return polynomial(np.stack([p, v, 0.5 * a], axis=1), **kw)


def constant_velocity(position0: ArrayLike, velocity0: ArrayLike, **kw: Any) -> Motion:
    """``p(t) = p0 + v0 t``: position (metres) and velocity (m/s) at t = 0, ``(3,)`` each."""
    return constant_acceleration(position0, velocity0, **kw)


def static(position0: ArrayLike, **kw: Any) -> Motion:
    """An obstacle at rest at ``position0`` ``(3,)`` metres."""
    return constant_acceleration(position0, **kw)


def kinematic(position0: ArrayLike, velocity0: ArrayLike,
              acceleration: ArrayLike = (0.0, 0.0, 0.0), changes: Sequence = (),
              **kw: Any) -> Motion:
    """Walks, stops and turns: continuous position, velocity/acceleration set at change times.

    Args:
      position0, velocity0, acceleration: ``(3,)`` state of the first segment at t = 0.
      changes: ``[(time, velocity, acceleration), ...]``: from ``time`` (s) on the obstacle moves
        with that velocity (m/s) and acceleration (m/s^2), starting where it was. A stop is a
        zero velocity.
    """
    p, v, a = (np.asarray(x, dtype=float).reshape(3) for x in (position0, velocity0, acceleration))
    first = np.stack([p, v, 0.5 * a], axis=1)
    return _with_changes(first, changes, **kw)


def _with_changes(first, changes, **kw) -> Motion:
    segments = [(0.0, first)]
    for time, vel, acc in changes:
        t0, c = segments[-1]
        tau = time - (0.0 if len(segments) == 1 else t0)
        p0 = np.polynomial.polynomial.polyval(tau, c.T)
        v = np.asarray(vel, dtype=float).reshape(3)
        a = np.asarray(acc, dtype=float).reshape(3)
        segments.append((float(time), np.stack([p0, v, 0.5 * a], axis=1)))
    return piecewise(segments, **kw)


def motion_from_spec(spec: ObstacleSpec, max_segments: int | None = None, num_coeffs: int = 3,
                     dtype: str = "float64") -> Motion:
    """The :class:`Motion` of an :class:`~jaxavoid.world.scenario.ObstacleSpec`; equals
    ``spec.position``.

    ``max_segments`` defaults to ``1 + len(spec.changes)``; pass a common value to stack the
    motions of several obstacles.
    """
    changes = [(c.time, c.velocity, c.acceleration) for c in spec.changes]
    size = 1 + len(changes) if max_segments is None else max_segments
    first = np.asarray(spec.coeffs, dtype=float).reshape(3, -1)
    return _with_changes(first, changes, max_segments=size, num_coeffs=num_coeffs, dtype=dtype)


def stack_motions(motions: Sequence[Motion]) -> Motion:
    """Stacks motions of equal ``(S, D)`` along a new leading axis (for ``vmap``)."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *motions)
