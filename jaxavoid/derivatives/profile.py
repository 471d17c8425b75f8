"""What Eq. (5) shapes in a path: its horizontal offset from the leg's line against progress.

The cost of a plan depends on ``tf`` and on the horizontal distance of its points from the
leg's line, not on its height (outside the height band and the prisms, climbing over an
obstacle costs nothing) and only weakly on how the points are spaced along the leg. Two
plans that differ only there are equally good, and the solver may return either. Comparing
paths point by point therefore mixes what the weights decide with what nothing decides; the
weight fit compares :func:`leg_profile` instead.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..problem import Leg


def leg_profile(positions: jax.Array, leg: Leg, stations: int) -> jax.Array:
    """The horizontal offset of ``positions (nstep, 3)`` from ``leg``'s line at ``stations``
    equally spaced fractions of the progress from the start to the end: ``(stations, 2)``
    metres.

    Progress is the projection on the 3D segment from start to end (kept non-decreasing);
    the offset is the signed horizontal distance to the leg's line (the second column zero),
    or for a vertical leg the horizontal displacement from the start (both columns).
    """
    start, end = leg.start, leg.end
    dtype = positions.dtype
    span = end - start
    span2 = jnp.sum(span * span)
    progress = (positions - start) @ span / jnp.where(span2 > 0, span2, 1.0)
    # Non-decreasing, and strictly so by a hair, as interpolation asks.
    ramp = jnp.arange(positions.shape[0], dtype=dtype) * jnp.asarray(1e-9, dtype)
    progress = jax.lax.cummax(progress) + ramp
    flat = span[:2]
    length2 = jnp.sum(flat * flat)
    vertical = length2 < 1e-18
    length = jnp.sqrt(jnp.where(vertical, 1.0, length2))
    rel = positions[:, :2] - start[:2]
    cross = (flat[0] * rel[:, 1] - flat[1] * rel[:, 0]) / length
    offsets = jnp.stack([jnp.where(vertical, rel[:, 0], cross),
                         jnp.where(vertical, rel[:, 1], 0.0)], axis=1)
    at = jnp.linspace(0.0, 1.0, stations, dtype=dtype)
    return jax.vmap(lambda column: jnp.interp(at, progress, column), in_axes=1, out_axes=1)(
        offsets)
