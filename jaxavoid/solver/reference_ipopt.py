"""IPOPT on the reference NLP: the per-shape solver object, its cache and the packed result.

:class:`IpoptReference` owns the CasADi graph of one static shape
(:func:`~jaxavoid.solver.reference_nlp.build_nlp`), converts between its variables and the
decision vector of :mod:`jaxavoid.nlp`, evaluates the constraint groups and runs IPOPT, packing
the answer into a :class:`ReferenceSolution` (metres, seconds, float64).
:func:`solve_ipopt` caches one :class:`IpoptReference` per :func:`static_shape`,
:func:`path_shape` and smoothness weight.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import numpy.typing as npt

from ..errors import InvalidProblemError
from ..nlp import model as nlp
from ..problem import Config, Problem
from .reference_nlp import build_nlp, import_casadi, num_casadi_variables

if TYPE_CHECKING:
    import casadi

SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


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


def static_shape(problem: Problem, config: Config) -> tuple:
    """``(nstep, horizontal_only, prism_form, between_nodes, P, K, D)`` of a problem (the cache
    key, with :func:`path_shape` and the smoothness weight)."""
    P = int(np.shape(problem.room.centers)[0])
    K, _, D = (int(v) for v in np.shape(problem.obstacles.coeffs))
    return (config.nstep, bool(config.horizontal_only), config.prism_form,
            bool(config.between_nodes), P, K, D)


def path_shape(problem: Problem) -> tuple[int, int]:
    """``(U, M)``: other UAV path slots and nodes per path of ``problem.paths``, ``(0, 0)``
    without paths."""
    if problem.paths is None:
        return 0, 0
    U, M = (int(v) for v in np.shape(problem.paths.times))
    return U, M


class IpoptReference:
    """The CasADi NLP for one static shape, with all problem data as parameters.

    Args:
      config: static configuration (``nstep``, ``horizontal_only``, ``prism_form``,
        ``between_nodes``; the dtype is ignored: CasADi computes in float64).
      P, K, D: number of (padded) prisms, obstacles and polynomial coefficients per axis.
      U, M: number of other UAV path slots and nodes per path (``problem.paths``; 0 without).

    The symbolic graph is built once, in the constructor; an IPOPT instance is created lazily
    per set of solver options and reused by every later :meth:`solve` with those options.
    """

    def __init__(self, config: Config, P: int, K: int, D: int, U: int = 0, M: int = 0):
        import_casadi()
        t0 = time.perf_counter()
        self.config = config
        self.P, self.K, self.D = int(P), int(K), int(D)
        self.U, self.M = (int(U), int(M)) if int(U) > 0 else (0, 0)
        self.graph = build_nlp(config, self.P, self.K, self.D, self.U, self.M)
        self.params = self.graph.params
        self.horizontal = self.graph.horizontal
        self.nw = num_casadi_variables(config)
        self.rows = self.graph.rows  # points or segments carrying the prism, obstacle, uav rows
        self.sizes = self.graph.sizes
        self.evaluate_fn = self.graph.evaluate_fn
        self._jacobian_fn = None
        self._solvers = {}
        self.build_time_s = time.perf_counter() - t0

    # -- layout -------------------------------------------------------------------------------

    def to_casadi(self, x: npt.ArrayLike) -> np.ndarray:
        """nlp-layout decision vector to this solver's variables (drops z if horizontal)."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        m = self.config.nstep - 2
        if x.shape != (3 * m + 1,):
            raise InvalidProblemError("x", x.size, f"decision vector needs {3 * m + 1} entries")
        if not self.horizontal:
            return x.copy()
        return np.concatenate([x[:-1].reshape(m, 3)[:, :2].reshape(-1), x[-1:]])

    def to_nlp(self, w: npt.ArrayLike,
               problem: Problem) -> tuple[np.ndarray, np.ndarray, np.float64]:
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

    def bounds(self, problem: Problem) -> tuple[np.ndarray, np.ndarray]:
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

    def jacobian(self, problem: Problem, x: npt.ArrayLike) -> dict[str, np.ndarray]:
        """Jacobians of the ``prism``, ``obstacle`` and (with paths) ``uav`` rows at nlp ``x``,
        in the nlp layout: ``(rows, 3 (nstep - 2) + 1)`` per group (z columns zero in
        horizontal-only mode)."""
        ca = import_casadi()
        groups = {"prism": self.graph.g_prism, "obstacle": self.graph.g_obstacle}
        if self.U > 0:
            groups["uav"] = self.graph.g_uav
        if self._jacobian_fn is None:
            self._jacobian_fn = ca.Function(
                "jaxavoid_reference_jac", [self.graph.w, self.graph.p],
                [ca.jacobian(g, self.graph.w) for g in groups.values()],
                ["w", "p"], list(groups),
            )
        out = self._jacobian_fn(w=self.to_casadi(x), p=self.params.pack(problem))
        m = self.config.nstep - 2
        cols = np.arange(3 * m + 1)
        if self.horizontal:
            cols = np.concatenate([cols[:-1].reshape(m, 3)[:, :2].reshape(-1), cols[-1:]])
        res = {}
        for k in groups:
            jac = np.asarray(ca.DM(out[k]).full(), dtype=np.float64)
            full = np.zeros((jac.shape[0], 3 * m + 1))
            full[:, cols] = jac
            res[k] = full
        return res

    def evaluate(self, problem: Problem, x: npt.ArrayLike) -> dict:
        """Objective and constraint groups (see the module docstring) at nlp ``x``.

        ``prism``, ``obstacle`` and ``uav`` have one row per interior point (node form) or per
        segment (``between_nodes``); ``uav`` is ``(rows, U)`` metres, or the inactive constant 1
        in ``(rows, 1)`` without paths (as :func:`jaxavoid.nlp.constraints`).
        """
        w = self.to_casadi(x)
        out = self.evaluate_fn(w=w, p=self.params.pack(problem))
        res = {k: np.asarray(out[k].full(), dtype=np.float64).reshape(-1) for k in out.keys()}
        res["f"] = float(res["f"][0])
        n = self.config.nstep
        res["prism"] = res["prism"].reshape(self.rows, -1)
        res["obstacle"] = res["obstacle"].reshape(self.rows, self.K)
        if self.U > 0:
            res["uav"] = res["uav"].reshape(self.rows, self.U)
        else:
            res["uav"] = np.ones((self.rows, 1))  # no paths: the inactive constant, as nlp
        lbx, ubx = self.bounds(problem)
        if self.horizontal:
            res["height"] = np.ones((n - 2, 2))  # no height rows: Z is fixed
        else:
            z = w[2 : 3 * (n - 2) : 3]
            res["height"] = np.stack([z - lbx[2 : 3 * (n - 2) : 3], ubx[2 : 3 * (n - 2) : 3] - z],
                                     axis=-1)
        res["duration"] = np.array([w[-1] - lbx[-1]])
        return res

    def solver(self, *, max_iter: int = 3000, tol: float = 1e-8, print_level: int = 0,
               linear_solver: str = "mumps", warm: bool = False,
               max_wall_time: float | None = None) -> tuple[casadi.Function, float]:
        """The IPOPT instance for these options, created on first use. Returns (solver, secs).

        ``max_wall_time`` (s) stops IPOPT with ``Maximum_WallTime_Exceeded``; None: no limit.
        """
        key = (int(max_iter), float(tol), int(print_level), str(linear_solver), bool(warm),
               max_wall_time)
        if key in self._solvers:
            return self._solvers[key], 0.0
        ca = import_casadi()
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
        if max_wall_time is not None:
            opts["ipopt.max_wall_time"] = float(max_wall_time)
        if warm:
            opts.update({
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": 1e-6,
                "ipopt.warm_start_slack_bound_push": 1e-6,
                "ipopt.warm_start_mult_bound_push": 1e-6,
                "ipopt.mu_init": 1e-4,
            })
        nlp_dict = {"x": self.graph.w, "p": self.graph.p, "f": self.graph.f, "g": self.graph.g}
        solver = ca.nlpsol("jaxavoid_ipopt", "ipopt", nlp_dict, opts)
        self._solvers[key] = solver
        return solver, time.perf_counter() - t0

    def solve(self, problem: Problem, init: npt.ArrayLike | None = None, *,
              max_iter: int = 3000, tol: float = 1e-8, print_level: int = 0,
              linear_solver: str = "mumps", warm: ReferenceSolution | None = None,
              max_wall_time: float | None = None) -> ReferenceSolution:
        """Solves ``problem`` (whose static shape must match) with IPOPT.

        Args:
          init: decision vector in the nlp layout; default the scheduled straight line at
            ``tf_sched`` (:func:`jaxavoid.nlp.initial_guess`), or ``warm.x`` when warm is given.
          warm: a :class:`ReferenceSolution` of a problem of the same shape: its multipliers
            warm-start IPOPT (``warm_start_init_point``).
          max_wall_time: seconds after which IPOPT stops (``Maximum_WallTime_Exceeded``); None:
            no limit.
        """
        if static_shape(problem, self.config)[-3:] != (self.P, self.K, self.D):
            raise InvalidProblemError(
                "problem (P, K, D)", static_shape(problem, self.config)[-3:],
                f"this solver was built for {(self.P, self.K, self.D)}"
            )
        if path_shape(problem) != (self.U, self.M):
            raise InvalidProblemError(
                "problem.paths (U, M)", path_shape(problem),
                f"this solver was built for {(self.U, self.M)} (U = 0: no paths)"
            )
        if init is None:
            init = warm.x if warm is not None else nlp.initial_guess(problem, self.config)
        w0 = self.to_casadi(init)
        solver, build = self.solver(max_iter=max_iter, tol=tol, print_level=print_level,
                                    linear_solver=linear_solver, warm=warm is not None,
                                    max_wall_time=max_wall_time)
        lbx, ubx = self.bounds(problem)
        args = dict(x0=w0, p=self.params.pack(problem), lbx=lbx, ubx=ubx, lbg=self.graph.lbg,
                    ubg=self.graph.ubg)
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
    shape = static_shape(problem, config)
    U, M = path_shape(problem)
    key = (*shape, U, M, float(config.smoothness))  # the smoothness term changes the graph
    ref = _CACHE.get(key)
    if ref is not None:
        return ref, 0.0
    nstep, horizontal, form, between, P, K, D = shape
    ref = IpoptReference(
        Config(nstep=nstep, horizontal_only=horizontal, prism_form=form, between_nodes=between,
               smoothness=float(config.smoothness)),
        P, K, D, U, M,
    )
    _CACHE[key] = ref
    return ref, ref.build_time_s


def clear_cache() -> None:
    """Forgets every cached :class:`IpoptReference`."""
    _CACHE.clear()


def solve_ipopt(problem: Problem, config: Config, init: npt.ArrayLike | None = None, *,
                max_iter: int = 3000, tol: float = 1e-8, print_level: int = 0,
                linear_solver: str = "mumps", warm: ReferenceSolution | None = None,
                max_wall_time: float | None = None) -> ReferenceSolution:
    """Solves the NLP of :mod:`jaxavoid.nlp` with IPOPT through CasADi.

    The symbolic NLP is cached per static shape (:func:`static_shape`, :func:`path_shape`) and
    the IPOPT instance per option set, so repeated calls rebuild nothing. See
    :meth:`IpoptReference.solve`.
    """
    ref, build = reference_for(problem, config)
    sol = ref.solve(problem, init, max_iter=max_iter, tol=tol, print_level=print_level,
                    linear_solver=linear_solver, warm=warm, max_wall_time=max_wall_time)
    return sol._replace(build_time_s=build + sol.build_time_s)

