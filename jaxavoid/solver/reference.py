"""Reference solver: the NLP of :mod:`jaxavoid.nlp` built in CasADi and solved with IPOPT.

This is the paper's own toolchain (section 2.2, IPOPT on the collocation NLP) and serves as an
independent check of the JAX solver. CasADi is an optional extra and is imported lazily::

    pip install jaxavoid[reference]

Two NLPs, selected by ``Config.between_nodes`` exactly as in :mod:`jaxavoid.solver`. Common to
both:

* decision variables: the interior points ``X, Y, Z`` and ``tf`` (end points fixed and
  eliminated); in horizontal-only mode only ``X, Y`` and ``tf``, Z following
  :func:`jaxavoid.nlp.scheduled_z`;
* cost, Eq. (5): ``a (tf - tf_sched)^2 + (b / nstep) sum_i dev_i^2`` over all nstep points, with
  ``dev`` as in :func:`jaxavoid.nlp.horizontal_deviation` (distance to the vertical line for a
  vertical leg, selected with ``if_else`` since the leg is a parameter);
* speed, Eq. (6): ``|P[i+1] - P[i]|^2 - v_max^2 dt^2 <= 0``                    (nstep - 1)
* acceleration, Eq. (7): ``|P[i+1] - 2 P[i] + P[i-1]|^2 - a_max^2 dt^4 <= 0``  (nstep)
  rows 0 and nstep-1 use the ghost nodes of the boundary velocities and are the constant -1
  unless ``leg.fix_v_start`` / ``leg.fix_v_end`` are set;
* height, Eq. (9): ``0 <= Z <= h_max`` at the interior points, as variable bounds (not in
  horizontal-only mode);
* duration: ``tf >= 1e-3 tf_sched`` as a bound.

``between_nodes=False``: the paper's node constraints, in the paper's form with the signs of
Eqs. (8) and (11) corrected:

* prisms, Eq. (8): ``max_axis |P - c| / (half + d_cl) >= 1``, either per interior point and
  prism (``prism_form="all"``, ``(nstep - 2) * P`` rows) or the paper's closest-prism selection
  ``min_prism max_axis ... >= 1`` (``"closest"``, ``nstep - 2`` rows). In horizontal-only mode
  only x and y enter the max and a prism counts only where the fixed height lies strictly inside
  its inflated z range (:func:`jaxavoid.nlp._axis_margins`);
* obstacles, Eq. (11): ``|P_i - O_k(t_i)|^2 - d_k(t_i)^2 >= 0`` at the interior points,
  ``d_k(t) = d_safety + inflation * sigma_k(t)`` (:func:`jaxavoid.nlp.obstacle_safety`).

``between_nodes=True`` (the default of :class:`~jaxavoid.problem.Config`): the prism and
obstacle constraints hold on every one of the ``nstep - 1`` straight segments ``P_i -> P_i+1``
(those touching the fixed end points included), in metres, with the formulas of
:func:`jaxavoid.nlp.segment_prism_margin` and :func:`jaxavoid.nlp.segment_obstacle_margin`
(``prism_form`` plays no part, as in the JAX solver):

* prisms: separating-axis margin ``max_L (|L.(m - c)| - sum_j H_j |L_j| - |L.d| / 2) / |L| >= 0``
  per segment and prism (``(nstep - 1) * P`` rows), with ``m`` the segment midpoint, ``d`` its
  direction, ``H = half + d_cl``, over the axes ``L`` in ``e_x, e_y, e_z, d x e_x, d x e_y,
  d x e_z`` (also in horizontal-only mode, where Z is fixed data). An axis with
  ``|L|^2 <= 1e-12 (1 + |d|^2)`` is degenerate for the segment and gives ``-1e6`` (``if_else``);
* obstacles: ``|r0 + s* (r1 - r0)| - max(d_k(t_i), d_k(t_i+1)) - |O_k''(t_mid)| dt^2 / 8 >= 0``
  (``(nstep - 1) * K`` rows), with ``r0 = P_i - O_k(t_i)``, ``r1 = P_i+1 - O_k(t_i+1)`` and
  ``s*`` the closest-approach fraction clipped to ``[0, 1]`` (``fmin``/``fmax``; 0 where
  ``|r1 - r0|^2 <= 1e-18``), norms as :func:`jaxavoid.nlp._safe_norm`.

All problem data are CasADi parameters, so one :class:`IpoptReference` serves every problem of
the same static shape (nstep, horizontal_only, prism_form, between_nodes, P, K, D). Padding
prisms and obstacles (``mask`` False) are multiplied out: their rows are constants that always
hold.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from ..errors import InvalidProblemError
from ..nlp import model as nlp
from ..problem import Config, Problem

_INSTALL_HINT = (
    "jaxavoid.reference needs CasADi (it ships IPOPT): pip install jaxavoid[reference]"
)
_BIG = 1.0e6  # ratio given to masked prisms in the closest-prism minimum
_EPS = 1e-9  # as nlp._safe_norm
_SKIP_AXIS = -1.0e6  # gap of a separating axis degenerate for the segment (nlp._sat_axes)
_AXIS_TOL = 1e-12  # axis L usable iff |L|^2 > _AXIS_TOL (1 + |d|^2), as nlp.segment_prism_margin
_DENOM_TOL = 1e-18  # closest-approach fraction 0 iff |r1 - r0|^2 <= this, as nlp
SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
GROUPS = ("speed", "accel", "prism", "height", "obstacle", "duration")


def _casadi():
    try:
        import casadi
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(_INSTALL_HINT) from e
    return casadi


class ReferenceSolution(NamedTuple):
    """Result of one IPOPT solve.

    Attributes:
      positions: ``(nstep, 3)`` trajectory, metres (end points included).
      tf: maneuver duration, seconds.
      objective: Eq. (5) at the solution.
      status: IPOPT's ``return_status`` string.
      success: ``status`` is ``Solve_Succeeded`` or ``Solved_To_Acceptable_Level``.
      iterations: IPOPT iteration count.
      solve_time_s: wall time of the solver call only, seconds.
      build_time_s: wall time this call spent building the symbolic NLP and the IPOPT instance,
        seconds (0.0 when a cached instance was reused).
      x: decision vector in the layout of :mod:`jaxavoid.nlp` (interior points flattened, then
        tf; in horizontal-only mode the z entries hold the scheduled profile).
      lam_g, lam_x: IPOPT's multipliers of the constraints and of the bounds (CasADi layout),
        usable as a warm start of a later solve of the same shape.
    """

    positions: np.ndarray
    tf: np.ndarray
    objective: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    build_time_s: float
    x: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray


class CrossCheck(NamedTuple):
    """:func:`check_against_nlp`'s answer.

    Attributes:
      objective_nlp, objective_reference: Eq. (5) from :mod:`jaxavoid.nlp` and from CasADi.
      nlp: margins per group from :mod:`jaxavoid.nlp` (numpy, feasible where >= 0): those of
        :func:`jaxavoid.nlp.constraints`, except that with ``between_nodes`` ``prism`` and
        ``obstacle`` are :func:`jaxavoid.nlp.segment_prism_margin` and
        :func:`jaxavoid.nlp.segment_obstacle_margin` on every segment, ``(nstep - 1, P)`` and
        ``(nstep - 1, K)``.
      reference: the CasADi constraint values per group (see the module docstring; ``height``
        stacks ``(Z, h_max - Z)`` from the bounds, ``duration`` is ``tf - 1e-3 tf_sched``).
      feasible_nlp, feasible_reference: per group, boolean arrays of the same shape: is each
        entry satisfied?
      between_nodes: which NLP was compared (``config.between_nodes``).
      jacobian_nlp, jacobian_reference: with ``jacobians=True``, the Jacobians of the groups of
        :attr:`comparable_groups` that depend on ``x`` (``prism`` and ``obstacle`` with
        ``between_nodes``), ``(rows, 3 (nstep - 2) + 1)`` in the nlp layout (z columns zero in
        horizontal-only mode); else None.
    """

    objective_nlp: float
    objective_reference: float
    nlp: dict
    reference: dict
    feasible_nlp: dict
    feasible_reference: dict
    between_nodes: bool = False
    jacobian_nlp: dict | None = None
    jacobian_reference: dict | None = None

    @property
    def comparable_groups(self) -> tuple:
        """Groups whose two codes compute the same quantity in the same unit (not only the same
        feasible set): ``height`` and ``duration``, and with ``between_nodes`` the segment
        ``prism`` and ``obstacle`` groups (metres)."""
        if self.between_nodes:
            return ("prism", "height", "obstacle", "duration")
        return ("height", "duration")

    def value_errors(self) -> dict:
        """Largest absolute difference per group of :attr:`comparable_groups`."""
        return {
            k: float(np.max(np.abs(self.nlp[k] - self.reference[k]), initial=0.0))
            for k in self.comparable_groups
        }

    def jacobian_errors(self) -> dict:
        """Largest absolute difference of the Jacobians per group (needs ``jacobians=True``)."""
        if self.jacobian_nlp is None:
            raise InvalidProblemError("jacobians", False,
                                      "check_against_nlp(..., jacobians=True) computes them")
        return {
            k: float(np.max(np.abs(self.jacobian_nlp[k] - self.jacobian_reference[k]),
                            initial=0.0))
            for k in self.jacobian_nlp
        }

    @property
    def objective_rel_error(self) -> float:
        scale = max(abs(self.objective_nlp), abs(self.objective_reference), 1e-300)
        return abs(self.objective_nlp - self.objective_reference) / scale

    def mismatches(self) -> dict:
        """Number of entries per group whose feasibility differs between the two codes."""
        return {
            k: int(np.sum(self.feasible_nlp[k] != self.feasible_reference[k])) for k in GROUPS
        }


def static_shape(problem: Problem, config: Config) -> tuple:
    """``(nstep, horizontal_only, prism_form, between_nodes, P, K, D)`` of a problem (the cache
    key)."""
    P = int(np.shape(problem.room.centers)[0])
    K, _, D = (int(v) for v in np.shape(problem.obstacles.coeffs))
    return (config.nstep, bool(config.horizontal_only), config.prism_form,
            bool(config.between_nodes), P, K, D)


def _f64(value, shape, field):
    out = np.asarray(value, dtype=np.float64)
    if out.shape != tuple(shape):
        raise InvalidProblemError(
            field, out.shape, f"expected shape {tuple(shape)} "
            "(jaxavoid.reference solves one unbatched problem at a time)"
        )
    return out.reshape(-1)


class _Params:
    """Layout of the flat parameter vector; ``unpack`` works on numpy or CasADi vectors."""

    def __init__(self, P: int, K: int, D: int):
        self.P, self.K, self.D = P, K, D
        fields = [
            ("start", 3), ("end", 3), ("tf_sched", 1), ("v_start", 3), ("v_end", 3),
            ("fix_v_start", 1), ("fix_v_end", 1), ("v_max", 1), ("a_max", 1), ("a", 1), ("b", 1),
            ("centers", 3 * P), ("halves", 3 * P), ("room_mask", P), ("clearance", 1),
            ("h_max", 1), ("coeffs", 3 * K * D), ("d_safety", K), ("cov", 3 * K * D * D),
            ("inflation", K), ("obs_mask", K),
        ]
        self.slices = {}
        offset = 0
        for name, size in fields:
            self.slices[name] = (offset, size)
            offset += size
        self.size = offset

    def pack(self, problem: Problem) -> np.ndarray:
        P, K, D = self.P, self.K, self.D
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
        out = np.empty(self.size)
        for name, (offset, size) in self.slices.items():
            out[offset : offset + size] = values[name]
        return out

    def unpack(self, p):
        """Name -> list of scalar entries (row-major flattening of each field)."""
        return {
            name: [p[offset + i] for i in range(size)]
            for name, (offset, size) in self.slices.items()
        }


class IpoptReference:
    """The CasADi NLP for one static shape, with all problem data as parameters.

    Args:
      config: static configuration (``nstep``, ``horizontal_only``, ``prism_form``,
        ``between_nodes``; the dtype is ignored: CasADi computes in float64).
      P, K, D: number of (padded) prisms, obstacles and polynomial coefficients per axis.

    The symbolic graph is built once, in the constructor; an IPOPT instance is created lazily
    per set of solver options and reused by every later :meth:`solve` with those options.
    """

    def __init__(self, config: Config, P: int, K: int, D: int):
        ca = _casadi()
        t0 = time.perf_counter()
        self.config = config
        self.P, self.K, self.D = int(P), int(K), int(D)
        self.params = _Params(self.P, self.K, self.D)
        n = config.nstep
        m = n - 2
        self.horizontal = bool(config.horizontal_only)
        self.nw = (2 if self.horizontal else 3) * m + 1
        w = ca.SX.sym("w", self.nw)
        p = ca.SX.sym("p", self.params.size)
        q = self.params.unpack(p)
        start = ca.vertcat(*q["start"]).T
        end = ca.vertcat(*q["end"]).T
        s = ca.DM(np.linspace(0.0, 1.0, n)[1:-1].reshape(m, 1))
        z_sched = q["start"][2] + s * (q["end"][2] - q["start"][2])  # (m, 1)
        if self.horizontal:
            xy = ca.reshape(w[: 2 * m], 2, m).T
            interior = ca.horzcat(xy, z_sched)
        else:
            interior = ca.reshape(w[: 3 * m], 3, m).T
        tf = w[-1]
        pos = ca.vertcat(start, interior, end)  # (n, 3)
        dt = tf / (n - 1)

        # Eq. (5)
        sx, sy = q["start"][0], q["start"][1]
        ex, ey = q["end"][0], q["end"][1]
        d0, d1 = sx - ex, sy - ey
        length2 = d0 * d0 + d1 * d1
        vertical = length2 < 1e-18
        safe_len2 = ca.if_else(vertical, 1.0, length2)
        cross2 = (d0 * (pos[:, 1] - ey) - d1 * (pos[:, 0] - ex)) ** 2 / safe_len2
        radial = ca.sqrt((pos[:, 0] - sx) ** 2 + (pos[:, 1] - sy) ** 2 + _EPS * _EPS) - _EPS
        dev2 = ca.if_else(vertical, radial**2, cross2)
        f = q["a"][0] * (tf - q["tf_sched"][0]) ** 2 + (q["b"][0] / n) * ca.sum1(dev2)

        # Eq. (6)
        v_max, a_max = q["v_max"][0], q["a_max"][0]
        d = pos[1:, :] - pos[:-1, :]
        g_speed = ca.sum2(d**2) - v_max**2 * dt**2

        # Eq. (7) with ghost nodes at the ends
        v_start = ca.vertcat(*q["v_start"]).T
        v_end = ca.vertcat(*q["v_end"]).T
        inner = pos[2:, :] - 2 * pos[1:-1, :] + pos[:-2, :]
        first = pos[1, :] - pos[0, :] - v_start * dt
        last = pos[-2, :] - pos[-1, :] + v_end * dt
        acc_lim = a_max**2 * dt**4
        fs, fe = q["fix_v_start"][0], q["fix_v_end"][0]
        g_accel = ca.vertcat(
            fs * (ca.sumsqr(first) - acc_lim) - (1 - fs),
            ca.sum2(inner**2) - acc_lim,
            fe * (ca.sumsqr(last) - acc_lim) - (1 - fe),
        )

        if config.between_nodes:
            g_prism, g_obstacle = self._segment_rows(ca, q, pos, tf)
            rows = n - 1
        else:
            g_prism, g_obstacle = self._node_rows(ca, q, interior, z_sched, tf * s)
            rows = m
        self.rows = rows  # points or segments carrying the prism and obstacle rows

        self.sizes = {
            "speed": n - 1,
            "accel": n,
            "prism": int(g_prism.numel()),
            "obstacle": int(g_obstacle.numel()),
        }
        # Node form: ratio >= 1, squared distance >= 0; segment form: margins (metres) >= 0.
        prism_lb = 0.0 if config.between_nodes else 1.0
        self._w, self._p, self._f = w, p, f
        self._g_prism, self._g_obstacle = g_prism, g_obstacle
        self._g = ca.vertcat(g_speed, g_accel, g_prism, g_obstacle)
        inf = np.inf
        self._lbg = np.concatenate(
            [np.full(n - 1, -inf), np.full(n, -inf), np.full(self.sizes["prism"], prism_lb),
             np.zeros(self.sizes["obstacle"])]
        )
        self._ubg = np.concatenate(
            [np.zeros(n - 1), np.zeros(n), np.full(self.sizes["prism"], inf),
             np.full(self.sizes["obstacle"], inf)]
        )
        self.evaluate_fn = ca.Function(
            "jaxavoid_reference", [w, p], [f, g_speed, g_accel, g_prism, g_obstacle],
            ["w", "p"], ["f", "speed", "accel", "prism", "obstacle"],
        )
        self._jacobian_fn = None
        self._solvers = {}
        self.build_time_s = time.perf_counter() - t0

    # -- constraint rows ------------------------------------------------------------------------

    def _obstacle_centre(self, q, k, a, powers):
        base = (k * 3 + a) * self.D
        return sum(q["coeffs"][base + i] * powers[i] for i in range(self.D))

    def _obstacle_safety(self, ca, q, k, powers):
        """``d_k(t)`` of :func:`jaxavoid.nlp.obstacle_safety` for time powers ``powers``."""
        var = 0
        for a in range(3):
            cbase = (k * 3 + a) * self.D * self.D
            for i in range(self.D):
                for jj in range(self.D):
                    var = var + q["cov"][cbase + i * self.D + jj] * powers[i] * powers[jj]
        sigma = ca.sqrt(ca.fmax(var, 0) + 1e-18) - 1e-9
        return q["d_safety"][k] + q["inflation"][k] * sigma

    def _node_rows(self, ca, q, interior, z_sched, t):
        """The paper's Eqs. (8) and (11) at the interior points (``between_nodes=False``)."""
        # Eq. (8)
        cl = q["clearance"][0]
        ratios = []
        for j in range(self.P):
            c = q["centers"][3 * j : 3 * j + 3]
            h = [q["halves"][3 * j + a] + cl for a in range(3)]
            axes = [ca.fabs(interior[:, a] - c[a]) / h[a] for a in range(3)]
            mask = q["room_mask"][j]
            if self.horizontal:
                ratio = ca.fmax(axes[0], axes[1])
                mask = mask * ((ca.fabs(z_sched - c[2]) - h[2]) < 0)
            else:
                ratio = ca.fmax(ca.fmax(axes[0], axes[1]), axes[2])
            ratios.append((ratio, mask))
        if self.config.prism_form == "all":
            cols = [mask * r + (1 - mask) * 2.0 for r, mask in ratios]
            g_prism = ca.vec(ca.horzcat(*cols).T)  # row-major (m, P)
        else:
            g_prism = None
            for r, mask in ratios:
                term = mask * r + (1 - mask) * _BIG
                g_prism = term if g_prism is None else ca.fmin(g_prism, term)

        # Eq. (10)-(11), t: (m, 1) interior times
        powers = [t**i for i in range(self.D)]
        cols = []
        for k in range(self.K):
            dist2 = 0
            for a in range(3):
                dist2 = dist2 + (interior[:, a] - self._obstacle_centre(q, k, a, powers)) ** 2
            dk = self._obstacle_safety(ca, q, k, powers)
            mask = q["obs_mask"][k]
            cols.append(mask * (dist2 - dk**2) + (1 - mask) * 1.0)
        g_obstacle = ca.vec(ca.horzcat(*cols).T)  # row-major (m, K)
        return g_prism, g_obstacle

    def _segment_rows(self, ca, q, pos, tf):
        """Prism and obstacle margins on every segment ``pos[i] -> pos[i+1]``, metres
        (``between_nodes=True``; :func:`jaxavoid.nlp.segment_margins`)."""
        n = self.config.nstep
        pa, pb = pos[:-1, :], pos[1:, :]  # (n - 1, 3)
        d = [pb[:, a] - pa[:, a] for a in range(3)]
        mid = [0.5 * (pa[:, a] + pb[:, a]) for a in range(3)]
        dd = d[0] ** 2 + d[1] ** 2 + d[2] ** 2
        zero = ca.SX.zeros(n - 1, 1)
        # Candidate separating axes (nlp._sat_axes): box normals, then d x e_x, d x e_y, d x e_z.
        normals = [[zero + 1.0, zero, zero], [zero, zero + 1.0, zero], [zero, zero, zero + 1.0]]
        cross = [[zero, d[2], -d[1]], [-d[2], zero, d[0]], [d[1], -d[0], zero]]
        # All six axes also in horizontal-only mode: Z is fixed data there, and the full 3D test
        # stays exact for a sloped leg (nlp.segment_prism_margin).
        axes = normals + cross
        prepared = []
        for L in axes:
            norm2 = L[0] ** 2 + L[1] ** 2 + L[2] ** 2
            usable = norm2 > _AXIS_TOL * (1.0 + dd)
            inv = 1.0 / ca.sqrt(ca.if_else(usable, norm2, 1.0))
            along_d = L[0] * d[0] + L[1] * d[1] + L[2] * d[2]  # 0 for d x e_k (simplified away)
            prepared.append((L, usable, inv, 0.5 * ca.fabs(along_d)))

        cl = q["clearance"][0]
        cols = []
        for j in range(self.P):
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
        g_prism = ca.vec(ca.horzcat(*cols).T)  # row-major (n - 1, P)

        t = tf * ca.DM(np.linspace(0.0, 1.0, n).reshape(n, 1))  # as nlp.times
        ta, tb = t[:-1], t[1:]
        tm = 0.5 * (ta + tb)
        pow_a = [ta**i for i in range(self.D)]
        pow_b = [tb**i for i in range(self.D)]
        pow_m = [tm**i for i in range(self.D)]
        cols = []
        for k in range(self.K):
            r0 = [pa[:, a] - self._obstacle_centre(q, k, a, pow_a) for a in range(3)]
            r1 = [pb[:, a] - self._obstacle_centre(q, k, a, pow_b) for a in range(3)]
            dr = [r1[a] - r0[a] for a in range(3)]
            denom = dr[0] ** 2 + dr[1] ** 2 + dr[2] ** 2
            ok = denom > _DENOM_TOL
            raw = -(r0[0] * dr[0] + r0[1] * dr[1] + r0[2] * dr[2]) / ca.if_else(ok, denom, 1.0)
            frac = ca.if_else(ok, ca.fmin(ca.fmax(raw, 0.0), 1.0), 0.0)
            closest2 = sum((r0[a] + frac * dr[a]) ** 2 for a in range(3))
            dist = ca.sqrt(closest2 + _EPS * _EPS) - _EPS
            safety = ca.fmax(self._obstacle_safety(ca, q, k, pow_a),
                             self._obstacle_safety(ca, q, k, pow_b))
            accel2 = 0
            for a in range(3):
                base = (k * 3 + a) * self.D
                acc = sum(i * (i - 1) * q["coeffs"][base + i] * pow_m[i - 2]
                          for i in range(2, self.D))
                accel2 = accel2 + acc**2
            bow = (ca.sqrt(accel2 + _EPS * _EPS) - _EPS) * (tb - ta) ** 2 / 8.0
            mask = q["obs_mask"][k]
            cols.append(mask * (dist - safety - bow) + (1 - mask) * 1.0)
        g_obstacle = ca.vec(ca.horzcat(*cols).T)  # row-major (n - 1, K)
        return g_prism, g_obstacle

    # -- layout -------------------------------------------------------------------------------

    def to_casadi(self, x) -> np.ndarray:
        """nlp-layout decision vector to this solver's variables (drops z if horizontal)."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        m = self.config.nstep - 2
        if x.shape != (3 * m + 1,):
            raise InvalidProblemError("x", x.size, f"decision vector needs {3 * m + 1} entries")
        if not self.horizontal:
            return x.copy()
        return np.concatenate([x[:-1].reshape(m, 3)[:, :2].reshape(-1), x[-1:]])

    def to_nlp(self, w, problem: Problem):
        """This solver's variables to ``(x in the nlp layout, positions (nstep, 3), tf)``."""
        w = np.asarray(w, dtype=np.float64).reshape(-1)
        n = self.config.nstep
        m = n - 2
        start = np.asarray(problem.leg.start, dtype=np.float64)
        end = np.asarray(problem.leg.end, dtype=np.float64)
        if self.horizontal:
            s = np.linspace(0.0, 1.0, n)[1:-1]
            interior = np.empty((m, 3))
            interior[:, :2] = w[:-1].reshape(m, 2)
            interior[:, 2] = start[2] + s * (end[2] - start[2])
        else:
            interior = w[:-1].reshape(m, 3).copy()
        tf = w[-1]
        positions = np.concatenate([start[None], interior, end[None]], axis=0)
        return np.concatenate([interior.reshape(-1), [tf]]), positions, tf

    def bounds(self, problem: Problem):
        """Variable bounds ``(lbx, ubx)``: height band on Z, ``tf >= 1e-3 tf_sched``."""
        m = self.config.nstep - 2
        lbx = np.full(self.nw, -np.inf)
        ubx = np.full(self.nw, np.inf)
        if not self.horizontal:
            lbx[2 : 3 * m : 3] = 0.0
            ubx[2 : 3 * m : 3] = float(problem.room.h_max)
        lbx[-1] = 1e-3 * float(problem.leg.tf_sched)
        return lbx, ubx

    # -- evaluation and solve -----------------------------------------------------------------

    def jacobian(self, problem: Problem, x) -> dict:
        """Jacobians of the ``prism`` and ``obstacle`` rows at nlp ``x``, in the nlp layout:
        ``(rows, 3 (nstep - 2) + 1)`` per group (z columns zero in horizontal-only mode)."""
        ca = _casadi()
        if self._jacobian_fn is None:
            self._jacobian_fn = ca.Function(
                "jaxavoid_reference_jac", [self._w, self._p],
                [ca.jacobian(self._g_prism, self._w), ca.jacobian(self._g_obstacle, self._w)],
                ["w", "p"], ["prism", "obstacle"],
            )
        out = self._jacobian_fn(w=self.to_casadi(x), p=self.params.pack(problem))
        m = self.config.nstep - 2
        cols = np.arange(3 * m + 1)
        if self.horizontal:
            cols = np.concatenate([cols[:-1].reshape(m, 3)[:, :2].reshape(-1), cols[-1:]])
        res = {}
        for k in ("prism", "obstacle"):
            jac = np.asarray(ca.DM(out[k]).full(), dtype=np.float64)
            full = np.zeros((jac.shape[0], 3 * m + 1))
            full[:, cols] = jac
            res[k] = full
        return res

    def evaluate(self, problem: Problem, x) -> dict:
        """Objective and constraint groups (see the module docstring) at nlp ``x``.

        ``prism`` and ``obstacle`` have one row per interior point (node form) or per segment
        (``between_nodes``).
        """
        w = self.to_casadi(x)
        out = self.evaluate_fn(w=w, p=self.params.pack(problem))
        res = {k: np.asarray(out[k].full(), dtype=np.float64).reshape(-1) for k in out.keys()}
        res["f"] = float(res["f"][0])
        n = self.config.nstep
        res["prism"] = res["prism"].reshape(self.rows, -1)
        res["obstacle"] = res["obstacle"].reshape(self.rows, self.K)
        lbx, ubx = self.bounds(problem)
        if self.horizontal:
            res["height"] = np.ones((n - 2, 2))  # no height rows: Z is fixed
        else:
            z = w[2 : 3 * (n - 2) : 3]
            res["height"] = np.stack([z - lbx[2 : 3 * (n - 2) : 3], ubx[2 : 3 * (n - 2) : 3] - z],
                                     axis=-1)
        res["duration"] = np.array([w[-1] - lbx[-1]])
        return res

    def solver(self, *, max_iter=3000, tol=1e-8, print_level=0, linear_solver="mumps",
               warm=False):
        """The IPOPT instance for these options, created on first use. Returns (solver, secs)."""
        key = (int(max_iter), float(tol), int(print_level), str(linear_solver), bool(warm))
        if key in self._solvers:
            return self._solvers[key], 0.0
        ca = _casadi()
        t0 = time.perf_counter()
        opts = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt.print_level": int(print_level),
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(max_iter),
            "ipopt.tol": float(tol),
            "ipopt.linear_solver": str(linear_solver),
        }
        if warm:
            opts.update({
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": 1e-6,
                "ipopt.warm_start_slack_bound_push": 1e-6,
                "ipopt.warm_start_mult_bound_push": 1e-6,
                "ipopt.mu_init": 1e-4,
            })
        nlp_dict = {"x": self._w, "p": self._p, "f": self._f, "g": self._g}
        solver = ca.nlpsol("jaxavoid_ipopt", "ipopt", nlp_dict, opts)
        self._solvers[key] = solver
        return solver, time.perf_counter() - t0

    def solve(self, problem: Problem, init=None, *, max_iter=3000, tol=1e-8, print_level=0,
              linear_solver="mumps", warm=None) -> ReferenceSolution:
        """Solves ``problem`` (whose static shape must match) with IPOPT.

        Args:
          init: decision vector in the nlp layout; default the scheduled straight line at
            ``tf_sched`` (:func:`jaxavoid.nlp.initial_guess`), or ``warm.x`` when warm is given.
          warm: a :class:`ReferenceSolution` of a problem of the same shape: its multipliers
            warm-start IPOPT (``warm_start_init_point``).
        """
        if static_shape(problem, self.config)[-3:] != (self.P, self.K, self.D):
            raise InvalidProblemError(
                "problem (P, K, D)", static_shape(problem, self.config)[-3:],
                f"this solver was built for {(self.P, self.K, self.D)}"
            )
        if init is None:
            init = warm.x if warm is not None else nlp.initial_guess(problem, self.config)
        w0 = self.to_casadi(init)
        solver, build = self.solver(max_iter=max_iter, tol=tol, print_level=print_level,
                                    linear_solver=linear_solver, warm=warm is not None)
        lbx, ubx = self.bounds(problem)
        args = dict(x0=w0, p=self.params.pack(problem), lbx=lbx, ubx=ubx, lbg=self._lbg,
                    ubg=self._ubg)
        if warm is not None:
            args["lam_x0"] = np.asarray(warm.lam_x, dtype=np.float64)
            args["lam_g0"] = np.asarray(warm.lam_g, dtype=np.float64)
        t0 = time.perf_counter()
        sol = solver(**args)
        solve_time = time.perf_counter() - t0
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        w = np.asarray(sol["x"].full(), dtype=np.float64).reshape(-1)
        x, positions, tf = self.to_nlp(w, problem)
        return ReferenceSolution(
            positions=positions,
            tf=np.float64(tf),
            objective=np.float64(float(sol["f"])),
            status=status,
            success=status in SUCCESS_STATUSES,
            iterations=int(stats.get("iter_count", -1)),
            solve_time_s=solve_time,
            build_time_s=build,
            x=x,
            lam_g=np.asarray(sol["lam_g"].full(), dtype=np.float64).reshape(-1),
            lam_x=np.asarray(sol["lam_x"].full(), dtype=np.float64).reshape(-1),
        )


_CACHE: dict = {}


def reference_for(problem: Problem, config: Config) -> tuple[IpoptReference, float]:
    """The cached :class:`IpoptReference` of this static shape, and the seconds spent building
    it now (0.0 when cached)."""
    key = static_shape(problem, config)
    ref = _CACHE.get(key)
    if ref is not None:
        return ref, 0.0
    nstep, horizontal, form, between, P, K, D = key
    ref = IpoptReference(
        Config(nstep=nstep, horizontal_only=horizontal, prism_form=form, between_nodes=between),
        P, K, D,
    )
    _CACHE[key] = ref
    return ref, ref.build_time_s


def clear_cache() -> None:
    """Forgets every cached :class:`IpoptReference`."""
    _CACHE.clear()


def solve_ipopt(problem: Problem, config: Config, init=None, *, max_iter=3000, tol=1e-8,
                print_level=0, linear_solver="mumps", warm=None) -> ReferenceSolution:
    """Solves the NLP of :mod:`jaxavoid.nlp` with IPOPT through CasADi.

    The symbolic NLP is cached per static shape (:func:`static_shape`) and the IPOPT instance
    per option set, so repeated calls rebuild nothing. See :meth:`IpoptReference.solve`.
    """
    ref, build = reference_for(problem, config)
    sol = ref.solve(problem, init, max_iter=max_iter, tol=tol, print_level=print_level,
                    linear_solver=linear_solver, warm=warm)
    return sol._replace(build_time_s=build + sol.build_time_s)


_NLP_EVAL: dict = {}


def _nlp_segment_groups(x, problem: Problem, config: Config):
    """:func:`jaxavoid.nlp.segment_prism_margin` and :func:`~jaxavoid.nlp.segment_obstacle_margin`
    on every segment ``i -> i+1`` of ``x``: ``(nstep - 1, P)`` and ``(nstep - 1, K)``."""
    import jax

    positions, tf = nlp.unpack(x, problem, config)
    t = nlp.times(tf, config.nstep)
    pa, pb, ta, tb = positions[:-1], positions[1:], t[:-1], t[1:]
    prism = jax.vmap(
        lambda a, b: nlp.segment_prism_margin(a, b, problem.room, config.horizontal_only)
    )(pa, pb)
    obstacle = jax.vmap(
        lambda a, b, s, e: nlp.segment_obstacle_margin(a, b, s, e, problem.obstacles)
    )(pa, pb, ta, tb)
    return prism, obstacle


def _nlp_eval(kind: str):
    """jitted :mod:`jaxavoid.nlp` evaluations, created on first use: ``"both"`` gives
    ``(objective, constraints, segment groups or None)``, ``"jac"`` the Jacobians of the segment groups."""
    if kind not in _NLP_EVAL:
        import jax

        if kind == "both":
            def fn(x, problem, config):
                objective = nlp.objective(x, problem, config)
                margins = nlp.constraints(x, problem, config)
                if not config.between_nodes:
                    return objective, margins, None
                return objective, margins, _nlp_segment_groups(x, problem, config)
        else:
            def fn(x, problem, config):
                return jax.jacfwd(_nlp_segment_groups)(x, problem, config)

        _NLP_EVAL[kind] = jax.jit(fn, static_argnums=2)
    return _NLP_EVAL[kind]


def check_against_nlp(problem: Problem, config: Config, x, *, jacobians=False) -> CrossCheck:
    """Evaluates the objective and every constraint group with :mod:`jaxavoid.nlp` and CasADi.

    With ``config.between_nodes`` the ``prism`` and ``obstacle`` groups on the JAX side are the
    segment margins of :func:`jaxavoid.nlp.segment_prism_margin` and
    :func:`jaxavoid.nlp.segment_obstacle_margin` on every segment (what :mod:`jaxavoid.solver`
    constrains), else the node margins of :func:`jaxavoid.nlp.constraints`.

    Feasibility of each entry: nlp margin ``>= 0``; CasADi speed/accel ``<= 0``, prism ``>= 1``
    (node form) or ``>= 0`` (segment form), obstacle/height/duration ``>= 0``.

    Args:
      jacobians: also compute the Jacobians of the segment groups with both codes (only with
        ``between_nodes``; see :attr:`CrossCheck.jacobian_nlp`).
    """
    ref, _ = reference_for(problem, config)
    x = np.asarray(x, dtype=np.float64)
    ours = ref.evaluate(problem, x)
    import jax.numpy as jnp

    xj = jnp.asarray(x)
    objective_nlp, margins, segments = _nlp_eval("both")(xj, problem, config)
    theirs = {k: np.asarray(getattr(margins, k), dtype=np.float64) for k in GROUPS}
    between = bool(config.between_nodes)
    if between:
        theirs["prism"] = np.asarray(segments[0], dtype=np.float64)
        theirs["obstacle"] = np.asarray(segments[1], dtype=np.float64)
    feasible_nlp = {k: theirs[k] >= 0 for k in GROUPS}
    feasible_ref = {
        "speed": ours["speed"] <= 0,
        "accel": ours["accel"] <= 0,
        "prism": ours["prism"] >= (0.0 if between else 1.0),
        "height": ours["height"] >= 0,
        "obstacle": ours["obstacle"] >= 0,
        "duration": ours["duration"] >= 0,
    }
    jac_nlp = jac_ref = None
    if jacobians:
        if not between:
            raise InvalidProblemError("config.between_nodes", False,
                                      "jacobians=True compares the segment groups")
        jp, jo = _nlp_eval("jac")(xj, problem, config)
        jac_nlp = {
            "prism": np.array(jp, dtype=np.float64).reshape(-1, x.size),
            "obstacle": np.array(jo, dtype=np.float64).reshape(-1, x.size),
        }
        if config.horizontal_only:  # z entries of x are ignored by nlp.unpack
            for v in jac_nlp.values():
                v[:, 2:-1:3] = 0.0
        jac_ref = ref.jacobian(problem, x)
    return CrossCheck(
        objective_nlp=float(objective_nlp),
        objective_reference=float(ours["f"]),
        nlp=theirs,
        reference={k: ours[k] for k in GROUPS},
        feasible_nlp=feasible_nlp,
        feasible_reference=feasible_ref,
        between_nodes=between,
        jacobian_nlp=jac_nlp,
        jacobian_reference=jac_ref,
    )
