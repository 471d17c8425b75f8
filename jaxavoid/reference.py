"""Reference solver: the NLP of :mod:`jaxavoid.nlp` built in CasADi and solved with IPOPT.

This is the paper's own toolchain (section 2.2, IPOPT on the collocation NLP) and serves as an
independent check of the JAX solver. CasADi is an optional extra and is imported lazily::

    pip install jaxavoid[reference]

The NLP is written in the paper's form, with the signs of Eqs. (8) and (11) corrected:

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
* prisms, Eq. (8): ``max_axis |P - c| / (half + d_cl) >= 1``, either per interior point and
  prism (``prism_form="all"``, ``(nstep - 2) * P`` rows) or the paper's closest-prism selection
  ``min_prism max_axis ... >= 1`` (``"closest"``, ``nstep - 2`` rows). In horizontal-only mode
  only x and y enter the max and a prism counts only where the fixed height lies strictly inside
  its inflated z range (:func:`jaxavoid.nlp._axis_margins`);
* height, Eq. (9): ``0 <= Z <= h_max`` as variable bounds (not in horizontal-only mode);
* obstacles, Eq. (11): ``|P_i - O_k(t_i)|^2 - d_k(t_i)^2 >= 0`` at the interior points,
  ``d_k(t) = d_safety + inflation * sigma_k(t)`` (:func:`jaxavoid.nlp.obstacle_safety`);
* duration: ``tf >= 1e-3 tf_sched`` as a bound.

All problem data are CasADi parameters, so one :class:`IpoptReference` serves every problem of
the same static shape (nstep, horizontal_only, prism_form, P, K, D). Padding prisms and
obstacles (``mask`` False) are multiplied out: their rows are constants that always hold.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from . import nlp
from .problem import Config, Problem

_INSTALL_HINT = (
    "jaxavoid.reference needs CasADi (it ships IPOPT): pip install jaxavoid[reference]"
)
_BIG = 1.0e6  # ratio given to masked prisms in the closest-prism minimum
_EPS = 1e-9  # as nlp._safe_norm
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
      nlp: margins of :func:`jaxavoid.nlp.constraints` per group (numpy, feasible where >= 0).
      reference: the CasADi constraint values per group in the paper's form (see the module
        docstring; ``height`` stacks ``(Z, h_max - Z)`` from the bounds, ``duration`` is
        ``tf - 1e-3 tf_sched``).
      feasible_nlp, feasible_reference: per group, boolean arrays of the same shape: is each
        entry satisfied?
    """

    objective_nlp: float
    objective_reference: float
    nlp: dict
    reference: dict
    feasible_nlp: dict
    feasible_reference: dict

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
    """``(nstep, horizontal_only, prism_form, P, K, D)`` of a problem (the cache key)."""
    P = int(np.shape(problem.room.centers)[0])
    K, _, D = (int(v) for v in np.shape(problem.obstacles.coeffs))
    return (config.nstep, bool(config.horizontal_only), config.prism_form, P, K, D)


def _f64(value, shape, field):
    out = np.asarray(value, dtype=np.float64)
    if out.shape != tuple(shape):
        raise ValueError(
            f"{field} has shape {out.shape}, expected {tuple(shape)} "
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
      config: static configuration (``nstep``, ``horizontal_only``, ``prism_form``; the dtype is
        ignored: CasADi computes in float64).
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
        if config.prism_form == "all":
            cols = [mask * r + (1 - mask) * 2.0 for r, mask in ratios]
            g_prism = ca.vec(ca.horzcat(*cols).T)  # row-major (m, P)
        else:
            g_prism = None
            for r, mask in ratios:
                term = mask * r + (1 - mask) * _BIG
                g_prism = term if g_prism is None else ca.fmin(g_prism, term)

        # Eq. (10)-(11)
        t = tf * s  # (m, 1) interior times
        powers = [t**i for i in range(self.D)]
        cols = []
        for k in range(self.K):
            dist2 = 0
            var = 0
            for a in range(3):
                base = (k * 3 + a) * self.D
                centre = sum(q["coeffs"][base + i] * powers[i] for i in range(self.D))
                dist2 = dist2 + (interior[:, a] - centre) ** 2
                cbase = (k * 3 + a) * self.D * self.D
                for i in range(self.D):
                    for jj in range(self.D):
                        var = var + q["cov"][cbase + i * self.D + jj] * powers[i] * powers[jj]
            sigma = ca.sqrt(ca.fmax(var, 0) + 1e-18) - 1e-9
            dk = q["d_safety"][k] + q["inflation"][k] * sigma
            mask = q["obs_mask"][k]
            cols.append(mask * (dist2 - dk**2) + (1 - mask) * 1.0)
        g_obstacle = ca.vec(ca.horzcat(*cols).T)  # row-major (m, K)

        self.sizes = {
            "speed": n - 1,
            "accel": n,
            "prism": int(g_prism.numel()),
            "obstacle": int(g_obstacle.numel()),
        }
        self._w, self._p, self._f = w, p, f
        self._g = ca.vertcat(g_speed, g_accel, g_prism, g_obstacle)
        inf = np.inf
        self._lbg = np.concatenate(
            [np.full(n - 1, -inf), np.full(n, -inf), np.full(self.sizes["prism"], 1.0),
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
        self._solvers = {}
        self.build_time_s = time.perf_counter() - t0

    # -- layout -------------------------------------------------------------------------------

    def to_casadi(self, x) -> np.ndarray:
        """nlp-layout decision vector to this solver's variables (drops z if horizontal)."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        m = self.config.nstep - 2
        if x.shape != (3 * m + 1,):
            raise ValueError(f"decision vector has {x.size} entries, expected {3 * m + 1}")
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

    def evaluate(self, problem: Problem, x) -> dict:
        """Objective and constraint groups (paper form, see the module docstring) at nlp ``x``."""
        w = self.to_casadi(x)
        out = self.evaluate_fn(w=w, p=self.params.pack(problem))
        res = {k: np.asarray(out[k].full(), dtype=np.float64).reshape(-1) for k in out.keys()}
        res["f"] = float(res["f"][0])
        n = self.config.nstep
        if self.config.prism_form == "all":
            res["prism"] = res["prism"].reshape(n - 2, self.P)
        else:
            res["prism"] = res["prism"].reshape(n - 2, 1)
        res["obstacle"] = res["obstacle"].reshape(n - 2, self.K)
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
        if static_shape(problem, self.config)[3:] != (self.P, self.K, self.D):
            raise ValueError(
                f"problem has (P, K, D) = {static_shape(problem, self.config)[3:]}, this solver "
                f"was built for {(self.P, self.K, self.D)}"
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
    nstep, horizontal, form, P, K, D = key
    ref = IpoptReference(Config(nstep=nstep, horizontal_only=horizontal, prism_form=form), P, K, D)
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


_NLP_EVAL = []


def _nlp_eval():
    """``jit`` of ``(nlp.objective, nlp.constraints)``, created on first use."""
    if not _NLP_EVAL:
        import jax

        def both(x, problem, config):
            return nlp.objective(x, problem, config), nlp.constraints(x, problem, config)

        _NLP_EVAL.append(jax.jit(both, static_argnums=2))
    return _NLP_EVAL[0]


def check_against_nlp(problem: Problem, config: Config, x) -> CrossCheck:
    """Evaluates the objective and every constraint group with :mod:`jaxavoid.nlp` and CasADi.

    Feasibility of each entry: nlp margin ``>= 0``; CasADi speed/accel ``<= 0``, prism ``>= 1``,
    obstacle/height/duration ``>= 0``.
    """
    ref, _ = reference_for(problem, config)
    x = np.asarray(x, dtype=np.float64)
    ours = ref.evaluate(problem, x)
    import jax.numpy as jnp

    xj = jnp.asarray(x)
    objective_nlp, margins = _nlp_eval()(xj, problem, config)
    theirs = {k: np.asarray(getattr(margins, k), dtype=np.float64) for k in GROUPS}
    feasible_nlp = {k: theirs[k] >= 0 for k in GROUPS}
    feasible_ref = {
        "speed": ours["speed"] <= 0,
        "accel": ours["accel"] <= 0,
        "prism": ours["prism"] >= 1,
        "height": ours["height"] >= 0,
        "obstacle": ours["obstacle"] >= 0,
        "duration": ours["duration"] >= 0,
    }
    return CrossCheck(
        objective_nlp=float(objective_nlp),
        objective_reference=float(ours["f"]),
        nlp=theirs,
        reference={k: ours[k] for k in GROUPS},
        feasible_nlp=feasible_nlp,
        feasible_reference=feasible_ref,
    )
