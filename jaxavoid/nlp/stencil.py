"""The NLP's constraints grouped by stencil, with hand-derived Jacobians.

Every constraint of the collocation NLP depends on one, two or three consecutive points and on
tf, so its Jacobian is a few ``(3,)`` blocks and a tf entry. Three groups, each a
:class:`StencilRows`:

* ``segments``, one row block per segment ``i`` (points ``i, i+1``; ``nstep - 1`` rows): with
  ``config.between_nodes`` the prisms (segment-box separation, smoothed) and obstacles (closest
  approach of the segment to the obstacle's chord), then the speed limit; without it only the
  speed limit;
* ``nodes``, one row block per interior point ``j = 1 .. nstep-2``: the height band (2), the
  ghost-node acceleration rows of the boundary velocities (active at the first / last interior
  point only), the duration bound (first interior point only), and without
  ``config.between_nodes`` the paper's point constraints on prisms and obstacles;
* ``triplets``, one row per interior point (points ``j-1, j, j+1``): the acceleration limit.

Values equal those of :mod:`jaxavoid.nlp.model` (the tests check values and derivatives against
``jax.jacfwd`` of the model's functions). Prism rows are evaluated on *candidate* prisms only:
``candidates`` holds, per row block, the indices of the prisms that block constrains (see
:mod:`jaxavoid.nlp.broadphase`); ``None`` means every prism of the room.

Inactive entries (padding, masked prisms or obstacles, inactive ghost rows) are the constant
:data:`~jaxavoid.nlp.model.INACTIVE` with zero derivative, so every group keeps a fixed shape.
Shapes below: R rows, m constraints per row, w stencil width; positions in metres, tf in
seconds.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax.numpy as jnp

from ..problem import Config, Problem
from .model import INACTIVE, scheduled_z, unpack
from .numerics import powers

_EPS = 1e-9  # as numerics.safe_norm


class StencilRows(NamedTuple):
    """Values and Jacobian of one constraint group.

    Attributes:
      c: ``(R, m)`` constraint values (feasible when >= 0).
      jac: ``(w, 3, R, m)`` derivatives with respect to the ``w`` stencil points, component by
        component (zero for the fixed end points of the leg and, in horizontal-only mode, for
        z).
      jac_tf: ``(R, m)`` derivatives with respect to tf.
    """

    c: jnp.ndarray
    jac: jnp.ndarray
    jac_tf: jnp.ndarray


class Linearization(NamedTuple):
    """All constraint groups at one iterate (see the module docstring)."""

    segments: StencilRows
    nodes: StencilRows
    triplets: StencilRows


class Layout(NamedTuple):
    """Static sizes of the groups: constraints per row and where each kind starts."""

    nseg: int  # rows of the segment group (nstep - 1)
    nnode: int  # rows of the node and triplet groups (nstep - 2)
    m_seg: int
    m_node: int
    seg_prisms: int  # candidate prisms per segment row (0 without between_nodes)
    node_prisms: int  # candidate prisms per node row (0 with between_nodes)
    obstacles: int  # K
    seg_speed: int  # column of the speed limit in the segment group
    node_ghost_start: int  # columns in the node group
    node_ghost_end: int

    @property
    def m(self) -> int:
        """Total number of constraints."""
        return self.nseg * self.m_seg + self.nnode * (self.m_node + 1)


def layout(config: Config, num_prisms: int, num_obstacles: int, candidates: int) -> Layout:
    """Static layout for a room of ``num_prisms`` slots, K obstacles and ``candidates`` prisms
    kept per row (``candidates >= num_prisms`` keeps them all)."""
    kc = min(candidates, num_prisms)
    k = num_obstacles
    if config.between_nodes:
        m_seg, m_node = kc + k + 1, 5
        seg_p, node_p = kc, 0
    else:
        kc_node = 1 if config.prism_form == "closest" else kc
        m_seg, m_node = 1, 5 + kc_node + k
        seg_p, node_p = 0, kc_node
    return Layout(config.nstep - 1, config.nstep - 2, m_seg, m_node, seg_p, node_p, k,
                  m_seg - 1, 2, 3)


def flatten(lin: Linearization) -> jnp.ndarray:
    """All constraint values as one ``(m,)`` vector: segments, nodes, triplets (row-major)."""
    return jnp.concatenate([g.c.reshape(-1) for g in lin])


def split(lin: Linearization, w) -> tuple:
    """A ``(m,)`` vector in the layout of :func:`flatten`, as one ``(R, m)`` array per group."""
    out, start = [], 0
    for g in lin:
        size = g.c.size
        out.append(w[start : start + size].reshape(g.c.shape))
        start += size
    return tuple(out)


# ----------------------------------------------------------------------------- geometry rows
#
# The geometry is written "structure of arrays": a vector is a tuple of its three component
# arrays, each shaped (R, P) or (R,), so that every operation is elementwise over rows and
# prisms (and, under vmap, over the batch) and XLA fuses them with no size-3 minor axis.


def _soft_max(gaps, s):
    """Conservative smooth max of a list of equally shaped arrays: value and softmax weights."""
    top = functools.reduce(jnp.maximum, gaps)
    es = [jnp.exp((g - top) / s) for g in gaps]
    total = sum(es)
    value = top + s * jnp.log(total) - s * math.log(len(gaps))
    return value, [e / total for e in es]


def segment_prism_rows(pa, pb, centers, inflated, mask, smoothing):
    """Smoothed segment-box separation of :func:`jaxavoid.nlp.model.segment_prism_margin`.

    Args:
      pa, pb: segment end points, each a tuple of three ``(R,)`` component arrays, metres.
      centers, inflated: prism centres and inflated half sizes, tuples of three ``(R, P)``
        arrays. mask: ``(R, P)`` real prisms. smoothing: length s > 0, metres.

    Returns:
      ``(margin (R, P), d/dpa, d/dpb)``, the derivatives as tuples of three ``(R, P)`` arrays.

    Separating axes: the box normals ``e_k`` (gap ``sabs(r_k) - H_k - |d_k| / 2``) and
    ``d x e_k`` (gap ``sabs(r . u_k) - H . |u_k|``), with ``r`` the segment midpoint relative to
    the centre, ``d`` the segment and ``sabs(v) = sqrt(v^2 + s^2) - s``; the max over the six
    is a log-sum-exp at temperature s. Axes ``d x e_k`` with ``|d x e_k|^2 <= 1e-12 (1 + |d|^2)``
    are skipped, as in the model.
    """
    s = jnp.maximum(smoothing, 1e-12)
    d = [b - a for a, b in zip(pa, pb, strict=True)]
    r = [0.5 * (a + b)[:, None] - c for a, b, c in zip(pa, pb, centers, strict=True)]
    dc = [v[:, None] for v in d]
    sq = [jnp.sqrt(v * v + s * s) for v in r]
    gaps = [sq[k] - s - inflated[k] - 0.5 * jnp.abs(dc[k]) for k in range(3)]
    nd2 = dc[0] * dc[0] + dc[1] * dc[1] + dc[2] * dc[2]
    cross = []
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        n2 = dc[i] * dc[i] + dc[j] * dc[j]
        usable = n2 > 1e-12 * (1.0 + nd2)
        inv = 1.0 / jnp.sqrt(jnp.where(usable, n2, 1.0))
        proj = (r[i] * dc[j] - r[j] * dc[i]) * inv
        radius = (inflated[i] * jnp.abs(dc[j]) + inflated[j] * jnp.abs(dc[i])) * inv
        sqp = jnp.sqrt(proj * proj + s * s)
        gaps.append(jnp.where(usable, sqp - s - radius, -1e6))
        cross.append((i, j, usable, inv, proj, radius, sqp))
    margin, weights = _soft_max(gaps, s)
    grad_r = [weights[k] * r[k] / sq[k] for k in range(3)]
    grad_d = [-0.5 * weights[k] * jnp.sign(dc[k]) for k in range(3)]
    for k, (i, j, usable, inv, proj, radius, sqp) in enumerate(cross):
        wk = jnp.where(usable, weights[3 + k], 0.0)
        sp = wk * proj / sqp
        grad_r[i] = grad_r[i] + sp * dc[j] * inv
        grad_r[j] = grad_r[j] - sp * dc[i] * inv
        inv2 = inv * inv
        grad_d[j] = grad_d[j] + sp * (r[i] * inv - proj * dc[j] * inv2) - wk * (
            inflated[i] * jnp.sign(dc[j]) * inv - radius * dc[j] * inv2)
        grad_d[i] = grad_d[i] + sp * (-r[j] * inv - proj * dc[i] * inv2) - wk * (
            inflated[j] * jnp.sign(dc[i]) * inv - radius * dc[i] * inv2)
    ga = tuple(jnp.where(mask, 0.5 * gr - gd, 0.0) for gr, gd in zip(grad_r, grad_d, strict=True))
    gb = tuple(jnp.where(mask, 0.5 * gr + gd, 0.0) for gr, gd in zip(grad_r, grad_d, strict=True))
    return jnp.where(mask, margin, INACTIVE), ga, gb


def point_prism_rows(points, centers, inflated, mask, smoothing, horizontal_only):
    """Smoothed point-outside-box margin of :func:`jaxavoid.nlp.model.smooth_prism_margin`.

    Args:
      points: tuple of three ``(R,)`` arrays. centers, inflated: tuples of three ``(R, P)``
        arrays. mask: ``(R, P)``.

    Returns:
      ``(margin (R, P), d/dpoint)``, the derivative a tuple of three ``(R, P)`` arrays.
    """
    s = jnp.maximum(smoothing, 1e-12)
    delta = [p[:, None] - c for p, c in zip(points, centers, strict=True)]
    sq = [jnp.sqrt(v * v + s * s) for v in delta]
    margins = [sq[k] - s - inflated[k] for k in range(3)]
    active = mask
    axes = 3
    if horizontal_only:
        active = active & (jnp.abs(delta[2]) - inflated[2] < 0.0)
        axes = 2
    value, weights = _soft_max(margins[:axes], s)
    grad = [weights[k] * delta[k] / sq[k] for k in range(axes)]
    if horizontal_only:
        grad.append(jnp.zeros_like(grad[0]))
    return (jnp.where(active, value, INACTIVE), tuple(jnp.where(active, g, 0.0) for g in grad))


def _obstacle_path(obstacles, t):
    """Predicted centres and velocities at times ``t (R,)``, tuples of three ``(R, K)``
    arrays, and the safety distances with their time derivative, ``(R, K)``."""
    coeffs = obstacles.coeffs  # (K, 3, D)
    ncoef = coeffs.shape[-1]
    phi = powers(t, ncoef)  # (R, D)
    i = jnp.arange(ncoef, dtype=t.dtype)
    dphi = i * jnp.concatenate([jnp.zeros_like(phi[:, :1]), phi[:, :-1]], axis=1)
    pos = tuple(phi @ coeffs[:, a, :].T for a in range(3))
    vel = tuple(dphi @ coeffs[:, a, :].T for a in range(3))
    cov = jnp.sum(obstacles.cov, axis=1)  # (K, D, D): summed over axes
    var = jnp.einsum("rd,kde,re->rk", phi, cov, phi)
    dvar = 2.0 * jnp.einsum("rd,kde,re->rk", phi, cov, dphi)
    root = jnp.sqrt(jnp.maximum(var, 0.0) + 1e-18)
    dsigma = jnp.where(var > 0.0, dvar / (2.0 * root), 0.0)
    k = obstacles.inflation[None]
    return pos, vel, obstacles.d_safety[None] + k * (root - 1e-9), k * dsigma


def _obstacle_bow(obstacles, tm):
    """``|o''(tm)|`` and its derivative in tm, ``(R, K)`` (the chord's bow is
    ``|o''| dt^2 / 8``)."""
    coeffs = obstacles.coeffs
    ncoef = coeffs.shape[-1]
    i = jnp.arange(ncoef, dtype=tm.dtype)
    phi = powers(tm, ncoef)
    shift2 = jnp.pad(phi[:, : max(ncoef - 2, 0)], ((0, 0), (2, 0)))[:, :ncoef]
    shift3 = jnp.pad(phi[:, : max(ncoef - 3, 0)], ((0, 0), (3, 0)))[:, :ncoef]
    acc = [(i * (i - 1) * shift2) @ coeffs[:, a, :].T for a in range(3)]
    jerk = [(i * (i - 1) * (i - 2) * shift3) @ coeffs[:, a, :].T for a in range(3)]
    root = jnp.sqrt(sum(v * v for v in acc) + _EPS * _EPS)
    return root - _EPS, sum(a * j for a, j in zip(acc, jerk, strict=True)) / root


def segment_obstacle_rows(pa, pb, ta, tb, obstacles):
    """Segment closest approach of :func:`jaxavoid.nlp.model.segment_obstacle_margin`.

    Args:
      pa, pb: tuples of three ``(R,)`` arrays. ta, tb: ``(R,)`` times of the end points, s.

    Returns:
      ``(margin (R, K), d/dpa, d/dpb, d/dta (R, K), d/dtb (R, K))``, the point derivatives as
      tuples of three ``(R, K)`` arrays. The distance's derivatives follow from the envelope
      theorem (the closest-approach fraction is optimal, so its own variation does not count).
    """
    oa, va, da, dda = _obstacle_path(obstacles, ta)
    ob, vb, db, ddb = _obstacle_path(obstacles, tb)
    r0 = [p[:, None] - o for p, o in zip(pa, oa, strict=True)]
    r1 = [p[:, None] - o for p, o in zip(pb, ob, strict=True)]
    dr = [b - a for a, b in zip(r0, r1, strict=True)]
    den = sum(v * v for v in dr)
    ok = den > 1e-18
    num = -sum(a * b for a, b in zip(r0, dr, strict=True))
    frac = jnp.where(ok, jnp.clip(num / jnp.where(ok, den, 1.0), 0.0, 1.0), 0.0)
    closest = [a + frac * b for a, b in zip(r0, dr, strict=True)]
    root = jnp.sqrt(sum(v * v for v in closest) + _EPS * _EPS)
    unit = [v / root for v in closest]
    first = da >= db  # the larger safety distance counts
    safety = jnp.where(first, da, db)
    h = (tb - ta)[:, None]
    bow, dbow = _obstacle_bow(obstacles, 0.5 * (ta + tb))
    margin = root - _EPS - safety - bow * h * h / 8.0
    g_pa = [(1.0 - frac) * u for u in unit]
    g_pb = [frac * u for u in unit]
    g_ta = -sum(g * v for g, v in zip(g_pa, va, strict=True)) - jnp.where(first, dda, 0.0)
    g_tb = -sum(g * v for g, v in zip(g_pb, vb, strict=True)) - jnp.where(first, 0.0, ddb)
    g_ta = g_ta - 0.5 * dbow * h * h / 8.0 + bow * h / 4.0
    g_tb = g_tb - 0.5 * dbow * h * h / 8.0 - bow * h / 4.0
    on = obstacles.mask[None]
    return (jnp.where(on, margin, INACTIVE), tuple(jnp.where(on, g, 0.0) for g in g_pa),
            tuple(jnp.where(on, g, 0.0) for g in g_pb), jnp.where(on, g_ta, 0.0),
            jnp.where(on, g_tb, 0.0))


def point_obstacle_rows(points, t, obstacles):
    """Point distance of :func:`jaxavoid.nlp.model.obstacle_margin`: ``(margin (R, K),
    d/dpoint (tuple of three (R, K)), d/dt (R, K))``."""
    pos, vel, safety, dsafety = _obstacle_path(obstacles, t)
    rel = [p[:, None] - o for p, o in zip(points, pos, strict=True)]
    root = jnp.sqrt(sum(v * v for v in rel) + _EPS * _EPS)
    unit = [v / root for v in rel]
    on = obstacles.mask[None]
    g_t = -sum(u * v for u, v in zip(unit, vel, strict=True)) - dsafety
    return (jnp.where(on, root - _EPS - safety, INACTIVE), tuple(jnp.where(on, u, 0.0)
            for u in unit), jnp.where(on, g_t, 0.0))


# ----------------------------------------------------------------------------- the groups


def _gather_prisms(room, candidates, rows):
    """Centres, inflated halves (tuples of three ``(R, P')`` arrays) and mask of the candidate
    prisms per row."""
    inflated = room.halves + room.clearance
    if candidates is None:
        shape = (rows, room.centers.shape[0])
        return (tuple(jnp.broadcast_to(room.centers[:, a], shape) for a in range(3)),
                tuple(jnp.broadcast_to(inflated[:, a], shape) for a in range(3)),
                jnp.broadcast_to(room.mask, shape))
    return (tuple(room.centers[:, a][candidates] for a in range(3)),
            tuple(inflated[:, a][candidates] for a in range(3)), room.mask[candidates])


def _components(v):
    return tuple(v[..., a] for a in range(3))


def _difference_rows(positions, tf, problem: Problem, config: Config):
    """Speed (per segment), acceleration (per interior point) and ghost rows: values, point
    derivatives ``(w, 3, R)`` and tf derivatives."""
    n = config.nstep
    leg, lim = problem.leg, problem.limits
    dt = tf / (n - 1)
    d = positions[1:] - positions[:-1]
    vs = (lim.v_max * dt) ** 2
    d2 = jnp.sum(d * d, -1)
    speed = (1.0 - d2 / vs, jnp.stack([2.0 * d.T / vs, -2.0 * d.T / vs]),
             2.0 * d2 / (vs * dt) / (n - 1))
    sa = (lim.a_max * dt * dt) ** 2
    dd = positions[2:] - 2.0 * positions[1:-1] + positions[:-2]
    dd2 = jnp.sum(dd * dd, -1)
    g = -2.0 * dd.T / sa
    accel = (1.0 - dd2 / sa, jnp.stack([g, -2.0 * g, g]), 4.0 * dd2 / (sa * dt) / (n - 1))
    g0 = d[0] - leg.v_start * dt
    g1 = -d[-1] + leg.v_end * dt
    ghost_start = (1.0 - jnp.sum(g0 * g0) / sa, -2.0 * g0 / sa, (2.0 * jnp.dot(
        g0, leg.v_start) / sa + 4.0 * jnp.sum(g0 * g0) / (sa * dt)) / (n - 1))
    ghost_end = (1.0 - jnp.sum(g1 * g1) / sa, -2.0 * g1 / sa, (-2.0 * jnp.dot(
        g1, leg.v_end) / sa + 4.0 * jnp.sum(g1 * g1) / (sa * dt)) / (n - 1))
    return speed, accel, ghost_start, ghost_end


def _stack_jac(parts):
    """Per-kind point derivatives (each ``(w, 3, R, m_i)``) joined along m."""
    return jnp.concatenate(parts, axis=-1)


def linearize(x, problem: Problem, config: Config, smoothing, candidates=None) -> Linearization:
    """Values and stencil Jacobians of every constraint at decision vector ``x``.

    Args:
      smoothing: smoothing length of the prism constraints, metres (> 0).
      candidates: ``(R, P')`` int prism indices per segment row (``between_nodes``) or per
        interior point (point form), or None for every prism.
    """
    n = config.nstep
    positions, tf = unpack(x, problem, config)
    dtype = positions.dtype
    t = jnp.linspace(0.0, 1.0, n, dtype=dtype) * tf
    frac = jnp.arange(n, dtype=dtype) / (n - 1)
    room, obs, leg = problem.room, problem.obstacles, problem.leg
    speed, accel, ghost_start, ghost_end = _difference_rows(positions, tf, problem, config)
    comp = _components(positions)
    a_pts = tuple(v[:-1] for v in comp)
    b_pts = tuple(v[1:] for v in comp)
    inner = tuple(v[1:-1] for v in comp)
    seg_c, seg_j, seg_t = [], [], []
    node_c, node_j, node_t = [], [], []
    if config.between_nodes:
        centers, inflated, mask = _gather_prisms(room, candidates, n - 1)
        pm, pga, pgb = segment_prism_rows(a_pts, b_pts, centers, inflated, mask, smoothing)
        om, oga, ogb, ogta, ogtb = segment_obstacle_rows(a_pts, b_pts, t[:-1], t[1:], obs)
        seg_c += [pm, om]
        seg_j += [jnp.stack([jnp.stack(pga), jnp.stack(pgb)]),
                  jnp.stack([jnp.stack(oga), jnp.stack(ogb)])]
        seg_t += [jnp.zeros_like(pm), ogta * frac[:-1, None] + ogtb * frac[1:, None]]
    else:
        if config.prism_form == "closest" and candidates is None:
            raise ValueError("prism_form='closest' needs candidates (one prism per point)")
        centers, inflated, mask = _gather_prisms(room, candidates, n - 2)
        pm, pg = point_prism_rows(inner, centers, inflated, mask, smoothing,
                                  config.horizontal_only)
        om, og, ogt = point_obstacle_rows(inner, t[1:-1], obs)
        node_c += [pm, om]
        node_j += [jnp.stack(pg)[None], jnp.stack(og)[None]]
        node_t += [jnp.zeros_like(pm), ogt * frac[1:-1, None]]
    seg_c.append(speed[0][:, None])
    seg_j.append(speed[1][..., None])
    seg_t.append(speed[2][:, None])
    # Node rows: height band, ghost rows (first / last interior point), duration (first).
    j = jnp.arange(n - 2)
    first, last = j == 0, j == n - 3
    on_start, on_end = first & leg.fix_v_start, last & leg.fix_v_end
    zero = jnp.zeros(n - 2, dtype)
    if config.horizontal_only:
        height = jnp.full((n - 2, 2), INACTIVE, dtype)
        height_j = jnp.zeros((1, 3, n - 2, 2), dtype)
    else:
        z = inner[2]
        height = jnp.stack([z, room.h_max - z], -1)
        ones = jnp.ones_like(z)
        height_j = jnp.stack([jnp.stack([zero, zero]), jnp.stack([zero, zero]),
                              jnp.stack([ones, -ones])])[None].transpose(0, 1, 3, 2)
    duration = tf - 1e-3 * leg.tf_sched
    boundary_c = jnp.stack([jnp.where(on_start, ghost_start[0], INACTIVE),
                            jnp.where(on_end, ghost_end[0], INACTIVE),
                            jnp.where(first, duration, INACTIVE)], -1)
    gs = jnp.where(on_start[None], ghost_start[1][:, None], 0.0)  # (3, R)
    ge = jnp.where(on_end[None], ghost_end[1][:, None], 0.0)
    boundary_j = jnp.stack([gs, ge, jnp.zeros_like(gs)], -1)[None]  # (1, 3, R, 3)
    boundary_t = jnp.stack([jnp.where(on_start, ghost_start[2], 0.0),
                            jnp.where(on_end, ghost_end[2], 0.0),
                            jnp.where(first, 1.0, zero)], -1)
    node_c = [height, boundary_c] + node_c
    node_j = [height_j, boundary_j] + node_j
    node_t = [jnp.zeros_like(height), boundary_t] + node_t

    def group(cs, js, ts, width):
        c = jnp.concatenate(cs, 1)
        jac = _stack_jac(js)
        return StencilRows(c, _drop_fixed(jac, width, config), jnp.concatenate(ts, 1))

    segments = group(seg_c, seg_j, seg_t, 2)
    nodes = group(node_c, node_j, node_t, 1)
    triplets = group([accel[0][:, None]], [accel[1][..., None]], [accel[2][:, None]], 3)
    return Linearization(segments, nodes, triplets)


def _drop_fixed(jac, width, config: Config):
    """Zeroes the derivatives of the fixed end points (and of z in horizontal-only mode);
    ``jac`` is ``(w, 3, R, m)``."""
    if width == 2:
        jac = jac.at[0, :, 0].set(0.0).at[1, :, -1].set(0.0)
    elif width == 3:
        jac = jac.at[0, :, 0].set(0.0).at[2, :, -1].set(0.0)
    if config.horizontal_only:
        jac = jac.at[:, 2].set(0.0)
    return jac


def values(x, problem: Problem, config: Config, smoothing, candidates=None) -> jnp.ndarray:
    """All constraint values, ``(m,)`` in the layout of :func:`flatten` (no derivatives are
    computed under ``jit``: they are dead code)."""
    return flatten(linearize(x, problem, config, smoothing, candidates))


# ----------------------------------------------------------------------------- products


def _pad_rows(a, before, after):
    """Pads the leading (row) axis."""
    return jnp.pad(a, ((before, after),) + ((0, 0),) * (a.ndim - 1))


def _point_steps(dx, nstep):
    """Decision step to per-point components ``(3, nstep)`` with zeros at the fixed ends."""
    return jnp.pad(dx[:-1].reshape(nstep - 2, 3).T, ((0, 0), (1, 1)))


# Stencil offsets of each group's points, in the full point numbering 0..nstep-1: row r of the
# segment group touches points r, r+1; of the node group point r+1; of the triplets r..r+2.
_OFFSETS = {"segments": (0, 1), "nodes": (1,), "triplets": (0, 1, 2)}


def _groups(lin: Linearization):
    return zip(lin._fields, lin, strict=True)


def jvp(lin: Linearization, dx) -> jnp.ndarray:
    """``J dx``, ``(m,)``."""
    nstep = lin.segments.c.shape[0] + 1
    dp = _point_steps(dx, nstep)
    out = []
    for name, g in _groups(lin):
        rows = g.c.shape[0]
        acc = g.jac_tf * dx[-1]
        for u, off in enumerate(_OFFSETS[name]):
            for k in range(3):
                acc = acc + g.jac[u, k] * dp[k, off : off + rows, None]
        out.append(acc.reshape(-1))
    return jnp.concatenate(out)


def vjp(lin: Linearization, w) -> jnp.ndarray:
    """``J^T w``, ``(3 (nstep - 2) + 1,)``; sums by shifted slices (no scatter)."""
    nstep = lin.segments.c.shape[0] + 1
    grad = jnp.zeros((3, nstep), w.dtype)
    dtf = jnp.zeros((), w.dtype)
    for (name, g), wg in zip(_groups(lin), split(lin, w), strict=True):
        rows = g.c.shape[0]
        for u, off in enumerate(_OFFSETS[name]):
            part = jnp.sum(g.jac[u] * wg[None], axis=-1)  # (3, R)
            grad = grad + jnp.pad(part, ((0, 0), (off, nstep - rows - off)))
        dtf = dtf + jnp.sum(g.jac_tf * wg)
    return jnp.concatenate([grad[:, 1:-1].T.reshape(-1), dtf[None]])


class Band(NamedTuple):
    """A symmetric block-pentadiagonal matrix with a tf border, over the interior points.

    Attributes:
      diag: ``(nb, 3, 3)`` diagonal blocks ``K[j, j]``.
      sub1: ``(nb, 3, 3)`` blocks ``K[j, j-1]`` (row 0 is zero).
      sub2: ``(nb, 3, 3)`` blocks ``K[j, j-2]`` (rows 0 and 1 are zero).
      border: ``(nb, 3)`` the tf column ``K[j, tf]``.
      corner: ``()`` ``K[tf, tf]``.
    """

    diag: jnp.ndarray
    sub1: jnp.ndarray
    sub2: jnp.ndarray
    border: jnp.ndarray
    corner: jnp.ndarray


def _outer_sum(ga, gb, weight):
    """``sum_m weight ga_k gb_l`` for ``ga, gb (3, R, m)``: ``(R, 3, 3)``."""
    wa = ga * weight[None]
    return jnp.stack([jnp.stack([jnp.sum(wa[k] * gb[l], -1) for l in range(3)], -1)
                      for k in range(3)], -2)


def gauss_newton_band(lin: Linearization, sigma) -> Band:
    """``J^T diag(sigma) J`` as a :class:`Band` over the interior points (no scatter-adds)."""
    nstep = lin.segments.c.shape[0] + 1
    diag = jnp.zeros((nstep, 3, 3), sigma.dtype)
    sub1 = jnp.zeros((nstep, 3, 3), sigma.dtype)  # block (i, i-1), full numbering
    sub2 = jnp.zeros((nstep, 3, 3), sigma.dtype)  # block (i, i-2)
    border = jnp.zeros((nstep, 3), sigma.dtype)
    corner = jnp.zeros((), sigma.dtype)
    for (name, g), sg in zip(_groups(lin), split(lin, sigma), strict=True):
        rows = g.c.shape[0]
        offs = _OFFSETS[name]

        def place(block, off):
            return _pad_rows(block, off, nstep - rows - off)

        for u, ou in enumerate(offs):
            diag = diag + place(_outer_sum(g.jac[u], g.jac[u], sg), ou)
            border = border + place(jnp.sum(g.jac[u] * (sg * g.jac_tf)[None], -1).T, ou)
            for v, ov in enumerate(offs):
                if ou - ov == 1:
                    sub1 = sub1 + place(_outer_sum(g.jac[u], g.jac[v], sg), ou)
                elif ou - ov == 2:
                    sub2 = sub2 + place(_outer_sum(g.jac[u], g.jac[v], sg), ou)
        corner = corner + jnp.sum(sg * g.jac_tf ** 2)
    # Interior points 1..nstep-2; couplings to the fixed end points are dropped.
    return Band(diag[1:-1], sub1[1:-1].at[0].set(0.0), sub2[1:-1].at[:2].set(0.0),
                border[1:-1], corner)


def difference_curvature(band: Band, lam, lin: Linearization, x, problem: Problem,
                         config: Config, lay: Layout) -> Band:
    """Adds the convex curvature of the speed, acceleration and ghost rows, weighted by their
    multipliers (``2 lambda / scale^2`` times the difference stencil, times the identity in
    the free axes). The concave curvature of the obstacle and prism rows is left out."""
    n = config.nstep
    ls, ln, lt = split(lin, lam)
    tf = x[-1]
    dt = tf / (n - 1)
    lim = problem.limits
    axes = jnp.array([1.0, 1.0, 0.0 if config.horizontal_only else 1.0], x.dtype)
    eye = jnp.diag(axes)
    wv = 2.0 * ls[:, lay.seg_speed] / (lim.v_max * dt) ** 2  # (n-1,)
    wa = 2.0 * lt[:, 0] / (lim.a_max * dt * dt) ** 2  # (n-2,)
    wg = 2.0 * (ln[:, lay.node_ghost_start] * jnp.where(
        jnp.arange(n - 2) == 0, problem.leg.fix_v_start, False) + ln[:, lay.node_ghost_end] * jnp.where(
        jnp.arange(n - 2) == n - 3, problem.leg.fix_v_end, False)) / (lim.a_max * dt * dt) ** 2
    # Full numbering 0..n-1, then interior.
    dg = _pad_rows(wv, 0, 1) + _pad_rows(wv, 1, 0)
    dg = dg + _pad_rows(wa, 0, 2) + 4.0 * _pad_rows(wa, 1, 1) + _pad_rows(wa, 2, 0)
    dg = dg + _pad_rows(wg, 1, 1)
    s1 = -_pad_rows(wv, 1, 0) - 2.0 * _pad_rows(wa, 1, 1) - 2.0 * _pad_rows(wa, 2, 0)
    s2 = _pad_rows(wa, 2, 0)
    s1 = s1[1:-1].at[0].set(0.0)
    s2 = s2[1:-1].at[:2].set(0.0)
    return band._replace(diag=band.diag + dg[1:-1, None, None] * eye,
                         sub1=band.sub1 + s1[:, None, None] * eye,
                         sub2=band.sub2 + s2[:, None, None] * eye)


def cost_hessian_band(band: Band, x, problem: Problem, config: Config) -> Band:
    """Adds the Gauss-Newton Hessian of Eq. (5): ``2 b / nstep u u^T`` per interior point (u the
    horizontal normal of the leg; the horizontal identity for a vertical leg) and ``2 a`` in tf."""
    leg = problem.leg
    d = leg.start[:2] - leg.end[:2]
    length2 = jnp.sum(d * d)
    vertical = length2 < 1e-18
    u = jnp.stack([-d[1], d[0], 0.0 * d[0]]) / jnp.sqrt(jnp.where(vertical, 1.0, length2))
    block = jnp.where(vertical, jnp.diag(jnp.array([1.0, 1.0, 0.0], x.dtype)),
                      u[:, None] * u[None, :])
    scale = 2.0 * problem.weights.b / config.nstep
    return band._replace(diag=band.diag + scale * block[None],
                         corner=band.corner + 2.0 * problem.weights.a)


def horizontal_z(problem: Problem, config: Config):
    """The fixed heights of horizontal-only mode at the interior points, ``(nstep - 2,)``."""
    return scheduled_z(problem.leg, config.nstep)[1:-1]
