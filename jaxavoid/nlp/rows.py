"""Values and hand-derived derivatives of the geometric constraint rows, batched over rows.

"Structure of arrays": a point or vector is a tuple of its three component arrays; a row
quantity is an ``(m, R)`` array, m constraints (prisms, obstacles) by R rows (segments or
points), the rows along the minor axis. Every operation is elementwise over ``(m, R)`` (and,
under ``vmap``, over the batch), so XLA fuses and vectorises it, and reductions run over the
major axis. The formulas are those of :mod:`jaxavoid.nlp.model` (the tests compare values and
derivatives with ``jax.jacfwd`` of the model's functions); units are metres and seconds.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..problem import Obstacles, Paths, Room
from .model import INACTIVE
from .numerics import powers, smooth_max

_EPS = 1e-9  # as numerics.safe_norm

_Vec = tuple[jax.Array, jax.Array, jax.Array]
"""A point or vector by components (structure of arrays): three ``(R,)`` or ``(m, R)``."""


def smoothing_length(smoothing: float | jax.Array | None) -> jax.Array | None:
    """``None`` (exact constraints) or the smoothing length, floored at 1e-12 m."""
    return None if smoothing is None else jnp.maximum(smoothing, 1e-12)


def soft_abs(v: jax.Array, s: float | jax.Array | None) -> tuple[jax.Array, jax.Array]:
    """``sqrt(v^2 + s^2)`` (so ``sabs = result - s``) and ``d sabs / dv``, each shaped like
    ``v``; ``s = None`` is the exact absolute value."""
    if s is None:
        return jnp.abs(v), jnp.sign(v)
    root = jnp.sqrt(v * v + s * s)
    return root, v / root


def segment_prism(pa: _Vec, pb: _Vec, centers: _Vec, inflated: _Vec, mask: jax.Array,
                  smoothing: float | jax.Array | None) -> tuple[jax.Array, _Vec, _Vec]:
    """Segment-box separation of :func:`jaxavoid.nlp.model.segment_prism_margin`.

    Args:
      pa, pb: segment end points, tuples of three ``(R,)`` arrays, metres.
      centers, inflated: prism centres and inflated half sizes, tuples of three ``(m, R)``.
      mask: ``(m, R)`` real prisms. smoothing: length s > 0 (metres), or None for the exact
        separation.

    Returns:
      ``(margin (m, R), d/dpa, d/dpb)``, the derivatives tuples of three ``(m, R)`` arrays.

    Separating axes: the box normals ``e_k`` (gap ``sabs(r_k) - H_k - |d_k| / 2``) and
    ``d x e_k`` (gap ``sabs(r . u_k) - H . |u_k|``), with ``r`` the segment midpoint relative to
    the centre, ``d`` the segment and ``sabs(v) = sqrt(v^2 + s^2) - s``; the max over the six
    is :func:`~jaxavoid.nlp.numerics.smooth_max` at length s. Axes with
    ``|d x e_k|^2 <= 1e-12 (1 + |d|^2)`` are skipped, as in the model.
    """
    s = smoothing_length(smoothing)
    s0 = 0.0 if s is None else s
    d = [(b - a)[None] for a, b in zip(pa, pb, strict=True)]
    r = [0.5 * (a + b)[None] - c for a, b, c in zip(pa, pb, centers, strict=True)]
    soft = [soft_abs(v, s) for v in r]
    gaps = [soft[k][0] - s0 - inflated[k] - 0.5 * jnp.abs(d[k]) for k in range(3)]
    nd2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    cross = []
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        n2 = d[i] * d[i] + d[j] * d[j]
        usable = n2 > 1e-12 * (1.0 + nd2)
        inv = 1.0 / jnp.sqrt(jnp.where(usable, n2, 1.0))
        proj = (r[i] * d[j] - r[j] * d[i]) * inv
        radius = (inflated[i] * jnp.abs(d[j]) + inflated[j] * jnp.abs(d[i])) * inv
        root, slope = soft_abs(proj, s)
        gaps.append(jnp.where(usable, root - s0 - radius, -1e6))
        cross.append((i, j, usable, inv, proj, radius, slope))
    margin, weights = smooth_max(gaps, s)
    grad_r = [weights[k] * soft[k][1] for k in range(3)]
    grad_d = [-0.5 * weights[k] * jnp.sign(d[k]) for k in range(3)]
    for k, (i, j, usable, inv, proj, radius, slope) in enumerate(cross):
        wk = jnp.where(usable, weights[3 + k], 0.0)
        sp = wk * slope
        grad_r[i] = grad_r[i] + sp * d[j] * inv
        grad_r[j] = grad_r[j] - sp * d[i] * inv
        inv2 = inv * inv
        grad_d[j] = grad_d[j] + sp * (r[i] * inv - proj * d[j] * inv2) - wk * (
            inflated[i] * jnp.sign(d[j]) * inv - radius * d[j] * inv2)
        grad_d[i] = grad_d[i] + sp * (-r[j] * inv - proj * d[i] * inv2) - wk * (
            inflated[j] * jnp.sign(d[i]) * inv - radius * d[i] * inv2)
    ga = tuple(jnp.where(mask, 0.5 * gr - gd, 0.0) for gr, gd in zip(grad_r, grad_d, strict=True))
    gb = tuple(jnp.where(mask, 0.5 * gr + gd, 0.0) for gr, gd in zip(grad_r, grad_d, strict=True))
    return jnp.where(mask, margin, INACTIVE), ga, gb


def point_prism(points: _Vec, centers: _Vec, inflated: _Vec, mask: jax.Array,
                smoothing: float | jax.Array | None,
                horizontal_only: bool) -> tuple[jax.Array, _Vec]:
    """Point-outside-box margin of :func:`jaxavoid.nlp.model.smooth_prism_margin` (smoothed) or
    :func:`~jaxavoid.nlp.model.prism_margin` (``smoothing=None``).

    Args:
      points: tuple of three ``(R,)`` arrays, metres. centers, inflated: tuples of three
        ``(m, R)``, metres.
      mask: ``(m, R)``. smoothing: length s > 0 (metres), or None for the exact margin.

    Returns:
      ``(margin (m, R), d/dpoint)``, the derivative a tuple of three ``(m, R)`` arrays.
    """
    s = smoothing_length(smoothing)
    s0 = 0.0 if s is None else s
    delta = [p[None] - c for p, c in zip(points, centers, strict=True)]
    soft = [soft_abs(v, s) for v in delta]
    margins = [soft[k][0] - s0 - inflated[k] for k in range(3)]
    active = mask
    axes = 3
    if horizontal_only:
        active = active & (jnp.abs(delta[2]) - inflated[2] < 0.0)
        axes = 2
    value, weights = smooth_max(margins[:axes], s)
    grad = [weights[k] * soft[k][1] for k in range(axes)]
    if horizontal_only:
        grad.append(jnp.zeros_like(grad[0]))
    return (jnp.where(active, value, INACTIVE), tuple(jnp.where(active, g, 0.0) for g in grad))


def _poly_rows(coeffs: jax.Array, basis: jax.Array) -> jax.Array:
    """``sum_d coeffs[k, d] basis[r, d]`` as explicit products: ``(K, R)`` (fuses, unlike a
    small dot)."""
    return sum(coeffs[:, d][:, None] * basis[None, :, d] for d in range(coeffs.shape[-1]))


def obstacle_path(obstacles: Obstacles,
                  t: jax.Array) -> tuple[_Vec, _Vec, jax.Array, jax.Array]:
    """Predicted centres (metres) and velocities (m/s) at times ``t (R,)`` (seconds), tuples of
    three ``(K, R)``, and the safety distances (metres) with their time derivative (m/s),
    ``(K, R)``."""
    coeffs = obstacles.coeffs  # (K, 3, D)
    ncoef = coeffs.shape[-1]
    phi = powers(t, ncoef)  # (R, D)
    i = jnp.arange(ncoef, dtype=t.dtype)
    dphi = i * jnp.concatenate([jnp.zeros_like(phi[:, :1]), phi[:, :-1]], axis=1)
    pos = tuple(_poly_rows(coeffs[:, a, :], phi) for a in range(3))
    vel = tuple(_poly_rows(coeffs[:, a, :], dphi) for a in range(3))
    cov = jnp.sum(obstacles.cov, axis=1)  # (K, D, D): summed over axes
    var = sum(_poly_rows(cov[:, d, :], phi) * phi[None, :, d] for d in range(ncoef))
    dvar = 2.0 * sum(_poly_rows(cov[:, d, :], dphi) * phi[None, :, d] for d in range(ncoef))
    root = jnp.sqrt(jnp.maximum(var, 0.0) + 1e-18)
    dsigma = jnp.where(var > 0.0, dvar / (2.0 * root), 0.0)
    k = obstacles.inflation[:, None]
    return pos, vel, obstacles.d_safety[:, None] + k * (root - 1e-9), k * dsigma


def obstacle_bow(obstacles: Obstacles, tm: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``|o''(tm)|`` (m/s^2) and its derivative in tm, ``(K, R)``, at the step midpoints
    ``tm (R,)`` (seconds): the chord of one step bows away from the polynomial path by at most
    ``|o''| dt^2 / 8``."""
    coeffs = obstacles.coeffs
    ncoef = coeffs.shape[-1]
    i = jnp.arange(ncoef, dtype=tm.dtype)
    phi = powers(tm, ncoef)
    shift2 = jnp.pad(phi[:, : max(ncoef - 2, 0)], ((0, 0), (2, 0)))[:, :ncoef]
    shift3 = jnp.pad(phi[:, : max(ncoef - 3, 0)], ((0, 0), (3, 0)))[:, :ncoef]
    acc = [_poly_rows(coeffs[:, a, :], i * (i - 1) * shift2) for a in range(3)]
    jerk = [_poly_rows(coeffs[:, a, :], i * (i - 1) * (i - 2) * shift3) for a in range(3)]
    root = jnp.sqrt(sum(v * v for v in acc) + _EPS * _EPS)
    return root - _EPS, sum(a * j for a, j in zip(acc, jerk, strict=True)) / root


def _closest_approach(pa: _Vec, pb: _Vec, qa: _Vec,
                      qb: _Vec) -> tuple[jax.Array, jax.Array, _Vec]:
    """Closest approach of a point moving straight from ``pa`` to ``pb`` (three ``(R,)``) and
    one moving from ``qa`` to ``qb`` (three ``(m, R)``) over the same step: the fraction of
    the step ``(m, R)``, the smoothed distance ``sqrt(d^2 + eps^2)`` (metres) and the unit
    relative position there (three ``(m, R)``)."""
    r0 = [p[None] - q for p, q in zip(pa, qa, strict=True)]
    dr = [p1[None] - q1 - a for p1, q1, a in zip(pb, qb, r0, strict=True)]
    den = sum(v * v for v in dr)
    ok = den > 1e-18
    num = -sum(a * b for a, b in zip(r0, dr, strict=True))
    frac = jnp.where(ok, jnp.clip(num / jnp.where(ok, den, 1.0), 0.0, 1.0), 0.0)
    closest = [a + frac * b for a, b in zip(r0, dr, strict=True)]
    root = jnp.sqrt(sum(v * v for v in closest) + _EPS * _EPS)
    return frac, root, tuple(v / root for v in closest)


def segment_obstacle(pa: _Vec, pb: _Vec, t: jax.Array,
                     obstacles: Obstacles) -> tuple[jax.Array, _Vec, _Vec, jax.Array, jax.Array]:
    """Segment closest approach of :func:`jaxavoid.nlp.model.segment_obstacle_margin`.

    Args:
      pa, pb: tuples of three ``(R,)`` arrays, metres. t: ``(R + 1,)`` times of the points,
        seconds (segment r runs from ``t[r]`` to ``t[r + 1]``).

    Returns:
      ``(margin (K, R), d/dpa, d/dpb, d/dta (K, R), d/dtb (K, R))``, the point derivatives
      tuples of three ``(K, R)`` arrays. The distance's derivatives follow from the envelope
      theorem (the closest-approach fraction is optimal, so its own variation does not count).
    """
    pos, vel, dist, ddist = obstacle_path(obstacles, t)
    oa, ob = tuple(v[:, :-1] for v in pos), tuple(v[:, 1:] for v in pos)
    va, vb = tuple(v[:, :-1] for v in vel), tuple(v[:, 1:] for v in vel)
    da, db, dda, ddb = dist[:, :-1], dist[:, 1:], ddist[:, :-1], ddist[:, 1:]
    ta, tb = t[:-1], t[1:]
    frac, root, unit = _closest_approach(pa, pb, oa, ob)
    first = da >= db  # the larger safety distance counts
    h = (tb - ta)[None]
    bow, dbow = obstacle_bow(obstacles, 0.5 * (ta + tb))
    margin = root - _EPS - jnp.where(first, da, db) - bow * h * h / 8.0
    g_pa = [(1.0 - frac) * u for u in unit]
    g_pb = [frac * u for u in unit]
    g_ta = -sum(g * v for g, v in zip(g_pa, va, strict=True)) - jnp.where(first, dda, 0.0)
    g_tb = -sum(g * v for g, v in zip(g_pb, vb, strict=True)) - jnp.where(first, 0.0, ddb)
    g_ta = g_ta - 0.5 * dbow * h * h / 8.0 + bow * h / 4.0
    g_tb = g_tb - 0.5 * dbow * h * h / 8.0 - bow * h / 4.0
    on = obstacles.mask[:, None]
    return (jnp.where(on, margin, INACTIVE), tuple(jnp.where(on, g, 0.0) for g in g_pa),
            tuple(jnp.where(on, g, 0.0) for g in g_pb), jnp.where(on, g_ta, 0.0),
            jnp.where(on, g_tb, 0.0))


def point_obstacle(points: _Vec, t: jax.Array,
                   obstacles: Obstacles) -> tuple[jax.Array, _Vec, jax.Array]:
    """Point distance of :func:`jaxavoid.nlp.model.obstacle_margin` for ``points`` (tuple of
    three ``(R,)``, metres) at times ``t (R,)`` (seconds): ``(margin (K, R), d/dpoint (tuple of
    three (K, R)), d/dt (K, R))``."""
    pos, vel, safety, dsafety = obstacle_path(obstacles, t)
    rel = [p[None] - o for p, o in zip(points, pos, strict=True)]
    root = jnp.sqrt(sum(v * v for v in rel) + _EPS * _EPS)
    unit = [v / root for v in rel]
    on = obstacles.mask[:, None]
    g_t = -sum(u * v for u, v in zip(unit, vel, strict=True)) - dsafety
    return (jnp.where(on, root - _EPS - safety, INACTIVE),
            tuple(jnp.where(on, u, 0.0) for u in unit), jnp.where(on, g_t, 0.0))


def path_states(paths: Paths, t: jax.Array) -> tuple[_Vec, _Vec]:
    """Positions (metres) and velocities (m/s) of the other UAVs at times ``t (R,)`` (seconds),
    tuples of three ``(U, R)``: straight at constant velocity between nodes, held outside
    them (the velocity of a piece holds from its start up to its end)."""
    start, end = paths.times[:, None, :-1], paths.times[:, None, 1:]  # (U, 1, M-1)
    span = end - start
    inv = 1.0 / jnp.where(span > 0, span, 1.0)
    tq = t[None, :, None]
    frac = jnp.clip((tq - start) * inv, 0.0, 1.0)  # (U, R, M-1)
    rate = jnp.where((tq >= start) & (tq < end), inv, 0.0)
    step = [paths.nodes[:, 1:, a] - paths.nodes[:, :-1, a] for a in range(3)]  # (U, M-1)
    pos = tuple(paths.nodes[:, 0, a][:, None] + jnp.sum(frac * step[a][:, None], -1)
                for a in range(3))
    vel = tuple(jnp.sum(rate * step[a][:, None], -1) for a in range(3))
    return pos, vel


def _path_bow(paths: Paths, ta: jax.Array, tb: jax.Array, qa: _Vec, qb: _Vec, va: _Vec,
              vb: _Vec) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Largest distance from the chord ``qa -> qb`` of the nodes inside each step
    ``(ta, tb)`` (``(R,)`` seconds), ``(U, R)`` metres (0 without nodes inside), and its
    derivatives in ta and tb, ``(U, R)`` m/s (the envelope of the largest)."""
    h = jnp.where(tb > ta, tb - ta, 1.0)[None, :, None]
    tau = paths.times[:, None, :]  # (U, 1, M)
    s = (tau - ta[None, :, None]) / h  # (U, R, M)
    chord_step = [(b - a)[..., None] for a, b in zip(qa, qb, strict=True)]
    dev = [paths.nodes[:, None, :, a] - qa[a][..., None] - s * chord_step[a] for a in range(3)]
    norm = jnp.sqrt(sum(e * e for e in dev) + _EPS * _EPS) - _EPS
    inside = (tau > ta[None, :, None]) & (tau < tb[None, :, None])
    norm = jnp.where(inside, norm, 0.0)
    worst = jnp.argmax(norm, axis=-1)[..., None]

    def at_worst(v):
        return jnp.take_along_axis(v, worst, axis=-1)[..., 0]

    bow, sk = at_worst(norm), at_worst(s)
    unit = [at_worst(e) / jnp.maximum(bow + _EPS, 2.0 * _EPS) for e in dev]
    rate = [c[..., 0] / h[..., 0] for c in chord_step]
    d_ta = -(1.0 - sk) * sum(u * (v - r) for u, v, r in zip(unit, va, rate, strict=True))
    d_tb = -sk * sum(u * (v - r) for u, v, r in zip(unit, vb, rate, strict=True))
    on = bow > 0.0
    return bow, jnp.where(on, d_ta, 0.0), jnp.where(on, d_tb, 0.0)


def segment_path(pa: _Vec, pb: _Vec, t: jax.Array,
                 paths: Paths) -> tuple[jax.Array, _Vec, _Vec, jax.Array, jax.Array]:
    """Conservative segment closest approach of
    :func:`jaxavoid.nlp.model.segment_path_margin` to the other UAVs.

    Args:
      pa, pb: tuples of three ``(R,)`` arrays, metres. t: ``(R + 1,)`` times of the points,
        seconds.

    Returns:
      ``(margin (U, R), d/dpa, d/dpb, d/dta (U, R), d/dtb (U, R))`` as
      :func:`segment_obstacle` (envelope derivatives of the closest approach and the bow).
    """
    pos, vel = path_states(paths, t)
    qa, qb = tuple(v[:, :-1] for v in pos), tuple(v[:, 1:] for v in pos)
    va, vb = tuple(v[:, :-1] for v in vel), tuple(v[:, 1:] for v in vel)
    frac, root, unit = _closest_approach(pa, pb, qa, qb)
    bow, dbow_a, dbow_b = _path_bow(paths, t[:-1], t[1:], qa, qb, va, vb)
    margin = root - _EPS - bow - paths.separation[:, None]
    g_pa = [(1.0 - frac) * u for u in unit]
    g_pb = [frac * u for u in unit]
    g_ta = -sum(g * v for g, v in zip(g_pa, va, strict=True)) - dbow_a
    g_tb = -sum(g * v for g, v in zip(g_pb, vb, strict=True)) - dbow_b
    on = paths.mask[:, None]
    return (jnp.where(on, margin, INACTIVE), tuple(jnp.where(on, g, 0.0) for g in g_pa),
            tuple(jnp.where(on, g, 0.0) for g in g_pb), jnp.where(on, g_ta, 0.0),
            jnp.where(on, g_tb, 0.0))


def point_path(points: _Vec, t: jax.Array, paths: Paths) -> tuple[jax.Array, _Vec, jax.Array]:
    """Point distance of :func:`jaxavoid.nlp.model.path_margin` for ``points`` (tuple of three
    ``(R,)``, metres) at times ``t (R,)`` (seconds): ``(margin (U, R), d/dpoint, d/dt)``."""
    pos, vel = path_states(paths, t)
    rel = [p[None] - q for p, q in zip(points, pos, strict=True)]
    root = jnp.sqrt(sum(v * v for v in rel) + _EPS * _EPS)
    unit = [v / root for v in rel]
    on = paths.mask[:, None]
    g_t = -sum(u * v for u, v in zip(unit, vel, strict=True))
    return (jnp.where(on, root - _EPS - paths.separation[:, None], INACTIVE),
            tuple(jnp.where(on, u, 0.0) for u in unit), jnp.where(on, g_t, 0.0))


def gather_prisms(room: Room, candidates: jax.Array | None,
                  rows: int) -> tuple[_Vec, _Vec, jax.Array]:
    """Centres, inflated halves (tuples of three ``(m, R)`` arrays) and mask ``(m, R)`` of the
    prisms each row is constrained against: ``candidates (m, R)`` prism indices, or None for
    every prism."""
    inflated = room.halves + room.clearance
    if candidates is None:
        shape = (room.centers.shape[0], rows)
        return (tuple(jnp.broadcast_to(room.centers[:, a, None], shape) for a in range(3)),
                tuple(jnp.broadcast_to(inflated[:, a, None], shape) for a in range(3)),
                jnp.broadcast_to(room.mask[:, None], shape))
    return (tuple(room.centers[:, a][candidates] for a in range(3)),
            tuple(inflated[:, a][candidates] for a in range(3)), room.mask[candidates])
