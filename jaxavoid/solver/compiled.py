"""``solve``: the interior-point loop compiled once per static configuration and shape, with
derivatives by the implicit function theorem (:mod:`jaxavoid.solver.implicit`)."""

from __future__ import annotations

import jax
import numpy.typing as npt

from ..errors import SolveError
from ..problem import Config, Problem
from ..validate import check_problem
from . import starts
from .implicit import nan_derivative_unless, solved_state
from .interior import finish
from .solution import Solution, SolverOptions, Status


def _solve(
    problem: Problem,
    config: Config,
    options: SolverOptions,
    init_value: Solution | tuple[npt.ArrayLike, npt.ArrayLike] | npt.ArrayLike | None,
) -> Solution:
    sol = finish(solved_state(problem, config, options, init_value))
    return nan_derivative_unless(sol.success, sol, problem)


_solve_jit = jax.jit(_solve, static_argnums=(1, 2))


def cache_size() -> int:
    """Compiled variants of :func:`solve` in this process: a testing and diagnosis hook (a new
    value of a dynamic field must not add one; a new static configuration or shape does)."""
    return _solve_jit._cache_size()


def solve(problem: Problem, config: Config, options: SolverOptions | None = None,
          init: Solution | tuple[npt.ArrayLike, npt.ArrayLike] | npt.ArrayLike | None = None,
          *, throw: bool = False) -> Solution:
    """Solves the avoidance NLP; works under ``jit`` and ``vmap`` (``throw=False`` there), and
    under ``jax.jvp``, ``jax.grad`` and ``jax.vjp`` with respect to every floating field of
    ``problem`` (see :mod:`jaxavoid.solver.implicit`: the derivative of the solution map, NaN
    unless the solve is CONVERGED with a verified plan).

    ``solve`` is ``finish(iterate(init(problem, config, options, init)))``, compiled once per
    static configuration and shape.

    Args:
      problem: the dynamic data (a :class:`~jaxavoid.problem.Problem` pytree).
      config: static configuration (nstep, horizontal-only mode, prism form, candidates).
      options: solver settings (default: :meth:`SolverOptions.for_dtype` of the problem).
      init: see :func:`jaxavoid.solver.init` (it carries no derivative: the solution does not
        depend on the initial guess).
      throw: raise :class:`~jaxavoid.errors.SolveError` unless the status is CONVERGED
        (only outside transformations).

    Returns:
      A :class:`~jaxavoid.solver.solution.Solution`.
    """
    if options is None:
        options = SolverOptions.for_dtype(problem.leg.start.dtype)
    check_problem(problem, config)
    starts.restart_kinds(config, options)
    sol = _solve_jit(problem, config, options, init)
    if throw:
        status = Status(int(sol.status))
        if status != Status.CONVERGED:
            raise SolveError(
                f"solve ended with status {status.name}: {status.message} "
                f"(iterations {int(sol.iterations)}, KKT error {float(sol.kkt_error):.3g}, "
                f"violation {float(sol.violation):.3g}, min obstacle clearance "
                f"{float(sol.min_obstacle_clearance):.3g} m, min prism clearance "
                f"{float(sol.min_prism_clearance):.3g} m)")
    return sol
