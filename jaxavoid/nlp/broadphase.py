"""Broad phase: which prisms each segment (or point) of the path is constrained against.

A room can hold hundreds of prisms while a leg passes near a few. The solver constrains each
segment ``i`` (points ``i, i+1``) only against its ``config.candidate_prisms`` nearest
prisms, ranked by a cheap lower bound of the segment-box distance,
``dist(midpoint, box) - |segment| / 2`` (every point of a segment lies within half its length of
the midpoint). The selection is made again at every iteration from the current iterate, inside
the compiled program; a constraint row that keeps its prism keeps its slack and multiplier
(:func:`carry_rows`), a row that gets a new prism starts afresh.

A prism that is not a candidate of a segment is farther from it than that segment's
``candidate_prisms`` nearest by this bound; the solver only declares convergence when every
left-out prism's bound is positive (:func:`left_out_clearance`), and the exact verifier checks
every prism, so a plan that touches a left-out prism is never reported CONVERGED.

Without ``between_nodes`` the rows are the interior points and the bound is the point-box
distance; with ``prism_form="closest"`` the single candidate is the paper's closest prism by
the Eq. (8) ratio.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..problem import Config, Room


def enabled(config: Config, num_prisms: int) -> bool:
    """Whether the broad phase selects prisms (static): only when the room has more prism
    slots than candidates per row, or for the paper's ``closest`` form."""
    if not config.between_nodes and config.prism_form == "closest":
        return True
    return num_prisms > config.candidate_prisms


def num_candidates(config: Config, num_prisms: int) -> int:
    """Candidate prisms per row (static)."""
    if not config.between_nodes and config.prism_form == "closest":
        return 1
    return min(config.candidate_prisms, num_prisms)


def _box_distance(points: jax.Array, room: Room) -> jax.Array:
    """Euclidean distance of ``points (R, 3)`` to every inflated prism, ``(R, P)``; 0 inside.

    The three axes are summed by name, not by a reduction over a size-3 axis (which XLA:CPU
    runs as its own library call and does not fuse with the rest)."""
    inflated = room.halves + room.clearance
    gap2 = 0.0
    for axis in range(3):
        gap = jnp.maximum(jnp.abs(points[:, None, axis] - room.centers[None, :, axis])
                          - inflated[None, :, axis], 0.0)
        gap2 = gap2 + gap * gap
    return jnp.sqrt(gap2)


def distance_bounds(positions: jax.Array, room: Room, config: Config) -> jax.Array:
    """Lower bounds of the distance from each row's geometry to each inflated prism, metres.

    ``positions`` is the ``(nstep, 3)`` path, metres. Rows are the segments ``(nstep - 1, P)``
    with ``between_nodes``, else the interior points ``(nstep - 2, P)``. Masked prisms get
    ``inf``.
    """
    if config.between_nodes:
        mid = 0.5 * (positions[1:] + positions[:-1])
        step = positions[1:] - positions[:-1]
        half = 0.5 * jnp.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2 + step[:, 2] ** 2)
        bounds = _box_distance(mid, room) - half[:, None]
    else:
        bounds = _box_distance(positions[1:-1], room)
    return jnp.where(room.mask[None], bounds, jnp.inf)


def _closest_by_ratio(points: jax.Array, room: Room, horizontal_only: bool) -> jax.Array:
    """The paper's closest prism per point: smallest ``max_axis |P - c| / (half + d_cl)``,
    ``(1, R)``."""
    inflated = room.halves + room.clearance
    ratio = jnp.abs(points[:, None, :] - room.centers[None]) / inflated[None]
    counts = room.mask[None]
    if horizontal_only:
        counts = counts & (ratio[..., 2] < 1.0)
        ratio = ratio[..., :2]
    ratio = jnp.where(counts, jnp.max(ratio, -1), jnp.inf)
    return jnp.argmin(ratio, axis=-1)[None].astype(jnp.int32)


def select(positions: jax.Array, room: Room, config: Config) -> jax.Array:
    """Candidate prism indices per row of the ``(nstep, 3)`` path ``positions`` (metres),
    ``(num_candidates, R)`` int32 (see the module doc)."""
    return select_with_clearance(positions, room, config)[0]


def select_with_clearance(positions: jax.Array, room: Room,
                          config: Config) -> tuple[jax.Array, jax.Array]:
    """:func:`select` and the :func:`left_out_clearance` of its selection, ``()`` metres, from
    one evaluation of the distance bounds (``inf`` for the paper's ``closest`` form, whose
    left-out prisms are not bounded)."""
    if not config.between_nodes and config.prism_form == "closest":
        picked = _closest_by_ratio(positions[1:-1], room, config.horizontal_only)
        return picked, jnp.asarray(jnp.inf, positions.dtype)
    k = num_candidates(config, room.centers.shape[0])
    bounds = distance_bounds(positions, room, config)
    # k rounds of argmin (cheaper than a sort for the few candidates kept).
    picked = []
    for _ in range(k):
        best = jnp.argmin(bounds, axis=-1)
        picked.append(best)
        bounds = jnp.where(jnp.arange(bounds.shape[-1])[None] == best[:, None], jnp.inf, bounds)
    return jnp.stack(picked).astype(jnp.int32), jnp.min(bounds)


def carry_rows(old: jax.Array, new: jax.Array, values: jax.Array,
               fresh: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Per-row values that follow their prism from the ``old`` to the ``new`` selection.

    Args:
      old, new: ``(k, R)`` prism indices (distinct within a row). values: ``(..., k, R)`` values
        aligned with ``old`` (leading axes: several row quantities at once).
      fresh: ``(..., k, R)`` values for rows whose prism is new.

    Returns:
      ``(..., k, R)`` values aligned with ``new``, and the ``(k, R)`` bool mask of carried rows.
    """
    moved = jnp.broadcast_to(fresh, jnp.broadcast_shapes(jnp.shape(fresh), jnp.shape(values)))
    carried = jnp.zeros(new.shape, bool)
    # One select per old candidate (at most one matches), fused into one loop by XLA.
    for j in range(old.shape[0]):
        hit = new == old[j][None]
        moved = jnp.where(hit, values[..., j : j + 1, :], moved)
        carried = carried | hit
    return moved, carried


def left_out_clearance(positions: jax.Array, room: Room, config: Config,
                       candidates: jax.Array) -> jax.Array:
    """Smallest distance bound between the path ``positions (nstep, 3)`` and any prism that is
    not among the row's ``candidates (k, R)`` (from :func:`select`), ``()`` metres (``inf``
    when every prism is a candidate)."""
    bounds = distance_bounds(positions, room, config)  # (R, P)
    p = room.centers.shape[0]
    chosen = jnp.any(candidates[:, None, :] == jnp.arange(p)[None, :, None], axis=0)  # (P, R)
    return jnp.min(jnp.where(chosen.T, jnp.inf, bounds))
