"""The NLP's constraints grouped by stencil, with structured Jacobians and Newton matrices.

Every constraint of the collocation NLP depends on a few consecutive points and on tf:

* segment group, one row block per segment ``i`` (points ``i, i+1``): prisms and obstacles
  (on the segment with ``config.between_nodes``, else the paper's point constraints at ``i+1``),
  the height band at point ``i+1``, the speed limit, the two ghost-node acceleration rows (active
  on the first / last segment only when the boundary velocity is set) and the duration bound
  (first segment only);
* triplet group, one row per interior point ``i`` (points ``i-1, i, i+1``): the acceleration
  limit.

Jacobians are ``(rows, m, width, 3)`` blocks plus a tf column, so ``J dx``, ``J^T w`` and
``J^T Sigma J`` cost O(nstep) and the Newton matrix is assembled block-banded with a tf border.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..problem import Config, Problem
from . import model as nlp


class Layout(NamedTuple):
    """Column positions inside the segment group (static Python ints)."""

    m_seg: int
    speed: int
    ghost_start: int
    ghost_end: int


def _segment_fn(problem: Problem, config: Config, smoothing):
    nstep = config.nstep
    leg, lim = problem.leg, problem.limits

    def fn(pa, pb, ta, tb, index):
        first = index == 0
        last = index == nstep - 2
        dt = tb - ta
        inactive = jnp.asarray(nlp.INACTIVE, pa.dtype)
        if config.between_nodes:
            geometry = nlp.segment_margins(pa, pb, ta, tb, problem, config, smoothing)
            height = nlp.height_margin(pb[None], problem.room, config.horizontal_only)[0]
            local = jnp.concatenate([geometry, jnp.where(last, inactive, height)])
        else:
            local = jnp.where(last, inactive, nlp.node_margins(pb, tb, problem, config, smoothing))
        d = pb - pa
        speed = 1.0 - jnp.sum(d * d) / (lim.v_max * dt) ** 2
        scale = (lim.a_max * dt * dt) ** 2
        g0 = d - leg.v_start * dt
        g1 = -d + leg.v_end * dt
        ghost_start = jnp.where(first & leg.fix_v_start, 1.0 - jnp.sum(g0 * g0) / scale, inactive)
        ghost_end = jnp.where(last & leg.fix_v_end, 1.0 - jnp.sum(g1 * g1) / scale, inactive)
        duration = jnp.where(first, dt * (nstep - 1) - 1e-3 * leg.tf_sched, inactive)
        return jnp.concatenate(
            [local, jnp.stack([speed, ghost_start, ghost_end, duration])]
        )

    return fn


def _triplet_fn(problem: Problem):
    a_max = problem.limits.a_max

    def fn(pa, pb, pc, ta, tb, tc):
        dt = tb - ta
        dd = pc - 2.0 * pb + pa
        return jnp.reshape(1.0 - jnp.sum(dd * dd) / (a_max * dt * dt) ** 2, (1,))

    return fn


def layout(problem: Problem, config: Config) -> Layout:
    """Static column positions of the segment group."""
    p = problem.room.centers.shape[0]
    k = problem.obstacles.coeffs.shape[0]
    if config.between_nodes:
        m_local = p + k + 2
    else:
        m_local = (p if config.prism_form == "all" else 1) + 2 + k
    return Layout(m_seg=m_local + 4, speed=m_local, ghost_start=m_local + 1, ghost_end=m_local + 2)


def _points(x, problem, config):
    positions, tf = nlp.unpack(x, problem, config)
    return positions, nlp.times(tf, config.nstep)


def constraint_values(x, problem: Problem, config: Config, smoothing):
    """All constraints, ``(m,)``: the segment group row-major, then the triplet group."""
    positions, t = _points(x, problem, config)
    seg = jax.vmap(_segment_fn(problem, config, smoothing))(
        positions[:-1], positions[1:], t[:-1], t[1:], jnp.arange(config.nstep - 1)
    )
    trip = jax.vmap(_triplet_fn(problem))(
        positions[:-2], positions[1:-1], positions[2:], t[:-2], t[1:-1], t[2:]
    )
    return jnp.concatenate([seg.reshape(-1), trip.reshape(-1)])


class Linearization(NamedTuple):
    """Constraint values and structured Jacobians at one iterate."""

    c: jnp.ndarray  # (m,)
    seg_j: jnp.ndarray  # (nstep-1, m_seg, 2, 3), zero on the fixed end points
    seg_t: jnp.ndarray  # (nstep-1, m_seg) derivative wrt tf
    trip_j: jnp.ndarray  # (nstep-2, 1, 3, 3)
    trip_t: jnp.ndarray  # (nstep-2, 1)


def linearize(x, problem: Problem, config: Config, smoothing) -> Linearization:
    """Values and stencil Jacobians of every constraint at decision vector ``x``."""
    nstep = config.nstep
    positions, t = _points(x, problem, config)
    frac = jnp.arange(nstep, dtype=x.dtype) / (nstep - 1)
    seg_fn = _segment_fn(problem, config, smoothing)
    seg_args = (positions[:-1], positions[1:], t[:-1], t[1:], jnp.arange(nstep - 1))
    seg = jax.vmap(seg_fn)(*seg_args)
    ja, jb, jta, jtb = jax.vmap(jax.jacfwd(seg_fn, argnums=(0, 1, 2, 3)))(*seg_args)
    seg_t = jta * frac[:-1, None] + jtb * frac[1:, None]
    seg_j = jnp.stack([ja.at[0].set(0.0), jb.at[-1].set(0.0)], axis=2)
    trip_fn = _triplet_fn(problem)
    trip_args = (positions[:-2], positions[1:-1], positions[2:], t[:-2], t[1:-1], t[2:])
    trip = jax.vmap(trip_fn)(*trip_args)
    pa, pb, pc, tta, ttb, ttc = jax.vmap(jax.jacfwd(trip_fn, argnums=(0, 1, 2, 3, 4, 5)))(
        *trip_args
    )
    trip_t = tta * frac[:-2, None] + ttb * frac[1:-1, None] + ttc * frac[2:, None]
    trip_j = jnp.stack([pa.at[0].set(0.0), pb, pc.at[-1].set(0.0)], axis=2)
    if config.horizontal_only:
        seg_j = seg_j.at[..., 2].set(0.0)
        trip_j = trip_j.at[..., 2].set(0.0)
    c = jnp.concatenate([seg.reshape(-1), trip.reshape(-1)])
    return Linearization(c, seg_j, seg_t, trip_j, trip_t)


def _split(lin: Linearization, w):
    nseg, m_seg = lin.seg_t.shape
    return w[: nseg * m_seg].reshape(nseg, m_seg), w[nseg * m_seg :].reshape(lin.trip_t.shape)


def _node_deltas(dx, nstep):
    """Decision step to per-point steps ``(nstep, 3)`` with zeros at the fixed end points."""
    return jnp.pad(dx[:-1].reshape(nstep - 2, 3), ((1, 1), (0, 0)))


def jvp(lin: Linearization, dx):
    """``J dx``, ``(m,)``."""
    nstep = lin.seg_t.shape[0] + 1
    dp = _node_deltas(dx, nstep)
    seg = (
        jnp.einsum("rmk,rk->rm", lin.seg_j[:, :, 0], dp[:-1])
        + jnp.einsum("rmk,rk->rm", lin.seg_j[:, :, 1], dp[1:])
        + lin.seg_t * dx[-1]
    )
    trip = (
        jnp.einsum("rmk,rk->rm", lin.trip_j[:, :, 0], dp[:-2])
        + jnp.einsum("rmk,rk->rm", lin.trip_j[:, :, 1], dp[1:-1])
        + jnp.einsum("rmk,rk->rm", lin.trip_j[:, :, 2], dp[2:])
        + lin.trip_t * dx[-1]
    )
    return jnp.concatenate([seg.reshape(-1), trip.reshape(-1)])


def vjp(lin: Linearization, w):
    """``J^T w``, ``(nvar,)``."""
    nstep = lin.seg_t.shape[0] + 1
    ws, wt = _split(lin, w)
    g = jnp.zeros((nstep, 3), w.dtype)
    g = g.at[:-1].add(jnp.einsum("rmk,rm->rk", lin.seg_j[:, :, 0], ws))
    g = g.at[1:].add(jnp.einsum("rmk,rm->rk", lin.seg_j[:, :, 1], ws))
    for u in range(3):
        g = g.at[u : nstep - 2 + u].add(jnp.einsum("rmk,rm->rk", lin.trip_j[:, :, u], wt))
    dtf = jnp.sum(lin.seg_t * ws) + jnp.sum(lin.trip_t * wt)
    return jnp.concatenate([g[1:-1].reshape(-1), dtf[None]])


def _add_band(blocks, tcol, jac, jt, weight):
    """Adds ``J^T W J`` of one stencil group to the point blocks and the tf column."""
    width = jac.shape[2]
    nrows = jac.shape[0]
    idx = jnp.arange(nrows)
    for u in range(width):
        wu = jac[:, :, u] * weight[..., None]
        tcol = tcol.at[idx + u].add(jnp.einsum("rmk,rm->rk", wu, jt))
        for v in range(width):
            blk = jnp.einsum("rmk,rml->rkl", wu, jac[:, :, v])
            blocks = blocks.at[idx + u, idx + v].add(blk)
    return blocks, tcol


def newton_matrix(lin: Linearization, sigma, lam, x, problem, config, cost_nodes, cost_tf, reg):
    """Gauss-Newton Newton matrix ``(nvar, nvar)``.

    Cost Hessian + the multiplier-weighted convex curvature of the speed and acceleration rows
    (``2 lambda / scale^2 D^T D``) + ``J^T Sigma J`` + ``reg I``. The concave obstacle curvature
    and the curvature in tf are left out, so the matrix is positive definite.
    """
    nstep = config.nstep
    lay = layout(problem, config)
    ss, st = _split(lin, sigma)
    ls, lt = _split(lin, lam)
    _, tf = nlp.unpack(x, problem, config)
    dt = tf / (nstep - 1)
    dtype = x.dtype
    blocks = jnp.zeros((nstep, nstep, 3, 3), dtype)
    tcol = jnp.zeros((nstep, 3), dtype)
    blocks, tcol = _add_band(blocks, tcol, lin.seg_j, lin.seg_t, ss)
    blocks, tcol = _add_band(blocks, tcol, lin.trip_j, lin.trip_t, st)
    tt = jnp.sum(ss * lin.seg_t**2) + jnp.sum(st * lin.trip_t**2) + cost_tf
    # Convex curvature of the difference constraints, as scalar stencils times the identity.
    axes = jnp.diag(jnp.array([1.0, 1.0, 0.0 if config.horizontal_only else 1.0], dtype))
    wv = 2.0 * ls[:, lay.speed] / (problem.limits.v_max * dt) ** 2
    idx2 = jnp.arange(nstep - 1)
    ghost = jnp.where((idx2 == 0) & problem.leg.fix_v_start, ls[:, lay.ghost_start], 0.0)
    ghost = ghost + jnp.where((idx2 == nstep - 2) & problem.leg.fix_v_end, ls[:, lay.ghost_end], 0.0)
    wg = 2.0 * ghost / (problem.limits.a_max * dt**2) ** 2
    w2 = wv + wg
    wa = 2.0 * lt[:, 0] / (problem.limits.a_max * dt**2) ** 2
    stencil2 = jnp.array([[1.0, -1.0], [-1.0, 1.0]], dtype)
    for u in range(2):
        for v in range(2):
            blocks = blocks.at[idx2 + u, idx2 + v].add((w2 * stencil2[u, v])[:, None, None] * axes)
    idx3 = jnp.arange(nstep - 2)
    coef = jnp.array([1.0, -2.0, 1.0], dtype)
    for u in range(3):
        for v in range(3):
            blocks = blocks.at[idx3 + u, idx3 + v].add((wa * coef[u] * coef[v])[:, None, None] * axes)
    blocks = blocks.at[jnp.arange(1, nstep - 1), jnp.arange(1, nstep - 1)].add(cost_nodes)
    inner = blocks[1:-1, 1:-1]
    n3 = 3 * (nstep - 2)
    k = inner.transpose(0, 2, 1, 3).reshape(n3, n3)
    cross = tcol[1:-1].reshape(-1)
    k = jnp.concatenate([k, cross[:, None]], axis=1)
    k = jnp.concatenate([k, jnp.concatenate([cross, tt[None]])[None]], axis=0)
    fixed = jnp.zeros(n3 + 1, dtype)
    if config.horizontal_only:
        fixed = fixed.at[2:-1:3].set(1.0)
    return k + jnp.diag(fixed + reg)
