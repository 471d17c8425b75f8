"""Primal-dual interior-point solver of the collocation NLP, jitted and vmappable.

Method (one bounded ``lax.while_loop``):

* constraints ``c(x) >= 0`` (see :mod:`jaxavoid.nlp`) with slacks ``c(x) - s = 0, s >= 0``;
* a positive-definite Gauss-Newton Hessian: the cost Hessian, the convex curvature of the speed
  and acceleration constraints weighted by their multipliers, ``J^T Sigma J`` with
  ``Sigma = lambda / s``, and a small shift. The concave obstacle curvature and the tf curvature
  are dropped, so every Newton system is positive definite and one Cholesky factorisation
  serves both steps of Mehrotra's predictor-corrector;
* the Jacobian exploits the structure: node-local constraints (prisms, height, obstacles) have
  one ``(m_loc, 3)`` block per node plus a tf column, the speed/acceleration rows are a thin
  banded block; ``J^T Sigma J`` is assembled from the blocks;
* the prism constraint is smoothed (a conservative log-sum-exp lower bound) with a length
  tied to the barrier parameter, so it tends to the exact max as the solve converges;
* fraction-to-boundary and a filter-style line search that tests several step lengths at once.

The result is checked by the exact verifier; only a verified plan is ``CONVERGED``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..errors import SolveError
from ..nlp import model as nlp, stencil
from ..nlp.verifier import verify
from ..problem import Config, Problem
from ..validate import check_problem
from .solution import STATUS_MESSAGES, Solution, SolverOptions, Status

_ALPHAS = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.02, 0.005, 0.001)


class _State(NamedTuple):
    x: jnp.ndarray
    s: jnp.ndarray
    lam: jnp.ndarray
    iteration: jnp.ndarray
    kkt: jnp.ndarray
    best_violation: jnp.ndarray
    stall: jnp.ndarray
    done: jnp.ndarray
    status: jnp.ndarray
    alpha: jnp.ndarray
    mu: jnp.ndarray
    acceptable: jnp.ndarray


def _node_fracs(nstep, dtype):
    return jnp.arange(1, nstep - 1, dtype=dtype) / (nstep - 1)


def _all_constraints(x, problem, config, smoothing):
    return stencil.constraint_values(x, problem, config, smoothing)


def _cost_hessian(x, problem, config):
    """Cost Hessian: ``(nstep-2, 3, 3)`` point blocks of the b-term and ``2 a`` in tf."""
    nstep = config.nstep
    positions, _ = nlp.unpack(x, problem, config)
    leg = problem.leg

    def dev2(p):
        d = nlp.horizontal_deviation(p[None], leg)[0]
        return d * d

    blocks = problem.weights.b / nstep * jax.vmap(jax.hessian(dev2))(positions[1:-1])
    if config.horizontal_only:
        blocks = blocks * jnp.array([1.0, 1.0, 0.0], x.dtype)[:, None]
    return blocks, 2.0 * problem.weights.a


def _max_step(v, dv, tau):
    """Largest alpha in (0, 1] with ``v + alpha dv >= (1 - tau) v``."""
    ratio = jnp.where(dv < 0, -tau * v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio))


def _kkt_error(lin, grad, s, lam):
    """Scaled KKT error of ``(x, lambda)``, with the slacks only as an algorithmic device:
    dual residual, true constraint violation ``max(-c, 0)`` and complementarity ``c lambda``."""
    rd = grad - stencil.vjp(lin, lam)
    rp = lin.c - s
    m = s.shape[0]
    sd = jnp.maximum(100.0, jnp.sum(jnp.abs(lam)) / m) / 100.0
    err_d = jnp.max(jnp.abs(rd)) / sd
    err_p = jnp.max(jnp.maximum(-lin.c, 0.0))
    err_c = jnp.max(jnp.maximum(lin.c, 0.0) * lam) / sd
    return jnp.maximum(jnp.maximum(err_d, err_p), err_c), rd, rp


def _smoothing_for(mu, options):
    return options.smoothing * jnp.minimum(1.0, mu / options.mu_init)


def _iterate(problem: Problem, config: Config, options: SolverOptions, x0, s0, lam0):
    dtype = x0.dtype
    m = s0.shape[0]
    alphas = jnp.asarray(_ALPHAS, dtype)

    def cond(state):
        return ~state.done

    def body(state):
        x, s, lam = state.x, state.s, state.lam
        mu = jnp.maximum(jnp.dot(s, lam) / m, options.mu_min)
        smoothing = _smoothing_for(mu, options)
        lin = stencil.linearize(x, problem, config, smoothing)
        grad = jax.grad(nlp.objective)(x, problem, config)
        kkt, rd, rp = _kkt_error(lin, grad, s, lam)
        sigma = lam / s
        cost_nodes, cost_tf = _cost_hessian(x, problem, config)
        kmat = stencil.newton_matrix(
            lin, sigma, lam, x, problem, config, cost_nodes, cost_tf, options.regularization
        )
        # Symmetric diagonal scaling keeps the factorisation accurate when Sigma spans many
        # orders of magnitude (float32 in particular).
        dscale = 1.0 / jnp.sqrt(jnp.diag(kmat))
        scaled = dscale[:, None] * kmat * dscale[None, :]
        eps = jnp.asarray(100.0 * jnp.finfo(dtype).eps, dtype)
        chol = jnp.linalg.cholesky(scaled + eps * jnp.eye(scaled.shape[0], dtype=dtype))

        def solve_dir(rc):
            rhs = -rd - stencil.vjp(lin, rc / s + sigma * rp)
            dx = dscale * jax.scipy.linalg.cho_solve((chol, True), dscale * rhs)
            jdx = stencil.jvp(lin, dx)
            ds = jdx + rp
            dlam = -(rc + lam * ds) / s
            return dx, ds, dlam

        # Predictor (affine scaling).
        dx_a, ds_a, dl_a = solve_dir(s * lam)
        ap = _max_step(s, ds_a, 1.0)
        ad = _max_step(lam, dl_a, 1.0)
        mu_aff = jnp.dot(s + ap * ds_a, lam + ad * dl_a) / m
        centering = jnp.clip((mu_aff / mu) ** 3, 0.0, 1.0)
        mu_t = jnp.maximum(centering * mu, options.mu_min)
        # Corrector.
        dx, ds, dlam = solve_dir(s * lam + ds_a * dl_a - mu_t)
        tau = jnp.maximum(0.99, 1.0 - mu_t)
        ap_max = _max_step(s, ds, tau)
        ad_max = _max_step(lam, dlam, tau)

        def merit_of(ct, xt, st):
            theta = jnp.sum(jnp.abs(ct - st))
            phi = nlp.objective(xt, problem, config) - mu_t * jnp.sum(jnp.log(st))
            return theta, phi

        def merit(xt, st):
            ct = _all_constraints(xt, problem, config, smoothing)
            return (*merit_of(ct, xt, st), ct)

        theta0, phi0 = merit_of(lin.c, x, s)
        steps = alphas * ap_max
        gamma = 1e-5

        def acceptable_step(theta, phi):
            finite = jnp.isfinite(theta) & jnp.isfinite(phi)
            better = (theta <= (1.0 - gamma) * theta0) | (phi <= phi0 - gamma * theta0)
            return finite & better & (theta <= jnp.maximum(1e4, 10.0 * theta0))

        # Backtracking over the fixed list of step lengths, one trial at a time: most
        # iterations accept the first, so this costs one constraint evaluation on average.
        def trial(k):
            a = steps[k]
            return merit(x + a * dx, s + a * ds)

        def search_cond(carry):
            k, ok, _ = carry
            return ~ok & (k < len(_ALPHAS) - 1)

        def search_body(carry):
            k, _, _ = carry
            theta, phi, ct = trial(k + 1)
            return k + 1, acceptable_step(theta, phi), ct

        theta_1, phi_1, c_1 = trial(0)
        first, accepted, c_new = jax.lax.while_loop(
            search_cond, search_body, (jnp.asarray(0), acceptable_step(theta_1, phi_1), c_1)
        )
        alpha = steps[first]
        x_new = x + alpha * dx
        s_new = s + alpha * ds
        lam_new = lam + ad_max * dlam
        lam_new = jnp.maximum(lam_new, jnp.finfo(dtype).tiny)
        # Safeguard: a slack never lags far behind its constraint value.
        s_new = jnp.maximum(s_new, jnp.minimum(c_new, s_new + 10.0 * jnp.abs(ds) + 1.0))
        good = jnp.all(jnp.isfinite(x_new)) & jnp.all(jnp.isfinite(s_new)) & jnp.all(
            jnp.isfinite(lam_new)
        )
        violation = jnp.max(jnp.maximum(-c_new, 0.0))
        progress = violation < 0.99 * state.best_violation
        # Stalled: a violation that matters and no 1 % progress on the best one seen.
        stuck = ~progress & (violation > options.infeasible_violation)
        stall = jnp.where(stuck, state.stall + 1, 0)
        strict = (kkt < options.tol) & (mu <= 10 * options.tol)
        near = (kkt < options.acceptable_tol) & (violation < options.tol)
        acceptable = jnp.where(near, state.acceptable + 1, 0)
        converged = strict | (acceptable >= options.acceptable_iter)
        iteration = state.iteration + 1
        nonfinite = ~good | ~jnp.isfinite(kkt)
        out_of_budget = iteration >= options.max_iter
        stalled = stall >= options.stall_iters
        status = jnp.where(
            converged,
            Status.CONVERGED,
            jnp.where(
                nonfinite,
                Status.NONFINITE,
                jnp.where(
                    stalled | (violation > options.infeasible_violation),
                    Status.INFEASIBLE,
                    Status.ITERATION_LIMIT,
                ),
            ),
        ).astype(jnp.int32)
        done = converged | nonfinite | out_of_budget | stalled
        take = good & ~converged
        return _State(
            x=jnp.where(take, x_new, x),
            s=jnp.where(take, s_new, s),
            lam=jnp.where(take, lam_new, lam),
            iteration=jnp.where(converged, state.iteration, iteration),
            kkt=kkt,
            best_violation=jnp.minimum(state.best_violation, violation),
            stall=stall,
            done=done,
            status=status,
            alpha=jnp.where(accepted, alpha, -alpha),
            mu=mu,
            acceptable=acceptable,
        )

    init = _State(
        x=x0,
        s=s0,
        lam=lam0,
        iteration=jnp.asarray(0, jnp.int32),
        kkt=jnp.asarray(jnp.inf, dtype),
        best_violation=jnp.asarray(jnp.inf, dtype),
        stall=jnp.asarray(0, jnp.int32),
        done=jnp.asarray(False),
        status=jnp.asarray(Status.ITERATION_LIMIT, jnp.int32),
        alpha=jnp.asarray(0.0, dtype),
        mu=jnp.asarray(options.mu_init, dtype),
        acceptable=jnp.asarray(0, jnp.int32),
    )
    return jax.lax.while_loop(cond, body, init)


def _initial_point(problem, config, options, init):
    """Decision vector, slacks and multipliers to start from."""
    dtype = problem.leg.start.dtype
    if init is None:
        x0 = nlp.initial_guess(problem, config)
        x0 = _perturb(x0, problem, config, options.perturbation)
        s0 = lam0 = None
    elif isinstance(init, Solution):
        x0, s0, lam0 = init.x, init.slacks, init.multipliers
    elif isinstance(init, tuple) and len(init) == 2:
        x0 = nlp.pack(jnp.asarray(init[0], dtype), jnp.asarray(init[1], dtype))
        s0 = lam0 = None
    else:
        x0 = jnp.asarray(init, dtype)
        s0 = lam0 = None
    x0 = x0.astype(dtype)
    c0 = _all_constraints(x0, problem, config, options.smoothing)
    if s0 is None:
        s0 = jnp.maximum(c0, 1e-2)
        lam0 = options.mu_init / s0
    else:
        s0 = jnp.maximum(jnp.asarray(s0, dtype), jnp.maximum(c0, 1e-8))
        lam0 = jnp.maximum(jnp.asarray(lam0, dtype), 1e-8)
    return x0, s0, lam0


def _perturb(x, problem, config, amount):
    """Shifts interior points sideways by a small bump so no node sits on an obstacle centre."""
    nstep = config.nstep
    leg = problem.leg
    d = leg.end - leg.start
    horiz = jnp.array([-d[1], d[0], 0.0], x.dtype)
    hn = jnp.linalg.norm(horiz)
    normal = jnp.where(hn > 1e-9, horiz / jnp.where(hn > 1e-9, hn, 1.0), jnp.array([1.0, 0.0, 0.0], x.dtype))
    bump = jnp.sin(jnp.pi * _node_fracs(nstep, x.dtype))
    shift = (amount * bump[:, None] * normal[None]).reshape(-1)
    return x.at[:-1].add(shift)


def _exact_violation(x, problem, config):
    cons = nlp.constraints(x, problem, config)
    worst = [jnp.max(jnp.maximum(-v, 0.0)) for v in cons]
    return functools.reduce(jnp.maximum, worst)


def finish(problem, config, options, state) -> Solution:
    """The :class:`Solution` of a finished solver state (any object with fields ``x, s, lam,
    iteration, status, kkt``): exact verification (only a verified plan stays CONVERGED, a
    failed check is UNVERIFIED, a non-finite plan NONFINITE), objective and node violation."""
    positions, tf = nlp.unpack(state.x, problem, config)
    report = verify(problem, positions, tf, tol=options.verify_tol, rel_tol=options.verify_tol)
    status = jnp.where(
        (state.status == Status.CONVERGED) & ~report.passed, Status.UNVERIFIED, state.status
    )
    status = jnp.where(report.finite, status, Status.NONFINITE).astype(jnp.int32)
    return Solution(
        positions=positions,
        times=nlp.times(tf, config.nstep),
        tf=tf,
        objective=nlp.objective(state.x, problem, config),
        violation=_exact_violation(state.x, problem, config),
        min_prism_clearance=report.min_prism_clearance,
        min_obstacle_clearance=report.min_obstacle_clearance,
        iterations=state.iteration,
        status=status,
        kkt_error=state.kkt,
        x=state.x,
        slacks=state.s,
        multipliers=state.lam,
        report=report,
    )


def _solve(problem, config, options, init):
    x0, s0, lam0 = _initial_point(problem, config, options, init)
    return finish(problem, config, options, _iterate(problem, config, options, x0, s0, lam0))


_solve_jit = jax.jit(_solve, static_argnums=(1, 2))


def solve(
    problem: Problem,
    config: Config,
    options: SolverOptions | None = None,
    init=None,
    *,
    throw: bool = False,
) -> Solution:
    """Solves the avoidance NLP; works under ``jit`` and ``vmap`` (``throw=False`` there).

    Args:
      problem: the dynamic data (a :class:`~jaxavoid.problem.Problem` pytree).
      config: static configuration (nstep, horizontal-only mode, prism form).
      options: solver settings (default: :meth:`SolverOptions.for_dtype` of the problem).
      init: ``None`` (the scheduled straight line, slightly perturbed), a decision vector,
        a ``(positions (nstep, 3), tf)`` pair, or a previous :class:`Solution` (warm start
        with its slacks and multipliers).
      throw: raise :class:`~jaxavoid.errors.SolveError` unless the status is CONVERGED
        (only outside transformations).

    Returns:
      A :class:`~jaxavoid.solution.Solution`.
    """
    if options is None:
        options = SolverOptions.for_dtype(problem.leg.start.dtype)
    check_problem(problem, config)
    sol = _solve_jit(problem, config, options, init)
    if throw:
        status = Status(int(sol.status))
        if status != Status.CONVERGED:
            raise SolveError(
                f"solve ended with status {status.name}: {STATUS_MESSAGES[status]} "
                f"(iterations {int(sol.iterations)}, KKT error {float(sol.kkt_error):.3g}, "
                f"violation {float(sol.violation):.3g}, min obstacle clearance "
                f"{float(sol.min_obstacle_clearance):.3g} m, min prism clearance "
                f"{float(sol.min_prism_clearance):.3g} m)"
            )
    return sol
