"""Primal-dual interior-point solver of the collocation NLP as ``init / step / terminate /
finish`` over a :class:`~jaxavoid.solver.state.State` pytree; :func:`iterate` is the loop and
:func:`jaxavoid.solver.compiled.solve` its compiled, differentiable form.

Method, per :func:`step`:

* constraints ``c(x) >= 0`` (:mod:`jaxavoid.nlp.stencil`, a row vector ``{kind: (m, R)}``)
  with slacks, ``c(x) - s + v = 0``, ``s >= 0``; with ``options.elastic_penalty > 0`` the
  prism and obstacle rows carry an l1-elastic variable ``v >= 0`` (an elastic mode: a start
  inside a prism or a safety sphere moves out; ``v`` vanishes at a solution of the original
  NLP, and a solve that cannot drive it to zero keeps a violation and ends INFEASIBLE);
* prisms from the broad phase (:mod:`jaxavoid.nlp.broadphase`): each segment is constrained
  against its nearest ``config.candidate_prisms`` prisms, chosen again at every step;
* a positive-definite Gauss-Newton Newton matrix, block-pentadiagonal over the interior points
  with a tf border (:class:`~jaxavoid.nlp.stencil.Band`): cost Hessian, the convex curvature
  of the speed and acceleration rows, ``J^T Sigma J`` assembled from the stencil Jacobians by
  shifted slices, a proximal shift; symmetric diagonal scaling; block Cholesky by a scan
  (:mod:`jaxavoid.solver.banded`), no dense matrix;
* Mehrotra predictor-corrector on one factorisation, fraction-to-boundary, and a backtracking
  filter-style line search in a bounded ``while_loop``;
* the prism smoothing length shrinks with the barrier parameter.

Stopping (:func:`terminate`): CONVERGED at the strict or the acceptable KKT level, or at
``options.stagnation_tol`` once a feasible start stops making progress (and only when every
prism the broad phase left out is clear of the path), NONFINITE, INFEASIBLE after
``options.stall_iters`` steps without progress on a violation that matters, ITERATION_LIMIT
when the budget is spent or a feasible start stagnates (``options.stagnation_iters``).
A start that ends INFEASIBLE or NONFINITE restarts from the next of ``options.restart_seeds``
(:mod:`jaxavoid.solver.starts`: detours left, right and over, then wider and slower ones),
exactly as a solve from that seed would, with its own iteration budget.
:func:`finish` checks the plan with the exact verifier: only a verified plan stays CONVERGED.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from ..errors import InvalidProblemError
from ..nlp import broadphase, model, seeds, stencil
from ..nlp.verifier import verify
from ..problem import Config, Problem
from . import banded, starts
from .solution import Solution, SolverOptions, Status
from .starts import Flat
from .state import State, where

_ALPHAS = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.02, 0.005, 0.001)

# ----------------------------------------------------------------------------- row vectors


def elastic_rows(problem: Problem, config: Config, options: SolverOptions) -> dict[str, bool]:
    """``{kind: bool}`` (static): the kinds whose rows carry an elastic variable."""
    on = options.elastic_penalty > 0
    return {name: kind.geometric and on
            for name, kind in stencil.problem_kinds(problem, config).items()}


def elastic_mask(problem: Problem, config: Config, options: SolverOptions,
                  dtype: npt.DTypeLike) -> np.ndarray:
    """``(M,)`` static (a constant under ``jit``): 1 on the rows of the kinds of
    :func:`elastic_rows`, 0 elsewhere, in the flat layout (kinds in sorted order)."""
    spec = stencil.problem_kinds(problem, config)
    elastic = elastic_rows(problem, config, options)
    return np.concatenate([np.full(spec[k].size * spec[k].rows, float(elastic[k]), dtype)
                           for k in sorted(spec)])


def smoothing_length(mu: jax.Array, options: SolverOptions) -> jax.Array:
    """Prism smoothing length at barrier parameter ``mu``, metres."""
    return jnp.maximum(options.smoothing * jnp.minimum(1.0, mu / options.mu_init),
                       options.min_smoothing)


def _candidates(x: jax.Array, problem: Problem, config: Config) -> jax.Array | None:
    if not broadphase.enabled(config, problem.room.centers.shape[0]):
        return None
    positions, _ = model.unpack(x, problem, config)
    return broadphase.select(positions, problem.room, config)


# ----------------------------------------------------------------------------- init


def _initial_x(
    problem: Problem,
    config: Config,
    options: SolverOptions,
    init: Solution | tuple[npt.ArrayLike, npt.ArrayLike] | npt.ArrayLike | None,
) -> jax.Array:
    dtype = problem.leg.start.dtype
    if init is None:
        return seeds.seed(problem, config, "line", perturbation=options.perturbation)
    if isinstance(init, Solution):
        return jnp.asarray(init.x, dtype)
    if isinstance(init, tuple) and len(init) == 2:
        return model.pack(jnp.asarray(init[0], dtype), jnp.asarray(init[1], dtype))
    return jnp.asarray(init, dtype)


def init(
    problem: Problem,
    config: Config,
    options: SolverOptions | None = None,
    init: Solution | tuple[npt.ArrayLike, npt.ArrayLike] | npt.ArrayLike | None = None,
) -> State:
    """The state before the first step.

    Args:
      init: ``None`` (the ``line`` seed of :mod:`jaxavoid.nlp.seeds`: the scheduled straight
        line, bent around the prisms it passes through and timed within the limits), a
        decision vector ``(3 (nstep - 2) + 1,)``, a ``(positions (nstep, 3) metres, tf
        seconds)`` pair, or a previous :class:`Solution` of the same problem shapes (warm
        start with its slacks and multipliers).
    """
    if options is None:
        options = SolverOptions.for_dtype(problem.leg.start.dtype)
    x0 = _initial_x(problem, config, options, init)
    dtype = x0.dtype
    cand = _candidates(x0, problem, config)
    c0 = stencil.values(x0, problem, config, options.smoothing, cand)
    elastic = {k: float(on) for k, on in elastic_rows(problem, config, options).items()}
    mu0 = jnp.asarray(options.mu_init, dtype)
    start = {k: starts.row_start(c0[k], mu0, elastic[k], options) for k in c0}
    s0 = {k: v[0] for k, v in start.items()}
    l0 = {k: v[1] for k, v in start.items()}
    if isinstance(init, Solution):
        if jax.tree_util.tree_structure(init.slacks) != jax.tree_util.tree_structure(c0):
            raise InvalidProblemError("init.slacks", jax.tree_util.tree_structure(init.slacks),
                                      "must come from a solve of the same problem shapes")
        s_old, l_old = dict(init.slacks), dict(init.multipliers)
        if cand is not None and init.candidates is not None:
            s_old["prism"], _ = broadphase.carry_rows(init.candidates, cand, s_old["prism"],
                                                      s0["prism"])
            l_old["prism"], _ = broadphase.carry_rows(init.candidates, cand, l_old["prism"],
                                                      l0["prism"])
        s0 = stencil.rows_map(
            lambda s, c: jnp.maximum(jnp.asarray(s, dtype), jnp.maximum(c, 1e-8)), s_old, c0)
        l0 = stencil.rows_map(lambda v: jnp.maximum(jnp.asarray(v, dtype), 1e-8), l_old)
        mu0 = jnp.maximum(jnp.sum(stencil.flatten(s0) * stencil.flatten(l0)) / stencil.count(
            stencil.problem_kinds(problem, config)), options.mu_min)
    pairs = {k: starts.elastic_start(c0[k], s0[k], l0[k], mu0, elastic[k], options) for k in c0}
    v0 = {k: p[0] for k, p in pairs.items()}
    w0 = {k: p[1] for k, p in pairs.items()}
    f = functools.partial(jnp.asarray, dtype=dtype)
    return State(
        problem=problem, x=x0, slacks=s0, multipliers=l0, elastic=v0, elastic_duals=w0,
        candidates=cand, restarts=starts.restart_seeds(problem, config, options), mu=f(mu0),
        kkt=f(jnp.inf), violation=f(jnp.inf), best_violation=f(jnp.inf),
        stall=jnp.asarray(0, jnp.int32), best_kkt=f(jnp.inf),
        stagnant=jnp.asarray(0, jnp.int32), acceptable=jnp.asarray(0, jnp.int32),
        iteration=jnp.asarray(0, jnp.int32), start=jnp.asarray(0, jnp.int32),
        start_iteration=jnp.asarray(0, jnp.int32), fresh=jnp.asarray(False),
        step_size=f(0.0), trials=jnp.asarray(0, jnp.int32),
        status=jnp.asarray(Status.ITERATION_LIMIT, jnp.int32), done=jnp.asarray(False),
        config=config, options=options)


# ----------------------------------------------------------------------------- linear algebra


def _max_step(v: Flat, dv: Flat, tau: float | jax.Array) -> jax.Array:
    """Largest alpha in (0, 1] with ``v + alpha dv >= (1 - tau) v``, over a flat row vector."""
    ratio = jnp.where(dv < 0, -tau * v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio))


def newton_factor(lin: dict[str, stencil.Group], sigma: dict[str, jax.Array],
                  lam: dict[str, jax.Array], x: jax.Array, problem: Problem, config: Config,
                  options: SolverOptions) -> tuple[banded.Factor, jax.Array, jax.Array]:
    """The Newton matrix of a step, scaled and factorised: ``(factor, d (nb, bs), dt ())``.

    The band (:func:`jaxavoid.nlp.stencil.gauss_newton_band` of ``sigma``, the difference rows'
    curvature weighted by ``lam``, the cost Hessian, ``options.regularization``) is scaled
    symmetrically to a unit diagonal (``d`` for the points, ``dt`` for tf) and factorised by
    :func:`jaxavoid.solver.banded.factor`. Public as a stage of the per-stage profile.
    """
    with jax.named_scope("band"):
        band = stencil.gauss_newton_band(lin, sigma, problem, config)
        band = stencil.difference_curvature(band, lam, x, problem, config)
        band = stencil.cost_hessian_band(band, x, problem, config)
    bs = 2 if config.horizontal_only else 3
    diag, sub1, sub2 = band.diag[..., :bs, :bs], band.sub1[..., :bs, :bs], band.sub2[..., :bs, :bs]
    border = band.border[..., :bs]
    reg = options.regularization
    eye = jnp.eye(bs, dtype=x.dtype)
    diag = diag + reg * eye
    corner = band.corner + reg
    d = 1.0 / jnp.sqrt(jnp.diagonal(diag, axis1=-2, axis2=-1))  # (nb, bs)
    dt = 1.0 / jnp.sqrt(corner)
    prev1 = jnp.concatenate([jnp.ones_like(d[:1]), d[:-1]], 0)
    prev2 = jnp.concatenate([jnp.ones_like(d[:2]), d[:-2]], 0)
    eps = 100.0 * jnp.finfo(x.dtype).eps
    fac = banded.factor(d[:, :, None] * diag * d[:, None, :] + eps * eye,
                        d[:, :, None] * sub1 * prev1[:, None, :],
                        d[:, :, None] * sub2 * prev2[:, None, :],
                        d * border * dt, corner * dt * dt + eps)
    return fac, d, dt


def newton_solve(fac: banded.Factor, d: jax.Array, dt: jax.Array, rhs: jax.Array,
                 config: Config) -> jax.Array:
    """Solves the Newton system of :func:`newton_factor` for a right-hand side ``(nvar,)``;
    returns the step ``(nvar,)`` in the decision-vector layout (z steps zero in
    horizontal-only mode)."""
    nb, bs = d.shape
    pts = rhs[:-1].reshape(nb, 3)[:, :bs]
    scaled = jnp.concatenate([(pts * d).reshape(-1), (rhs[-1] * dt)[None]])
    sol = banded.solve(fac, scaled)
    dp = sol[:-1].reshape(nb, bs) * d
    if config.horizontal_only:
        dp = jnp.concatenate([dp, jnp.zeros_like(dp[:, :1])], 1)
    return jnp.concatenate([dp.reshape(-1), (sol[-1] * dt)[None]])


# ----------------------------------------------------------------------------- the step


def _refresh_candidates(state: State) -> tuple[State, jax.Array | None, jax.Array]:
    """Broad phase at the current iterate. Rows that keep their prism keep their slack,
    multiplier and elastic pair; returns the moved state, the ``(k, R)`` mask of new rows
    (None without a broad phase) and whether every left-out prism is clear of the path."""
    problem, config = state.problem, state.config
    if not broadphase.enabled(config, problem.room.centers.shape[0]):
        return state, None, jnp.asarray(True)
    positions, _ = model.unpack(state.x, problem, config)
    cand, clearance = broadphase.select_with_clearance(positions, problem.room, config)
    moved = {}
    for field in ("slacks", "multipliers", "elastic", "elastic_duals"):
        rows = getattr(state, field)
        prism, carried = broadphase.carry_rows(state.candidates, cand, rows["prism"],
                                               rows["prism"])
        moved[field] = {**rows, "prism": prism}
    return state.replace(candidates=cand, **moved), ~carried, clearance > 0.0


def step(state: State) -> State:
    """One interior-point iteration (a no-op once ``state.done``). Its row vectors are flat
    ``(M,)`` arrays, split into kinds only for the stencil's products and the new state."""
    problem, config, options = state.problem, state.config, state.options
    state0 = state
    with jax.named_scope("broad_phase"):
        state, fresh, clear = _refresh_candidates(state)
    cand = state.candidates
    spec = stencil.problem_kinds(problem, config)
    ef = elastic_mask(problem, config, options, state.x.dtype)
    rho = jnp.asarray(options.elastic_penalty, state.x.dtype)
    m_total = ef.size + int(np.count_nonzero(ef))

    def unflat(rows):
        return stencil.unflatten(rows, spec)

    def average_complementarity(s, lam, v, w):
        return jnp.sum(s * lam + ef * v * w) / m_total

    mu_start = jnp.where(state.fresh, options.mu_init,
                         jnp.maximum(average_complementarity(*starts.flat_rows(state)),
                                     options.mu_min))
    smoothing = smoothing_length(mu_start, options)
    with jax.named_scope("linearize"):
        lin = stencil.linearize(state.x, problem, config, smoothing, cand)
    x, c = state.x, stencil.flatten({k: g.c for k, g in lin.items()})
    with jax.named_scope("start_rows"):
        s, lam, v, w = starts.start_rows(state, lin, fresh, mu_start, ef)
    mu = jnp.maximum(average_complementarity(s, lam, v, w), options.mu_min)
    grad = jax.grad(model.objective)(x, problem, config)
    rd = grad - stencil.vjp(lin, unflat(lam), problem, config)
    rv = ef * (rho - lam - w)
    rp = c - s + ef * v
    sd = jnp.maximum(100.0, jnp.sum(jnp.abs(lam)) / stencil.count(spec)) / 100.0
    violation = jnp.max(jnp.maximum(-c, 0.0))
    comp = jnp.max(jnp.maximum(jnp.maximum(c, 0.0) * lam, ef * v * w))
    kkt = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(rd)), jnp.max(jnp.abs(rv))) / sd,
                      jnp.maximum(violation, comp / sd))
    w_safe = jnp.where(ef > 0, w, 1.0)
    v_safe = jnp.where(ef > 0, v, 1.0)
    sigma = 1.0 / (s / lam + ef * v / w_safe)
    with jax.named_scope("newton_factor"):
        fac, dsc, dtsc = newton_factor(lin, unflat(sigma), unflat(lam), x, problem, config,
                                       options)

    def direction(rc_s, rc_v):
        q = rp + rc_s / lam - ef * (rc_v + v * rv) / w_safe
        with jax.named_scope("vjp"):
            rhs = -rd - stencil.vjp(lin, unflat(sigma * q), problem, config)
        with jax.named_scope("newton_solve"):
            dx = newton_solve(fac, dsc, dtsc, rhs, config)
        with jax.named_scope("jvp"):
            jdx = stencil.flatten(stencil.jvp(lin, dx, problem, config))
        dlam = -sigma * (q + jdx)
        ds = -(rc_s + s * dlam) / lam
        dw = ef * (rv - dlam)
        dv = -ef * (rc_v + v * dw) / w_safe
        return dx, ds, dlam, dv, dw

    def step_bounds(d, tau):
        _, ds, dlam, dv, dw = d
        primal = jnp.minimum(_max_step(s, ds, tau), _max_step(v_safe, dv, tau))
        dual = jnp.minimum(_max_step(lam, dlam, tau), _max_step(w_safe, dw, tau))
        return primal, dual

    # After a poor step at an infeasible iterate, the barrier is not allowed to collapse below
    # a fraction of the infeasibility (iterates that hug the bounds stall there otherwise).
    poor = ((jnp.abs(state.step_size) < 0.05) & (violation > options.tol)
            & (state.iteration > state.start_iteration))
    mu_floor = jnp.where(poor, jnp.maximum(jnp.minimum(violation, 1.0), options.mu_min),
                         options.mu_min)

    # Mehrotra: the predictor (affine scaling) sets the centering and the second-order term of
    # the corrector; both solve with the same factorisation (a loop of two, compiled once).
    def predictor_corrector(i, carry):
        rc_s, rc_v, mu_t, _ = carry
        d = direction(rc_s, rc_v)
        _, ds_a, dl_a, dv_a, dw_a = d
        ap, ad = step_bounds(d, 1.0)
        mu_aff = average_complementarity(s + ap * ds_a, lam + ad * dl_a, v + ap * dv_a,
                                         w + ad * dw_a)
        mu_c = jnp.maximum(jnp.clip((mu_aff / mu) ** 3, 0.0, 1.0) * mu, mu_floor)
        predictor = i == 0
        next_s = jnp.where(predictor, s * lam + ds_a * dl_a - mu_c, rc_s)
        next_v = jnp.where(predictor, ef * (v * w + dv_a * dw_a - mu_c), rc_v)
        return next_s, next_v, jnp.where(predictor, mu_c, mu_t), d

    zeros = (jnp.zeros_like(x),) + (jnp.zeros_like(s),) * 4
    with jax.named_scope("predictor_corrector"):
        _, _, mu_t, d = jax.lax.fori_loop(0, 2, predictor_corrector,
                                          (s * lam, ef * v * w, mu, zeros))
        ap_max, ad_max = step_bounds(d, jnp.maximum(0.99, 1.0 - mu_t))
    dx, ds, _, dv, _ = d
    with jax.named_scope("line_search"):
        accepted, alpha, c_new, trials = _line_search(
            state, x, s, v, c, dx, ds, dv, ap_max, mu_t, smoothing, ef, rho, m_total)
    with jax.named_scope("advance"):
        return _advance(state0, state, accepted, alpha, trials, c_new, (s, lam, v, w), d,
                        ad_max, (kkt, mu, violation, clear), ef)


def _merit(ct: Flat, xt: jax.Array, st: Flat, vt: Flat, ef: np.ndarray, rho: jax.Array,
           mu_t: jax.Array, problem: Problem, config: Config) -> tuple[jax.Array, jax.Array]:
    """Infeasibility ``theta = sum |c - s + v|`` and the barrier function ``phi``, of flat row
    vectors ``(M,)`` (``ef`` the elastic mask)."""
    theta = jnp.sum(jnp.abs(ct - st + ef * vt))
    barrier = jnp.sum(jnp.log(st) + ef * jnp.log(jnp.where(ef > 0, vt, 1.0)))
    phi = model.objective(xt, problem, config) + rho * jnp.sum(ef * vt) - mu_t * barrier
    return theta, phi


def _line_search(state: State, x: jax.Array, s: Flat, v: Flat, c: Flat, dx: jax.Array,
                 ds: Flat, dv: Flat, ap_max: jax.Array, mu_t: jax.Array, smoothing: jax.Array,
                 ef: np.ndarray, rho: jax.Array,
                 m_total: int) -> tuple[jax.Array, jax.Array, Flat, jax.Array]:
    """Backtracking over a fixed list of step lengths, one trial at a time (most steps accept
    the first): accept when the infeasibility or the barrier function drops enough, and the
    infeasibility grows by at most ``options.infeasibility_growth``. Returns
    ``(accepted, alpha, flat constraint values at the trial (M,), trials)``."""
    problem, config, options = state.problem, state.config, state.options
    theta0, phi0 = _merit(c, x, s, v, ef, rho, mu_t, problem, config)
    steps = jnp.asarray(_ALPHAS, x.dtype) * ap_max
    gamma = 1e-5
    # Below this infeasibility (the solver's tolerance, summed over rows) a step only needs to
    # keep phi from rising: near a solution the second-order error of a full step in the
    # constraints would otherwise always fail the pure decrease test.
    theta_small = options.tol * m_total

    def acceptable(theta, phi):
        finite = jnp.isfinite(theta) & jnp.isfinite(phi)
        better = (theta <= (1.0 - gamma) * theta0) | (phi <= phi0 - gamma * theta0)
        tiny = (theta <= theta_small) & (phi <= phi0 + 1e-12 * jnp.abs(phi0))
        bounded = theta <= options.infeasibility_growth * jnp.maximum(theta0, theta_small)
        return finite & (better | tiny) & bounded

    # A lane that has ended takes no trial: its step is discarded, and under vmap the loop runs
    # until its slowest lane is done (an ended lane would otherwise try every step length).
    def cond(carry):
        k, ok, _ = carry
        return ~ok & (k < len(_ALPHAS) - 1) & ~state.done

    def body(carry):
        k, _, _ = carry
        a = steps[k + 1]
        xt = x + a * dx
        ct = stencil.flatten(stencil.values(xt, problem, config, smoothing, state.candidates))
        theta, phi = _merit(ct, xt, s + a * ds, v + a * dv, ef, rho, mu_t, problem, config)
        return k + 1, acceptable(theta, phi), ct

    first, accepted, c_new = jax.lax.while_loop(cond, body, (jnp.asarray(-1),
                                                             jnp.asarray(False), c))
    return accepted, steps[jnp.maximum(first, 0)], c_new, first + 1


def _stagnation(state: State, kkt: jax.Array,
                violation: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The stagnation rule (``options.stagnation_iters``) at the KKT error and violation of
    ``state.x``: ``(best_kkt, stagnant, stagnated)``. Only iterates whose violation is at most
    ``options.tol`` count; a KKT error below half the best one resets the count."""
    options = state.options
    feasible = violation <= options.tol
    halved = kkt < 0.5 * state.best_kkt
    best_kkt = jnp.where(feasible, jnp.where(halved, kkt, state.best_kkt), jnp.inf)
    stagnant = jnp.where(feasible & ~halved, state.stagnant + 1, 0).astype(jnp.int32)
    return best_kkt, stagnant, (options.stagnation_iters > 0) & (
        stagnant >= options.stagnation_iters)


def _advance(state0: State, state: State, accepted: jax.Array, alpha: jax.Array,
             trials: jax.Array, c_new: Flat, rows: tuple[Flat, Flat, Flat, Flat],
             d: tuple[jax.Array, Flat, Flat, Flat, Flat], ad_max: jax.Array,
             measures: tuple[jax.Array, jax.Array, jax.Array, jax.Array],
             ef: np.ndarray) -> State:
    """The iterate after the step, the stopping counters and the status; ``rows`` are the
    flat slacks, multipliers and elastic pair of ``state``, split into kinds for the result;
    ``measures`` the KKT error, barrier parameter and violation at ``state.x`` and whether every
    prism the broad phase left out is clear of it."""
    problem, config, options = state.problem, state.config, state.options
    dx, ds, dlam, dv, dw = d
    s, lam, v, w = rows
    kkt, mu, violation, clear = measures
    tiny = jnp.finfo(state.x.dtype).tiny
    x = state.x
    x_new = x + alpha * dx
    v_new = ef * (v + alpha * dv)
    lam_new = jnp.maximum(lam + ad_max * dlam, tiny)
    w_new = jnp.where(ef > 0, jnp.maximum(w + ad_max * dw, tiny), 1.0)
    # Safeguard: a slack never lags far behind its constraint value.
    s_new = jnp.maximum(s + alpha * ds, jnp.minimum(c_new + ef * v_new,
                                                    s + alpha * ds + 10.0 * jnp.abs(ds) + 1.0))
    good = jnp.all(jnp.isfinite(x_new)) & jnp.all(
        jnp.isfinite(s_new) & jnp.isfinite(lam_new) & jnp.isfinite(v_new) & jnp.isfinite(w_new))
    violation_new = jnp.max(jnp.maximum(-c_new, 0.0))
    progress = violation_new < 0.99 * state.best_violation
    stuck = ~progress & (violation_new > options.infeasible_violation)
    stall = jnp.where(stuck, state.stall + 1, 0)
    strict = (kkt < options.tol) & (mu <= 10 * options.tol) & clear
    near = (kkt < options.acceptable_tol) & (violation < options.tol) & clear
    acceptable = jnp.where(near, state.acceptable + 1, 0)
    best_kkt, stagnant, stagnated = _stagnation(state, kkt, violation)
    settled = stagnated & (kkt < options.stagnation_tol) & (violation < options.tol) & clear
    converged = strict | (acceptable >= options.acceptable_iter) | settled
    # The budget counts Newton steps: an iterate reached by the last allowed step is still
    # tested for convergence (by this call, which then takes no step).
    limit = ~converged & ((state.iteration - state.start_iteration >= options.max_iter)
                          | stagnated)
    iteration = jnp.where(converged | limit, state.iteration, state.iteration + 1)
    nonfinite = ~limit & (~good | ~jnp.isfinite(kkt))
    stalled = ~limit & (stall >= options.stall_iters)
    final_violation = jnp.where(limit, violation, violation_new)
    failed = nonfinite | stalled | (final_violation > options.infeasible_violation)
    status = jnp.where(
        converged, Status.CONVERGED,
        jnp.where(nonfinite, Status.NONFINITE,
                  jnp.where(failed, Status.INFEASIBLE, Status.ITERATION_LIMIT))).astype(jnp.int32)
    ended = converged | limit | nonfinite | stalled
    take = good & ~converged & ~limit
    spec = stencil.problem_kinds(problem, config)

    def pick(new, old):
        return stencil.unflatten(jnp.where(take, new, old), spec)

    new = state.replace(
        x=jnp.where(take, x_new, x), slacks=pick(s_new, s), multipliers=pick(lam_new, lam),
        elastic=pick(v_new, v), elastic_duals=pick(w_new, w), mu=mu, kkt=kkt,
        violation=jnp.where(take, violation_new, violation),
        best_violation=jnp.minimum(state.best_violation, violation_new), stall=stall,
        best_kkt=best_kkt, stagnant=stagnant, acceptable=acceptable, iteration=iteration,
        fresh=jnp.asarray(False),
        step_size=jnp.where(accepted, alpha, -alpha), trials=trials.astype(jnp.int32),
        status=status, done=ended)
    if state.restarts is not None:
        new = starts.restart(new, ended & failed & ~converged)
    return where(state0.done, state0, new)


def terminate(state: State) -> tuple[jax.Array, jax.Array]:
    """``(done, status)``: whether the solve has ended, and its status so far (int32)."""
    return state.done, state.status


# ----------------------------------------------------------------------------- finish


def _exact_violation(x: jax.Array, problem: Problem, config: Config) -> jax.Array:
    cons = model.constraints(x, problem, config)
    worst = [jnp.max(jnp.maximum(-v, 0.0)) for v in cons]
    return functools.reduce(jnp.maximum, worst)


def finish(state: State) -> Solution:
    """The :class:`Solution` of a state: exact verification (only a verified plan stays
    CONVERGED, a failed check is UNVERIFIED, a non-finite plan NONFINITE), objective, exact
    node violation and clearances."""
    problem, config, options = state.problem, state.config, state.options
    positions, tf = model.unpack(state.x, problem, config)
    report = verify(problem, positions, tf, tol=options.verify_tol, rel_tol=options.verify_tol)
    status = jnp.where((state.status == Status.CONVERGED) & ~report.passed, Status.UNVERIFIED,
                       state.status)
    status = jnp.where(report.finite, status, Status.NONFINITE).astype(jnp.int32)
    return Solution(
        positions=positions, times=model.times(tf, config.nstep), tf=tf,
        objective=model.objective(state.x, problem, config),
        violation=_exact_violation(state.x, problem, config),
        min_prism_clearance=report.min_prism_clearance,
        min_obstacle_clearance=report.min_obstacle_clearance, iterations=state.iteration,
        status=status, kkt_error=state.kkt, x=state.x, slacks=state.slacks,
        multipliers=state.multipliers, candidates=state.candidates, report=report,
        starts=state.start + 1)


# ----------------------------------------------------------------------------- the loop


def iterate(state: State) -> State:
    """Steps until :func:`terminate` says done (a bounded ``while_loop``)."""
    return jax.lax.while_loop(lambda st: ~terminate(st)[0], step, state)
