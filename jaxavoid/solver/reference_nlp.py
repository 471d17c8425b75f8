"""The reference NLP as a CasADi graph: parameter layout, variables, cost and constraint rows.

:func:`build_nlp` builds the symbolic NLP described in :mod:`jaxavoid.solver.reference` for one
static shape (``Config.nstep``, ``horizontal_only``, ``prism_form``, ``between_nodes`` and the
padded counts P, K, D, and U other UAV paths of M nodes), with every problem datum a CasADi
parameter packed by :class:`ParameterLayout`. Everything is float64 and in metres and seconds.
CasADi is imported on first use (:func:`import_casadi`).
"""

from __future__ import annotations

from types import ModuleType
from typing import TYPE_CHECKING, Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from ..errors import InvalidProblemError
from ..nlp.model import NEVER, end_clear_time
from ..problem import Config, Problem

if TYPE_CHECKING:
    import casadi

INSTALL_HINT = (
    "jaxavoid.reference needs CasADi (it ships IPOPT): pip install jaxavoid[reference]"
)
GROUPS = ("speed", "accel", "prism", "height", "obstacle", "duration", "uav")
"""Constraint groups of the NLP, in the order the cross-check reports them."""
_BIG = 1.0e6  # ratio given to masked prisms in the closest-prism minimum
_EPS = 1e-9  # as the safe norms of jaxavoid.nlp
_SKIP_AXIS = -1.0e6  # gap of a separating axis degenerate for the segment, as nlp.model
_AXIS_TOL = 1e-12  # axis L usable iff |L|^2 > _AXIS_TOL (1 + |d|^2), as nlp.segment_prism_margin
_DENOM_TOL = 1e-18  # closest-approach fraction 0 iff |r1 - r0|^2 <= this, as nlp

Symbols = dict[str, list[Any]]
"""Parameter name -> its scalar CasADi entries (row-major flattening of the field)."""


def import_casadi() -> ModuleType:
    """The ``casadi`` module; ImportError naming the ``reference`` extra when it is missing."""
    try:
        import casadi
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(INSTALL_HINT) from e
    return casadi


def _f64(value: Any, shape: tuple, field: str) -> np.ndarray:
    """``value`` as a flat float64 array, after checking it has ``shape`` (named ``field``)."""
    out = np.asarray(value, dtype=np.float64)
    if out.shape != tuple(shape):
        raise InvalidProblemError(
            field, out.shape, f"expected shape {tuple(shape)} "
            "(jaxavoid.reference solves one unbatched problem at a time)"
        )
    return out.reshape(-1)


class ParameterLayout:
    """Layout of the flat parameter vector of P prisms, K obstacles and D coefficients per axis,
    and U other UAVs' paths of M nodes (``problem.paths``; U = M = 0 without paths, which adds
    no entry, so the layout of a single-UAV problem is unchanged).

    ``pack`` turns a problem into the numpy vector; ``unpack`` splits a numpy or CasADi vector
    into named scalar entries.
    """

    def __init__(self, P: int, K: int, D: int, U: int = 0, M: int = 0):
        self.P, self.K, self.D = P, K, D
        self.U, self.M = (U, M) if U > 0 else (0, 0)
        fields = [
            ("start", 3), ("end", 3), ("tf_sched", 1), ("v_start", 3), ("v_end", 3),
            ("fix_v_start", 1), ("fix_v_end", 1), ("v_max", 1), ("a_max", 1), ("a", 1), ("b", 1),
            ("centers", 3 * P), ("halves", 3 * P), ("room_mask", P), ("clearance", 1),
            ("h_max", 1), ("coeffs", 3 * K * D), ("d_safety", K), ("cov", 3 * K * D * D),
            ("inflation", K), ("obs_mask", K), ("path_times", self.U * self.M),
            ("path_nodes", 3 * self.U * self.M), ("separation", self.U), ("path_mask", self.U),
            ("end_clear", self.U),
        ]
        self.slices = {}
        offset = 0
        for name, size in fields:
            self.slices[name] = (offset, size)
            offset += size
        self.size = offset

    def pack(self, problem: Problem) -> np.ndarray:
        """The ``(size,)`` float64 parameter vector of one unbatched ``problem``."""
        P, K, D, U, M = self.P, self.K, self.D, self.U, self.M
        leg, room, obs = problem.leg, problem.room, problem.obstacles
        values = {
            "start": _f64(leg.start, (3,), "leg.start"),
            "end": _f64(leg.end, (3,), "leg.end"),
            "tf_sched": _f64(leg.tf_sched, (), "leg.tf_sched"),
            "v_start": _f64(leg.v_start, (3,), "leg.v_start"),
            "v_end": _f64(leg.v_end, (3,), "leg.v_end"),
            "fix_v_start": _f64(leg.fix_v_start, (), "leg.fix_v_start"),
            "fix_v_end": _f64(leg.fix_v_end, (), "leg.fix_v_end"),
            "v_max": _f64(problem.limits.v_max, (), "limits.v_max"),
            "a_max": _f64(problem.limits.a_max, (), "limits.a_max"),
            "a": _f64(problem.weights.a, (), "weights.a"),
            "b": _f64(problem.weights.b, (), "weights.b"),
            "centers": _f64(room.centers, (P, 3), "room.centers"),
            "halves": _f64(room.halves, (P, 3), "room.halves"),
            "room_mask": _f64(room.mask, (P,), "room.mask"),
            "clearance": _f64(room.clearance, (), "room.clearance"),
            "h_max": _f64(room.h_max, (), "room.h_max"),
            "coeffs": _f64(obs.coeffs, (K, 3, D), "obstacles.coeffs"),
            "d_safety": _f64(obs.d_safety, (K,), "obstacles.d_safety"),
            "cov": _f64(obs.cov, (K, 3, D, D), "obstacles.cov"),
            "inflation": _f64(obs.inflation, (K,), "obstacles.inflation"),
            "obs_mask": _f64(obs.mask, (K,), "obstacles.mask"),
        }
        paths = problem.paths
        if (paths is None) != (U == 0):
            raise InvalidProblemError(
                "problem.paths", "None" if paths is None else "given",
                f"this layout was built for {U} other UAV paths"
            )
        if paths is not None:
            values["path_times"] = _f64(paths.times, (U, M), "paths.times")
            values["path_nodes"] = _f64(paths.nodes, (U, M, 3), "paths.nodes")
            values["separation"] = _f64(paths.separation, (U,), "paths.separation")
            values["path_mask"] = _f64(paths.mask, (U,), "paths.mask")
            clear = np.asarray(end_clear_time(jnp.asarray(leg.end), paths), np.float64)
            values["end_clear"] = np.where(np.asarray(paths.mask), clear, NEVER)
        else:
            values.update({k: np.empty(0) for k in ("path_times", "path_nodes", "separation",
                                                    "path_mask", "end_clear")})
        out = np.empty(self.size)
        for name, (offset, size) in self.slices.items():
            out[offset : offset + size] = values[name]
        return out

    def unpack(self, p: Any) -> Symbols:
        """Name -> list of scalar entries (row-major flattening of each field)."""
        return {
            name: [p[offset + i] for i in range(size)]
            for name, (offset, size) in self.slices.items()
        }


class ReferenceNLP(NamedTuple):
    """The symbolic NLP of one static shape (CasADi ``SX`` expressions, float64).

    Attributes:
      w: ``(nw,)`` decision variables: interior points row-major (x, y only in horizontal-only
        mode), then tf.
      p: ``(params.size,)`` parameters, see :class:`ParameterLayout`.
      f: Eq. (5) objective.
      g: every constraint row: speed, accel, prism, obstacle, uav, uav_end, stacked in that
        order (uav_end: the hover at the end after tf, one row per other UAV).
      g_prism, g_obstacle, g_uav: the prism, obstacle and other-UAV rows, row-major
        ``(rows, P or 1)``, ``(rows, K)`` and ``(rows, U)`` (metres; empty without paths).
      lbg, ubg: ``(len(g),)`` bounds of ``g``.
      sizes: rows per group of ``g``.
      rows: points (node form, ``nstep - 2``) or segments (``nstep - 1``) carrying the prism,
        obstacle and uav rows.
      params: the :class:`ParameterLayout` of ``p``.
      horizontal: horizontal-only mode (Z fixed on the schedule).
      evaluate_fn: ``casadi.Function`` ``(w, p) -> (f, speed, accel, prism, obstacle, uav)``.
    """

    w: casadi.SX
    p: casadi.SX
    f: casadi.SX
    g: casadi.SX
    g_prism: casadi.SX
    g_obstacle: casadi.SX
    g_uav: casadi.SX
    lbg: np.ndarray
    ubg: np.ndarray
    sizes: dict
    rows: int
    params: ParameterLayout
    horizontal: bool
    evaluate_fn: casadi.Function


def num_casadi_variables(config: Config) -> int:
    """Length of ``w``: 2 or 3 coordinates per interior point, plus tf."""
    return (2 if config.horizontal_only else 3) * (config.nstep - 2) + 1


def build_nlp(config: Config, P: int, K: int, D: int, U: int = 0, M: int = 0) -> ReferenceNLP:
    """The symbolic NLP of ``config``'s static shape with P prisms, K obstacles, D coefficients
    and U other UAV paths of M nodes (U = 0: no paths, no uav rows)."""
    ca = import_casadi()
    params = ParameterLayout(P, K, D, U, M)
    n = config.nstep
    m = n - 2
    horizontal = bool(config.horizontal_only)
    w = ca.SX.sym("w", num_casadi_variables(config))
    p = ca.SX.sym("p", params.size)
    q = params.unpack(p)
    s = ca.DM(np.linspace(0.0, 1.0, n)[1:-1].reshape(m, 1))
    z_sched = q["start"][2] + s * (q["end"][2] - q["start"][2])  # (m, 1)
    interior, pos, tf = _positions(ca, q, w, z_sched, n, horizontal)
    dt = tf / (n - 1)
    f = _cost(ca, q, pos, tf, n)
    if config.smoothness > 0.0:
        bend = pos[2:, :] - 2.0 * pos[1:-1, :] + pos[:-2, :]
        f = f + (config.smoothness / n) * ca.sum1(ca.sum2(bend**2))
    g_speed = _speed_rows(ca, q, pos, dt)
    g_accel = _accel_rows(ca, q, pos, dt)
    if config.between_nodes:
        g_prism = _segment_prism_rows(ca, q, params, pos)
        g_obstacle = _segment_obstacle_rows(ca, q, params, pos, tf, n)
        g_uav = _segment_path_rows(ca, q, params, pos, tf, n)
        rows = n - 1
    else:
        g_prism = _node_prism_rows(ca, q, params, config, interior, z_sched)
        g_obstacle = _node_obstacle_rows(ca, q, params, interior, tf * s)
        g_uav = _node_path_rows(ca, q, params, interior, tf * s)
        rows = m
    g_end = _end_hover_rows(ca, q, params, tf)
    sizes = {"speed": n - 1, "accel": n, "prism": int(g_prism.numel()),
             "obstacle": int(g_obstacle.numel()), "uav": int(g_uav.numel()),
             "uav_end": int(g_end.numel())}
    lbg, ubg = _row_bounds(sizes, config.between_nodes)
    evaluate_fn = ca.Function(
        "jaxavoid_reference", [w, p], [f, g_speed, g_accel, g_prism, g_obstacle, g_uav],
        ["w", "p"], ["f", "speed", "accel", "prism", "obstacle", "uav"],
    )
    return ReferenceNLP(
        w=w, p=p, f=f, g=ca.vertcat(g_speed, g_accel, g_prism, g_obstacle, g_uav, g_end),
        g_prism=g_prism, g_obstacle=g_obstacle, g_uav=g_uav, lbg=lbg, ubg=ubg, sizes=sizes,
        rows=rows, params=params, horizontal=horizontal, evaluate_fn=evaluate_fn,
    )


def _positions(ca: ModuleType, q: Symbols, w: casadi.SX, z_sched: casadi.SX, n: int,
               horizontal: bool) -> tuple:
    """``(interior (n - 2, 3), positions (n, 3) with the fixed end points, tf)`` of ``w``."""
    m = n - 2
    start = ca.vertcat(*q["start"]).T
    end = ca.vertcat(*q["end"]).T
    if horizontal:
        xy = ca.reshape(w[: 2 * m], 2, m).T
        interior = ca.horzcat(xy, z_sched)
    else:
        interior = ca.reshape(w[: 3 * m], 3, m).T
    return interior, ca.vertcat(start, interior, end), w[-1]


def _cost(ca: ModuleType, q: Symbols, pos: casadi.SX, tf: casadi.SX, n: int) -> casadi.SX:
    """Eq. (5): ``a (tf - tf_sched)^2 + (b / n) sum_i dev_i^2`` (vertical legs: radial)."""
    sx, sy = q["start"][0], q["start"][1]
    ex, ey = q["end"][0], q["end"][1]
    d0, d1 = sx - ex, sy - ey
    length2 = d0 * d0 + d1 * d1
    vertical = length2 < 1e-18
    safe_len2 = ca.if_else(vertical, 1.0, length2)
    cross2 = (d0 * (pos[:, 1] - ey) - d1 * (pos[:, 0] - ex)) ** 2 / safe_len2
    radial = ca.sqrt((pos[:, 0] - sx) ** 2 + (pos[:, 1] - sy) ** 2 + _EPS * _EPS) - _EPS
    dev2 = ca.if_else(vertical, radial**2, cross2)
    return q["a"][0] * (tf - q["tf_sched"][0]) ** 2 + (q["b"][0] / n) * ca.sum1(dev2)


def _speed_rows(ca: ModuleType, q: Symbols, pos: casadi.SX, dt: casadi.SX) -> casadi.SX:
    """Eq. (6): ``|P[i+1] - P[i]|^2 - v_max^2 dt^2 <= 0``, ``(n - 1,)``."""
    v_max = q["v_max"][0]
    d = pos[1:, :] - pos[:-1, :]
    return ca.sum2(d**2) - v_max**2 * dt**2


def _accel_rows(ca: ModuleType, q: Symbols, pos: casadi.SX, dt: casadi.SX) -> casadi.SX:
    """Eq. (7) with ghost nodes at the ends, ``(n,)``; the end rows are -1 unless fixed."""
    a_max = q["a_max"][0]
    v_start = ca.vertcat(*q["v_start"]).T
    v_end = ca.vertcat(*q["v_end"]).T
    inner = pos[2:, :] - 2 * pos[1:-1, :] + pos[:-2, :]
    first = pos[1, :] - pos[0, :] - v_start * dt
    last = pos[-2, :] - pos[-1, :] + v_end * dt
    acc_lim = a_max**2 * dt**4
    fs, fe = q["fix_v_start"][0], q["fix_v_end"][0]
    return ca.vertcat(
        fs * (ca.sumsqr(first) - acc_lim) - (1 - fs),
        ca.sum2(inner**2) - acc_lim,
        fe * (ca.sumsqr(last) - acc_lim) - (1 - fe),
    )


def _row_bounds(sizes: dict, between_nodes: bool) -> tuple[np.ndarray, np.ndarray]:
    """``(lbg, ubg)``: speed, accel ``<= 0``; prism ``>= 1`` (node ratio) or ``>= 0`` (segment
    margin, metres); obstacle, uav, uav_end ``>= 0``."""
    prism_lb = 0.0 if between_nodes else 1.0
    inf = np.inf
    lbg = np.concatenate(
        [np.full(sizes["speed"], -inf), np.full(sizes["accel"], -inf),
         np.full(sizes["prism"], prism_lb), np.zeros(sizes["obstacle"]), np.zeros(sizes["uav"]),
         np.zeros(sizes["uav_end"])]
    )
    ubg = np.concatenate(
        [np.zeros(sizes["speed"]), np.zeros(sizes["accel"]), np.full(sizes["prism"], inf),
         np.full(sizes["obstacle"], inf), np.full(sizes["uav"], inf),
         np.full(sizes["uav_end"], inf)]
    )
    return lbg, ubg


def _obstacle_centre(q: Symbols, D: int, k: int, a: int, powers: list) -> casadi.SX:
    """Axis ``a`` of obstacle ``k``'s polynomial centre at the times whose powers are given."""
    base = (k * 3 + a) * D
    return sum(q["coeffs"][base + i] * powers[i] for i in range(D))


def _obstacle_safety(ca: ModuleType, q: Symbols, D: int, k: int, powers: list) -> casadi.SX:
    """``d_k(t)`` of :func:`jaxavoid.nlp.obstacle_safety` for time powers ``powers``."""
    var = 0
    for a in range(3):
        cbase = (k * 3 + a) * D * D
        for i in range(D):
            for jj in range(D):
                var = var + q["cov"][cbase + i * D + jj] * powers[i] * powers[jj]
    sigma = ca.sqrt(ca.fmax(var, 0) + 1e-18) - 1e-9
    return q["d_safety"][k] + q["inflation"][k] * sigma


def _node_prism_rows(ca: ModuleType, q: Symbols, params: ParameterLayout, config: Config,
                     interior: casadi.SX, z_sched: casadi.SX) -> casadi.SX:
    """Eq. (8) at the interior points (``between_nodes=False``): ratios ``>= 1``, row-major
    ``(n - 2, P)`` (``prism_form="all"``) or the closest prism's, ``(n - 2,)``."""
    horizontal = bool(config.horizontal_only)
    cl = q["clearance"][0]
    ratios = []
    for j in range(params.P):
        c = q["centers"][3 * j : 3 * j + 3]
        h = [q["halves"][3 * j + a] + cl for a in range(3)]
        axes = [ca.fabs(interior[:, a] - c[a]) / h[a] for a in range(3)]
        mask = q["room_mask"][j]
        if horizontal:
            ratio = ca.fmax(axes[0], axes[1])
            mask = mask * ((ca.fabs(z_sched - c[2]) - h[2]) < 0)
        else:
            ratio = ca.fmax(ca.fmax(axes[0], axes[1]), axes[2])
        ratios.append((ratio, mask))
    if config.prism_form == "all":
        cols = [mask * r + (1 - mask) * 2.0 for r, mask in ratios]
        return ca.vec(ca.horzcat(*cols).T)  # row-major (m, P)
    g_prism = None
    for r, mask in ratios:
        term = mask * r + (1 - mask) * _BIG
        g_prism = term if g_prism is None else ca.fmin(g_prism, term)
    return g_prism


def _node_obstacle_rows(ca: ModuleType, q: Symbols, params: ParameterLayout,
                        interior: casadi.SX, t: casadi.SX) -> casadi.SX:
    """Eqs. (10)-(11) at the interior points, ``t`` their ``(n - 2, 1)`` times: squared
    distance minus squared safety distance ``>= 0``, row-major ``(n - 2, K)``."""
    powers = [t**i for i in range(params.D)]
    cols = []
    for k in range(params.K):
        dist2 = 0
        for a in range(3):
            dist2 = dist2 + (interior[:, a] - _obstacle_centre(q, params.D, k, a, powers)) ** 2
        dk = _obstacle_safety(ca, q, params.D, k, powers)
        mask = q["obs_mask"][k]
        cols.append(mask * (dist2 - dk**2) + (1 - mask) * 1.0)
    return ca.vec(ca.horzcat(*cols).T)  # row-major (m, K)


def _separating_axes(ca: ModuleType, d: list, dd: casadi.SX, count: int) -> list:
    """Candidate separating axes of ``count`` segments with directions ``d`` (as nlp): box
    normals, then ``d x e_x, d x e_y, d x e_z``; per axis ``(L, usable, 1 / |L|, |L.d| / 2)``.

    All six axes also in horizontal-only mode: Z is fixed data there, and the full 3D test
    stays exact for a sloped leg (:func:`jaxavoid.nlp.segment_prism_margin`).
    """
    zero = ca.SX.zeros(count, 1)
    normals = [[zero + 1.0, zero, zero], [zero, zero + 1.0, zero], [zero, zero, zero + 1.0]]
    cross = [[zero, d[2], -d[1]], [-d[2], zero, d[0]], [d[1], -d[0], zero]]
    prepared = []
    for L in normals + cross:
        norm2 = L[0] ** 2 + L[1] ** 2 + L[2] ** 2
        usable = norm2 > _AXIS_TOL * (1.0 + dd)
        inv = 1.0 / ca.sqrt(ca.if_else(usable, norm2, 1.0))
        along_d = L[0] * d[0] + L[1] * d[1] + L[2] * d[2]  # 0 for d x e_k (simplified away)
        prepared.append((L, usable, inv, 0.5 * ca.fabs(along_d)))
    return prepared


def _segment_prism_rows(ca: ModuleType, q: Symbols, params: ParameterLayout,
                        pos: casadi.SX) -> casadi.SX:
    """Separating-axis prism margins (metres, ``>= 0``) on every segment ``pos[i] -> pos[i+1]``,
    row-major ``(n - 1, P)`` (``between_nodes=True``; :func:`jaxavoid.nlp.segment_margins`)."""
    pa, pb = pos[:-1, :], pos[1:, :]  # (n - 1, 3)
    d = [pb[:, a] - pa[:, a] for a in range(3)]
    mid = [0.5 * (pa[:, a] + pb[:, a]) for a in range(3)]
    dd = d[0] ** 2 + d[1] ** 2 + d[2] ** 2
    prepared = _separating_axes(ca, d, dd, pos.shape[0] - 1)
    cl = q["clearance"][0]
    cols = []
    for j in range(params.P):
        c = q["centers"][3 * j : 3 * j + 3]
        h = [q["halves"][3 * j + a] + cl for a in range(3)]
        rel = [mid[a] - c[a] for a in range(3)]
        margin = None
        for L, usable, inv, seg_radius in prepared:
            proj = L[0] * rel[0] + L[1] * rel[1] + L[2] * rel[2]
            box_radius = h[0] * ca.fabs(L[0]) + h[1] * ca.fabs(L[1]) + h[2] * ca.fabs(L[2])
            gap = ca.if_else(usable, (ca.fabs(proj) - box_radius - seg_radius) * inv,
                             _SKIP_AXIS)
            margin = gap if margin is None else ca.fmax(margin, gap)
        mask = q["room_mask"][j]
        cols.append(mask * margin + (1 - mask) * 1.0)
    return ca.vec(ca.horzcat(*cols).T)  # row-major (n - 1, P)


def _segment_obstacle_rows(ca: ModuleType, q: Symbols, params: ParameterLayout, pos: casadi.SX,
                           tf: casadi.SX, n: int) -> casadi.SX:
    """Obstacle margins (metres, ``>= 0``) on every segment: closest approach minus the larger
    end safety distance minus the bow ``|O''(t_mid)| dt^2 / 8``, row-major ``(n - 1, K)``."""
    D = params.D
    pa, pb = pos[:-1, :], pos[1:, :]  # (n - 1, 3)
    t = tf * ca.DM(np.linspace(0.0, 1.0, n).reshape(n, 1))  # as nlp.times
    ta, tb = t[:-1], t[1:]
    tm = 0.5 * (ta + tb)
    pow_a = [ta**i for i in range(D)]
    pow_b = [tb**i for i in range(D)]
    pow_m = [tm**i for i in range(D)]
    cols = []
    for k in range(params.K):
        r0 = [pa[:, a] - _obstacle_centre(q, D, k, a, pow_a) for a in range(3)]
        r1 = [pb[:, a] - _obstacle_centre(q, D, k, a, pow_b) for a in range(3)]
        dr = [r1[a] - r0[a] for a in range(3)]
        denom = dr[0] ** 2 + dr[1] ** 2 + dr[2] ** 2
        ok = denom > _DENOM_TOL
        raw = -(r0[0] * dr[0] + r0[1] * dr[1] + r0[2] * dr[2]) / ca.if_else(ok, denom, 1.0)
        frac = ca.if_else(ok, ca.fmin(ca.fmax(raw, 0.0), 1.0), 0.0)
        closest2 = sum((r0[a] + frac * dr[a]) ** 2 for a in range(3))
        dist = ca.sqrt(closest2 + _EPS * _EPS) - _EPS
        safety = ca.fmax(_obstacle_safety(ca, q, D, k, pow_a),
                         _obstacle_safety(ca, q, D, k, pow_b))
        accel2 = 0
        for a in range(3):
            base = (k * 3 + a) * D
            acc = sum(i * (i - 1) * q["coeffs"][base + i] * pow_m[i - 2] for i in range(2, D))
            accel2 = accel2 + acc**2
        bow = (ca.sqrt(accel2 + _EPS * _EPS) - _EPS) * (tb - ta) ** 2 / 8.0
        mask = q["obs_mask"][k]
        cols.append(mask * (dist - safety - bow) + (1 - mask) * 1.0)
    return ca.vec(ca.horzcat(*cols).T)  # row-major (n - 1, K)


def _path_positions(ca: ModuleType, q: Symbols, params: ParameterLayout,
                    t: casadi.SX) -> list[list[casadi.SX]]:
    """Per other UAV, the ``[x, y, z]`` (each shaped as ``t``, metres) of its plan at times
    ``t`` (seconds): :func:`jaxavoid.nlp.model.path_positions`, the first node plus every
    piece's step times its clipped fraction (``fmin``/``fmax``), held outside the nodes."""
    M = params.M
    out = []
    for u in range(params.U):
        tau = q["path_times"][u * M : (u + 1) * M]
        node = q["path_nodes"][3 * u * M : 3 * (u + 1) * M]  # row-major (M, 3)
        acc = [0, 0, 0]
        for j in range(M - 1):
            span = tau[j + 1] - tau[j]
            frac = ca.fmin(ca.fmax((t - tau[j]) / ca.if_else(span > 0, span, 1.0), 0.0), 1.0)
            for a in range(3):
                acc[a] = acc[a] + frac * (node[3 * (j + 1) + a] - node[3 * j + a])
        out.append([node[a] + acc[a] for a in range(3)])
    return out


def _masked_path_columns(ca: ModuleType, q: Symbols, cols: list) -> casadi.SX:
    """The per-path margins ``cols`` (U columns ``(rows, 1)``, metres) where the path is real,
    the inactive constant 1 for padding slots, row-major ``(rows, U)``; ``(0, 1)`` without
    paths."""
    if not cols:
        return ca.SX(0, 1)
    masked = [q["path_mask"][u] * c + (1 - q["path_mask"][u]) * 1.0 for u, c in enumerate(cols)]
    return ca.vec(ca.horzcat(*masked).T)


def _node_path_rows(ca: ModuleType, q: Symbols, params: ParameterLayout, interior: casadi.SX,
                    t: casadi.SX) -> casadi.SX:
    """``|P_i - Q_u(t_i)| - separation_u >= 0`` (metres) at the interior points, ``t`` their
    ``(n - 2, 1)`` times: :func:`jaxavoid.nlp.model.path_margin`, row-major ``(n - 2, U)``."""
    cols = []
    for u, other in enumerate(_path_positions(ca, q, params, t)):
        dist2 = sum((interior[:, a] - other[a]) ** 2 for a in range(3))
        cols.append(ca.sqrt(dist2 + _EPS * _EPS) - _EPS - q["separation"][u])
    return _masked_path_columns(ca, q, cols)


def _end_hover_rows(ca: ModuleType, q: Symbols, params: ParameterLayout,
                    tf: casadi.SX) -> casadi.SX:
    """``tf - end_clear[u] >= 0`` (seconds), ``(U, 1)`` (``(0, 1)`` without paths), as
    :func:`jaxavoid.nlp.model.end_hover_margin`: the hover at the end after tf begins after
    every other UAV has left the separation around the end point (``end_clear``, packed from
    :func:`jaxavoid.nlp.model.end_clear_time`; data only, so the row is linear in tf)."""
    if params.U == 0:
        return ca.SX(0, 1)
    return ca.vertcat(*[tf - q["end_clear"][u] for u in range(params.U)])


def _segment_path_rows(ca: ModuleType, q: Symbols, params: ParameterLayout, pos: casadi.SX,
                       tf: casadi.SX, n: int) -> casadi.SX:
    """Other-UAV margins (metres, ``>= 0``) on every segment, as
    :func:`jaxavoid.nlp.model.segment_path_margin`: closest approach to the other plan's chord
    ``Q(t_i) -> Q(t_i+1)``, minus the bow (largest distance from the chord of the plan's nodes
    strictly inside the step, ``fmax``; 0 without any), minus the separation,
    row-major ``(n - 1, U)``."""
    M = params.M
    pa, pb = pos[:-1, :], pos[1:, :]  # (n - 1, 3)
    t = tf * ca.DM(np.linspace(0.0, 1.0, n).reshape(n, 1))  # as nlp.times
    ta, tb = t[:-1], t[1:]
    h = ca.if_else(tb > ta, tb - ta, 1.0)
    cols = []
    for u, other in enumerate(_path_positions(ca, q, params, t)):
        q0 = [other[a][:-1] for a in range(3)]
        chord = [other[a][1:] - q0[a] for a in range(3)]
        r0 = [pa[:, a] - q0[a] for a in range(3)]
        dr = [(pb[:, a] - pa[:, a]) - chord[a] for a in range(3)]
        denom = dr[0] ** 2 + dr[1] ** 2 + dr[2] ** 2
        ok = denom > _DENOM_TOL
        raw = -(r0[0] * dr[0] + r0[1] * dr[1] + r0[2] * dr[2]) / ca.if_else(ok, denom, 1.0)
        frac = ca.if_else(ok, ca.fmin(ca.fmax(raw, 0.0), 1.0), 0.0)
        dist = ca.sqrt(sum((r0[a] + frac * dr[a]) ** 2 for a in range(3)) + _EPS * _EPS) - _EPS
        bow = None
        for j in range(M):
            tau = q["path_times"][u * M + j]
            node = q["path_nodes"][3 * (u * M + j) : 3 * (u * M + j) + 3]
            s = (tau - ta) / h
            dev2 = sum((node[a] - (q0[a] + s * chord[a])) ** 2 for a in range(3))
            inside = ca.logic_and(tau > ta, tau < tb)
            term = ca.if_else(inside, ca.sqrt(dev2 + _EPS * _EPS) - _EPS, 0.0)
            bow = term if bow is None else ca.fmax(bow, term)
        cols.append(dist - bow - q["separation"][u])
    return _masked_path_columns(ca, q, cols)
