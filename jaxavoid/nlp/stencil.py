"""The NLP's constraints grouped by kind and stencil, with hand-derived Jacobians.

Every constraint of the collocation NLP depends on one, two or three consecutive points and on
tf. Constraints of one *kind* share a stencil: row ``r`` of a kind touches the points
``offsets + r`` (numbered ``0 .. nstep-1``, the end points fixed). Kinds (see :func:`kinds`):

* ``prism``: with ``config.between_nodes`` the segment-box separation on every segment
  ``(r, r+1)``, else the paper's point constraint at every interior point, on the candidate
  prisms of the row (:mod:`jaxavoid.nlp.broadphase`); smoothed with a length s, or exact;
* ``obstacle``: closest approach of each segment to the obstacle's chord (between nodes) or the
  point distance; ``uav`` (only with ``problem.paths``): the same for the other UAVs' plans,
  the chord's bow taken from their nodes inside the step; ``uav_end``: tf after the last time
  another UAV is within its separation of the end point, where the UAV then hovers (tf only,
  seconds); ``speed`` (segments), ``accel``
  (triplets ``r, r+1, r+2``), ``height`` (interior points, 3D only), the ghost-node rows
  ``ghost_start`` / ``ghost_end`` of the boundary velocities (points 1 / nstep-2; inactive
  unless the velocity is fixed) and ``duration`` (tf only).

A row quantity of a kind is an ``(m, R)`` array (m constraints per row, R rows, rows minor). A
*row vector* (constraint values, slacks, multipliers) is a dict ``kind -> (m, R)``; a
*linearization* (:func:`linearize`) a dict ``kind -> Group``. Inactive entries (padding,
masked prisms or obstacles, inactive ghost rows) are the constant
:data:`~jaxavoid.nlp.model.INACTIVE` with zero derivative, so every kind keeps a fixed shape.
Values equal those of :mod:`jaxavoid.nlp.model`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..problem import Config, Problem
from . import broadphase, model, rows
from .model import INACTIVE, unpack


class Kind(NamedTuple):
    """Static shape of one constraint kind: stencil offsets of row 0, rows R, size m, and
    whether it is a geometric (prism or obstacle) kind."""

    offsets: tuple[int, ...]
    rows: int
    size: int
    geometric: bool


class Group(NamedTuple):
    """Values and Jacobian of one kind.

    Attributes:
      c: ``(m, R)`` values (feasible when >= 0).
      jac: per stencil point the ``(3, m, R)`` derivatives by component (zero for the fixed
        end points and, in horizontal-only mode, for z).
      jac_tf: ``(m, R)`` derivatives with respect to tf.
    """

    c: jnp.ndarray
    jac: tuple[jnp.ndarray, ...]
    jac_tf: jnp.ndarray


def kinds(config: Config, num_prisms: int, num_obstacles: int,
          num_paths: int = 0) -> dict[str, Kind]:
    """The constraint kinds of a problem with ``num_prisms`` prism slots, K obstacles and
    ``num_paths`` other UAVs (a ``uav`` kind, shaped as the obstacle kind, when above 0)."""
    n = config.nstep
    kc = broadphase.num_candidates(config, num_prisms)
    out = {}
    if config.between_nodes:
        out["prism"] = Kind((0, 1), n - 1, kc, True)
        out["obstacle"] = Kind((0, 1), n - 1, num_obstacles, True)
    else:
        out["prism"] = Kind((1,), n - 2, kc, True)
        out["obstacle"] = Kind((1,), n - 2, num_obstacles, True)
    if num_paths > 0:
        out["uav"] = out["obstacle"]._replace(size=num_paths)
        out["uav_end"] = Kind((), 1, num_paths, True)
    out["speed"] = Kind((0, 1), n - 1, 1, False)
    out["accel"] = Kind((0, 1, 2), n - 2, 1, False)
    if not config.horizontal_only:
        out["height"] = Kind((1,), n - 2, 2, False)
    out["ghost_start"] = Kind((1,), 1, 1, False)
    out["ghost_end"] = Kind((n - 2,), 1, 1, False)
    out["duration"] = Kind((), 1, 1, False)
    return out


def problem_kinds(problem: Problem, config: Config) -> dict[str, Kind]:
    """:func:`kinds` of ``problem``'s shapes."""
    paths = 0 if problem.paths is None else problem.paths.nodes.shape[0]
    return kinds(config, problem.room.centers.shape[0], problem.obstacles.coeffs.shape[0], paths)


def count(spec: dict[str, Kind]) -> int:
    """Total number of constraints of the kinds ``spec`` (as from :func:`kinds`)."""
    return sum(k.size * k.rows for k in spec.values())


# ----------------------------------------------------------------------------- linearize


def _difference_rows(
    positions: jnp.ndarray, tf: jnp.ndarray, problem: Problem, config: Config
) -> dict[str, tuple[jnp.ndarray, tuple[tuple[jnp.ndarray, ...], ...], jnp.ndarray]]:
    """Speed, acceleration and ghost rows: ``{kind: (c, point derivatives per stencil point
    (tuples of three (1, R)), d/dtf)}``."""
    n = config.nstep
    leg, lim = problem.leg, problem.limits
    dt = tf / (n - 1)
    d = (positions[1:] - positions[:-1]).T  # (3, n-1)
    vs = (lim.v_max * dt) ** 2
    d2 = jnp.sum(d * d, 0)
    out = {"speed": (1.0 - d2 / vs, (tuple(2.0 * d / vs), tuple(-2.0 * d / vs)),
                     2.0 * d2 / (vs * dt) / (n - 1))}
    sa = (lim.a_max * dt * dt) ** 2
    dd = (positions[2:] - 2.0 * positions[1:-1] + positions[:-2]).T
    dd2 = jnp.sum(dd * dd, 0)
    g = -2.0 * dd / sa
    out["accel"] = (1.0 - dd2 / sa, (tuple(g), tuple(-2.0 * g), tuple(g)),
                    4.0 * dd2 / (sa * dt) / (n - 1))
    g0 = d[:, 0] - leg.v_start * dt
    g1 = -d[:, -1] + leg.v_end * dt
    for name, gv, v, fixed in (("ghost_start", g0, leg.v_start, leg.fix_v_start),
                               ("ghost_end", g1, -leg.v_end, leg.fix_v_end)):
        value = 1.0 - jnp.sum(gv * gv) / sa
        slope = (2.0 * jnp.dot(gv, v) / sa + 4.0 * jnp.sum(gv * gv) / (sa * dt)) / (n - 1)
        grad = -2.0 * gv / sa
        out[name] = (jnp.where(fixed, value, INACTIVE)[None],
                     (tuple(jnp.where(fixed, grad[k], 0.0)[None] for k in range(3)),),
                     jnp.where(fixed, slope, 0.0)[None])
    return out


def _group(value: jnp.ndarray, jac: tuple[tuple[jnp.ndarray, ...], ...],
           jac_tf: float | jnp.ndarray, kind: Kind, config: Config) -> Group:
    """A :class:`Group` with ``(m, R)`` arrays; derivatives of fixed points and, in
    horizontal-only mode, of z are zeroed."""
    shape = jnp.shape(value) if jnp.ndim(value) == 2 else (kind.size, kind.rows)
    n = config.nstep
    value = jnp.broadcast_to(value, shape)
    jac_tf = jnp.broadcast_to(jac_tf, shape)
    out = []
    for u, off in enumerate(kind.offsets):
        points = off + jnp.arange(kind.rows)
        free = ((points != 0) & (points != n - 1)).astype(value.dtype)
        comps = [jnp.broadcast_to(jac[u][k], shape) * free for k in range(3)]
        if config.horizontal_only:
            comps[2] = jnp.zeros(shape, value.dtype)
        out.append(jnp.stack(comps))
    return Group(value, tuple(out), jac_tf)


def linearize(x: jnp.ndarray, problem: Problem, config: Config,
              smoothing: float | jnp.ndarray | None,
              candidates: jnp.ndarray | None = None) -> dict[str, Group]:
    """Values and stencil Jacobians of every constraint at decision vector ``x``
    ``(3 (nstep - 2) + 1,)``.

    Args:
      smoothing: smoothing length of the prism constraints, metres (> 0), or None for the
        exact constraints (hard max over separating axes, exact absolute values).
      candidates: ``(m, R)`` int prism indices per prism row (see
        :mod:`jaxavoid.nlp.broadphase`), or None for every prism.

    Returns:
      ``{kind: Group}`` (see :func:`kinds`).
    """
    n = config.nstep
    spec = problem_kinds(problem, config)
    positions, tf = unpack(x, problem, config)
    dtype = positions.dtype
    t = jnp.linspace(0.0, 1.0, n, dtype=dtype) * tf
    frac = jnp.arange(n, dtype=dtype) / (n - 1)
    room, obs, leg = problem.room, problem.obstacles, problem.leg
    comp = tuple(positions[:, a] for a in range(3))
    a_pts = tuple(v[:-1] for v in comp)
    b_pts = tuple(v[1:] for v in comp)
    inner = tuple(v[1:-1] for v in comp)
    groups = {}
    prism, obstacle = spec["prism"], spec["obstacle"]
    centers, inflated, mask = rows.gather_prisms(room, candidates, prism.rows)
    if config.between_nodes:
        pm, pga, pgb = rows.segment_prism(a_pts, b_pts, centers, inflated, mask, smoothing)
        groups["prism"] = _group(pm, (pga, pgb), 0.0, prism, config)
        om, oga, ogb, ogta, ogtb = rows.segment_obstacle(a_pts, b_pts, t, obs)
        ot = ogta * frac[None, :-1] + ogtb * frac[None, 1:]
        groups["obstacle"] = _group(om, (oga, ogb), ot, obstacle, config)
        if problem.paths is not None:
            um, uga, ugb, ugta, ugtb = rows.segment_path(a_pts, b_pts, t, problem.paths)
            ut = ugta * frac[None, :-1] + ugtb * frac[None, 1:]
            groups["uav"] = _group(um, (uga, ugb), ut, spec["uav"], config)
    else:
        if config.prism_form == "closest" and candidates is None:
            raise ValueError("prism_form='closest' needs candidates (one prism per point)")
        pm, pg = rows.point_prism(inner, centers, inflated, mask, smoothing,
                                  config.horizontal_only)
        groups["prism"] = _group(pm, (pg,), 0.0, prism, config)
        om, og, ogt = rows.point_obstacle(inner, t[1:-1], obs)
        groups["obstacle"] = _group(om, (og,), ogt * frac[None, 1:-1], obstacle, config)
        if problem.paths is not None:
            um, ug, ugt = rows.point_path(inner, t[1:-1], problem.paths)
            groups["uav"] = _group(um, (ug,), ugt * frac[None, 1:-1], spec["uav"], config)
    if problem.paths is not None:
        hover = model.end_hover_margin(leg.end, tf, problem.paths)
        on = problem.paths.mask & (model.end_clear_time(leg.end, problem.paths) > model.NEVER)
        slope = jnp.where(on, 1.0, 0.0).astype(hover.dtype)
        groups["uav_end"] = _group(hover[:, None], (), slope[:, None], spec["uav_end"], config)
    for name, (value, jac, jac_tf) in _difference_rows(positions, tf, problem, config).items():
        groups[name] = _group(value, jac, jac_tf, spec[name], config)
    if "height" in spec:
        z = inner[2][None]
        zero, one = jnp.zeros((2, n - 2), dtype), jnp.ones((1, n - 2), dtype)
        groups["height"] = _group(jnp.concatenate([z, room.h_max - z]),
                                  ((zero, zero, jnp.concatenate([one, -one])),), 0.0,
                                  spec["height"], config)
    duration = jnp.reshape(tf - 1e-3 * leg.tf_sched, (1, 1))
    groups["duration"] = _group(duration, (), 1.0, spec["duration"], config)
    return groups


def values(x: jnp.ndarray, problem: Problem, config: Config,
           smoothing: float | jnp.ndarray | None,
           candidates: jnp.ndarray | None = None) -> dict[str, jnp.ndarray]:
    """Constraint values ``{kind: (m, R)}`` (under ``jit`` no derivative is computed: they are
    dead code); arguments as in :func:`linearize`."""
    return {name: g.c for name, g in linearize(x, problem, config, smoothing,
                                               candidates).items()}


def flatten(tree: dict[str, jnp.ndarray]) -> jnp.ndarray:
    """A row vector ``{kind: (m, R)}`` as one flat array ``(M,)``, M the number of constraints
    (kinds in sorted order, the order of a dict's pytree leaves; each row-major ``(m, R)``)."""
    return jnp.concatenate([jnp.reshape(tree[k], (-1,)) for k in sorted(tree)])


def unflatten(flat: jnp.ndarray, spec: dict[str, Kind]) -> dict[str, jnp.ndarray]:
    """The inverse of :func:`flatten`: the row vector ``{kind: (m, R)}`` of the kinds ``spec``
    (as from :func:`kinds`) from a flat array ``(M,)``, by static slices and reshapes."""
    out, start = {}, 0
    for name in sorted(spec):
        size = spec[name].size * spec[name].rows
        out[name] = jnp.reshape(flat[start : start + size], (spec[name].size, spec[name].rows))
        start += size
    return out


# ----------------------------------------------------------------------------- products


def _point_steps(dx: jnp.ndarray, nstep: int) -> jnp.ndarray:
    """Decision step to per-point components ``(3, nstep)`` with zeros at the fixed ends."""
    return jnp.pad(dx[:-1].reshape(nstep - 2, 3).T, ((0, 0), (1, 1)))


def jvp(lin: dict[str, Group], dx: jnp.ndarray, problem: Problem,
        config: Config) -> dict[str, jnp.ndarray]:
    """``J dx`` for a decision step ``dx (3 (nstep - 2) + 1,)``, as a row vector
    ``{kind: (m, R)}``."""
    spec = problem_kinds(problem, config)
    dp = _point_steps(dx, config.nstep)
    out = {}
    for name, g in lin.items():
        kind = spec[name]
        acc = g.jac_tf * dx[-1]
        for u, off in enumerate(kind.offsets):
            acc = acc + jnp.sum(g.jac[u] * dp[:, None, off : off + kind.rows], axis=0)
        out[name] = acc
    return out


def vjp(lin: dict[str, Group], w: dict[str, jnp.ndarray], problem: Problem,
        config: Config) -> jnp.ndarray:
    """``J^T w`` for a row vector ``w``: ``(3 (nstep - 2) + 1,)``; sums by shifted slices."""
    n = config.nstep
    spec = problem_kinds(problem, config)
    grad = jnp.zeros((3, n), w["speed"].dtype)
    dtf = jnp.zeros((), w["speed"].dtype)
    for name, g in lin.items():
        kind, wk = spec[name], w[name]
        for u, off in enumerate(kind.offsets):
            part = jnp.sum(g.jac[u] * wk[None], axis=1)  # (3, R)
            grad = grad + jnp.pad(part, ((0, 0), (off, n - kind.rows - off)))
        dtf = dtf + jnp.sum(g.jac_tf * wk)
    pts = grad.T[1:-1]
    return jnp.concatenate([pts.reshape(-1), dtf[None]])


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


def gauss_newton_band(lin: dict[str, Group], sigma: dict[str, jnp.ndarray], problem: Problem,
                      config: Config) -> Band:
    """``J^T diag(sigma) J`` as a :class:`Band` over the interior points (shifted slices, no
    scatter-adds; sums over each kind's m constraints run over the major axis)."""
    n = config.nstep
    spec = problem_kinds(problem, config)
    dtype = sigma["speed"].dtype
    diag = jnp.zeros((n, 3, 3), dtype)
    sub1 = jnp.zeros((n, 3, 3), dtype)  # block (i, i-1), full numbering
    sub2 = jnp.zeros((n, 3, 3), dtype)  # block (i, i-2)
    border = jnp.zeros((n, 3), dtype)
    corner = jnp.zeros((), dtype)
    for name, g in lin.items():
        kind, sg = spec[name], sigma[name]

        def place(block, off, kind=kind):
            return jnp.pad(block, ((off, n - kind.rows - off),) + ((0, 0),) * (block.ndim - 1))

        for u, ou in enumerate(kind.offsets):
            wu = sg[None] * g.jac[u]  # (3, m, R)
            border = border + place(jnp.sum(wu * g.jac_tf[None], axis=1).T, ou)
            for v, ov in enumerate(kind.offsets):
                if ou - ov not in (0, 1, 2):
                    continue
                outer = jnp.sum(wu[:, None] * g.jac[v][None], axis=2)  # (3, 3, R)
                block = place(jnp.transpose(outer, (2, 0, 1)), ou)
                if ou == ov:
                    diag = diag + block
                elif ou - ov == 1:
                    sub1 = sub1 + block
                else:
                    sub2 = sub2 + block
        corner = corner + jnp.sum(sg * g.jac_tf ** 2)
    # Interior points 1..nstep-2; couplings to the fixed end points are dropped.
    return Band(diag[1:-1], sub1[1:-1].at[0].set(0.0), sub2[1:-1].at[:2].set(0.0),
                border[1:-1], corner)


def _pad(v: jnp.ndarray, before: int, after: int) -> jnp.ndarray:
    return jnp.pad(v, (before, after))


def _add_stencil(band: Band, dg: jnp.ndarray, s1: jnp.ndarray, s2: jnp.ndarray,
                 config: Config, dtype: jnp.dtype) -> Band:
    """Adds node weights over all ``nstep`` points (``dg`` on the diagonal, ``s1`` and ``s2``
    coupling a point with the one and two before it) times the identity in the free axes; the
    fixed end points drop out."""
    axes = jnp.array([1.0, 1.0, 0.0 if config.horizontal_only else 1.0], dtype)
    eye = jnp.diag(axes)
    s1 = s1[1:-1].at[0].set(0.0)
    s2 = s2[1:-1].at[:2].set(0.0)
    return band._replace(diag=band.diag + dg[1:-1, None, None] * eye,
                         sub1=band.sub1 + s1[:, None, None] * eye,
                         sub2=band.sub2 + s2[:, None, None] * eye)


def _triplets(w: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """``(diag, sub1, sub2)`` node weights of ``sum_i w_i |P[i+1] - 2 P[i] + P[i-1]|^2 / 2``'s
    Hessian, ``w (nstep - 2,)`` one weight per triplet."""
    return (_pad(w, 0, 2) + 4.0 * _pad(w, 1, 1) + _pad(w, 2, 0),
            -2.0 * _pad(w, 1, 1) - 2.0 * _pad(w, 2, 0), _pad(w, 2, 0))


def difference_curvature(band: Band, lam: dict[str, jnp.ndarray], x: jnp.ndarray,
                         problem: Problem, config: Config) -> Band:
    """Adds the convex curvature of the speed, acceleration and ghost rows, weighted by their
    multipliers ``lam`` (a row vector; ``2 lambda / scale^2`` times the difference stencil,
    times the identity in the free axes), at decision vector ``x``. The concave curvature of
    the obstacle and prism rows is left out."""
    n = config.nstep
    dt = x[-1] / (n - 1)
    lim = problem.limits
    wv = 2.0 * lam["speed"][0] / (lim.v_max * dt) ** 2  # (n-1,): segments
    scale = 2.0 / (lim.a_max * dt * dt) ** 2
    wg = jnp.zeros(n, x.dtype).at[1].add(scale * lam["ghost_start"][0, 0] * problem.leg.fix_v_start)
    wg = wg.at[n - 2].add(scale * lam["ghost_end"][0, 0] * problem.leg.fix_v_end)
    dg, s1, s2 = _triplets(scale * lam["accel"][0])  # (n-2,): triplets
    return _add_stencil(band, dg + _pad(wv, 0, 1) + _pad(wv, 1, 0) + wg, s1 - _pad(wv, 1, 0),
                        s2, config, x.dtype)


def cost_hessian_band(band: Band, x: jnp.ndarray, problem: Problem, config: Config) -> Band:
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
    band = band._replace(diag=band.diag + scale * block[None],
                         corner=band.corner + 2.0 * problem.weights.a)
    if config.smoothness > 0.0:
        band = smoothness_hessian_band(band, x, config)
    return band


def smoothness_hessian_band(band: Band, x: jnp.ndarray, config: Config) -> Band:
    """Adds the (constant) Hessian of :func:`jaxavoid.nlp.model.smoothness_cost`: the second
    difference stencil ``D^T D`` scaled by ``2 c / nstep``, in the free axes, over the interior
    points (the triplets' fixed end points drop out)."""
    n = config.nstep
    w = jnp.full((n - 2,), 2.0 * config.smoothness / n, x.dtype)  # one weight per triplet
    return _add_stencil(band, *_triplets(w), config, x.dtype)


def rows_map(fn: Callable[..., jnp.ndarray],
             *trees: dict[str, jnp.ndarray]) -> dict[str, jnp.ndarray]:
    """``fn`` applied kind by kind to row vectors."""
    return jax.tree_util.tree_map(fn, *trees)
