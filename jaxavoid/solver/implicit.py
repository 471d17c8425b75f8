"""Derivatives of a solve by the implicit function theorem: ``jax.jvp``, ``jax.grad`` and
``jax.vjp`` of :func:`jaxavoid.solve` with respect to every floating field of the
:class:`~jaxavoid.problem.Problem`.

The solver ends at an iterate ``x`` with slacks ``s``, multipliers ``lambda`` and elastic pairs
``(v, w)`` that satisfy the perturbed KKT conditions of the NLP at its last barrier parameter
``mu`` (at most ``options.mu_min`` a few steps from the end):
``grad f(x, p) - J(x, p)^T lambda = 0``, ``c(x, p) - s + v = 0``, ``s lambda = mu``,
``v w = mu``. Differentiating them at fixed ``mu`` and eliminating the row variables gives

    (H + J^T Sigma J) dx = -(L_xp dp + J^T Sigma c_p dp),

where ``H`` is the exact Hessian of the Lagrangian ``f - lambda . c`` in ``x``, ``L_xp dp`` and
``c_p dp`` are the derivatives of its gradient and of the constraints along the input tangent
``dp`` at fixed ``x``, and ``Sigma = 1 / (s / lambda + v / w)`` row by row, the weights of
the solver's own Newton matrix. The products with ``H`` are forward-mode derivatives of the
Lagrangian's gradient through the stencil's hand-derived Jacobians, those with ``J`` the
stencil Jacobians. The matrix
need not be positive definite (the concave curvature of an obstacle's distance makes it
indefinite on some solutions), so the system is solved by GMRES, left-preconditioned with the
solver's banded Gauss-Newton factorisation (:func:`jaxavoid.solver.interior.newton_factor`):
its ``J^T Sigma J`` part is exact, so the preconditioned matrix is the identity plus the
curvature the Gauss-Newton matrix leaves out, and a few Krylov steps solve it. The cost grows
with ``nstep`` like a few solver iterations. The solve is a ``custom_linear_solve``, so reverse
mode transposes it with the same factorisation.

Assumptions and degenerate rows. This is the derivative of the solution map where the solution
is a strict local minimiser with linearly independent active constraint gradients (LICQ),
strict complementarity and the second-order sufficient condition. Then ``Sigma`` is large on
the active rows (they act as equalities) and vanishes on the inactive ones, and the result is
the exact KKT sensitivity up to an error of order ``mu`` (1e-11 by default). A weakly active
row (``lambda`` and ``s`` both of order ``sqrt(mu)``) gets an intermediate weight: the
derivative is then the barrier problem's, between the two one-sided derivatives of the
active-set change, where a finite difference sees a kink. The prism rows are differentiated in
their smoothed form at the solve's final smoothing length (``options.min_smoothing``). Where
the path is not unique (``b = 0`` leaves the points free wherever no constraint binds), the
positions' derivative is one of many; ``tf`` and the objective are unaffected.

A derivative is NaN, never a silent number, where the solve did not end CONVERGED with a
verified plan (:func:`nan_derivative_unless` on the
:class:`~jaxavoid.solver.solution.Solution`).
Integer and bool fields (masks, flags) have no derivative: use ``jax.grad(...,
allow_int=True)`` or differentiate a function of the floating fields.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..nlp import model, stencil
from ..problem import Config, Problem
from . import interior
from .solution import SolverOptions
from .state import State


def _is_float(value: Any) -> bool:
    return jnp.issubdtype(jnp.asarray(value).dtype, jnp.inexact)


@jax.custom_jvp
def nan_derivative_unless(ok: jax.Array, outputs: Any, inputs: Any) -> Any:
    """``outputs`` itself, with derivatives NaN where ``ok`` (a bool scalar) is False: every
    floating output's tangent in forward mode, and every floating input's cotangent in reverse
    mode (a plain product by NaN would leave a zero where an input does not reach the output,
    such as a prism the plan never came near)."""
    del ok, inputs
    return outputs


@nan_derivative_unless.defjvp
def _nan_derivative_unless_jvp(primals, tangents):
    ok, outputs, inputs = primals
    _, doutputs, dinputs = tangents
    poison = jnp.where(ok, 0.0, jnp.nan)
    reach = sum(jnp.sum(d) for v, d in zip(jax.tree_util.tree_leaves(inputs),
                                           jax.tree_util.tree_leaves(dinputs), strict=True)
                if _is_float(v))

    def mask(value, tangent):
        if not _is_float(value):
            return tangent
        return (tangent * jnp.where(ok, 1.0, jnp.nan) + poison * reach).astype(tangent.dtype)

    return outputs, jax.tree_util.tree_map(mask, outputs, doutputs)


def _zero_tangent(value):
    value = jnp.asarray(value)
    if jnp.issubdtype(value.dtype, jnp.inexact):
        return jnp.zeros_like(value)
    return np.zeros(value.shape, jax.dtypes.float0)


@functools.partial(jax.custom_jvp, nondiff_argnums=(1, 2))
def solved_state(problem: Problem, config: Config, options: SolverOptions,
                 init_value: Any) -> State:
    """``iterate(init(problem, config, options, init_value))`` with implicit derivatives: the
    tangent of the final state's ``x`` is :func:`solution_tangent`, that of its ``problem`` the
    input's, and every other field's zero (the initial guess has none)."""
    return interior.iterate(interior.init(problem, config, options, init_value))


@solved_state.defjvp
def _solved_state_jvp(config, options, primals, tangents):
    problem, init_value = primals
    dproblem, _ = tangents
    state = solved_state(problem, config, options, init_value)
    tangent = jax.tree_util.tree_map(_zero_tangent, state)
    return state, tangent.replace(problem=dproblem, x=solution_tangent(state, dproblem))


def _rows(state: State) -> tuple[jax.Array, jax.Array]:
    """Flat multipliers ``lambda (M,)`` and condensed weights ``Sigma (M,)`` of a final state."""
    problem, config, options = state.problem, state.config, state.options
    ef = interior.elastic_mask(problem, config, options, state.x.dtype)
    s = stencil.flatten(state.slacks)
    lam = stencil.flatten(state.multipliers)
    v = stencil.flatten(state.elastic)
    w = jnp.where(ef > 0, stencil.flatten(state.elastic_duals), 1.0)
    return lam, 1.0 / (s / lam + ef * v / w)


def solution_tangent(state: State, dproblem: Problem) -> jax.Array:
    """``dx (nvar,)``: the derivative of the solution's decision vector along the input tangent
    ``dproblem`` (a Problem of tangents, linear in it) at a final ``state``, meaningful where
    the state is CONVERGED (:func:`nan_derivative_unless` masks the others)."""
    problem, config, options = state.problem, state.config, state.options
    x, cand = state.x, state.candidates
    smoothing = interior.smoothing_length(state.mu, options)
    lam, sigma = _rows(state)
    spec = stencil.problem_kinds(problem, config)

    def kkt_rows(xv, p):
        # The Lagrangian's gradient through the stencil's hand-derived Jacobians, and the
        # constraints; their forward-mode derivatives give H dx, L_xp dp and c_p dp.
        lin_v = stencil.linearize(xv, p, config, smoothing, cand)
        grad = jax.grad(model.objective)(xv, p, config)
        return (grad - stencil.vjp(lin_v, stencil.unflatten(lam, spec), p, config),
                stencil.flatten({k: g.c for k, g in lin_v.items()}))

    lin = stencil.linearize(x, problem, config, smoothing, cand)
    _, hessian = jax.linearize(lambda z: kkt_rows(z, problem)[0], x)

    def jt(rows):
        return stencil.vjp(lin, stencil.unflatten(rows, spec), problem, config)

    def matvec(dx):
        return hessian(dx) + jt(sigma * stencil.flatten(stencil.jvp(lin, dx, problem, config)))

    fac, d, dt = interior.newton_factor(lin, stencil.unflatten(sigma, spec),
                                        stencil.unflatten(lam, spec), x, problem, config,
                                        options)
    _, (g_p, c_p) = jax.jvp(lambda p: kkt_rows(x, p), (problem,), (dproblem,))

    def precondition(r):
        return interior.newton_solve(fac, d, dt, r, config)

    def left_preconditioned_gmres(mv, b):
        # JAX's gmres compares the preconditioned residual with a tolerance relative to the
        # unpreconditioned right-hand side; preconditioning the system itself keeps both in
        # one norm. Its tolerance is computed from b inside this solve, so the solve is linear
        # in b as custom_linear_solve's transpose needs.
        return jax.scipy.sparse.linalg.gmres(
            lambda v: precondition(mv(v)), precondition(b), tol=options.sensitivity_tol,
            atol=0.0, restart=options.sensitivity_iter, maxiter=2)[0]

    return jax.lax.custom_linear_solve(matvec, -(g_p + jt(sigma * c_p)),
                                       solve=left_preconditioned_gmres, symmetric=True)
