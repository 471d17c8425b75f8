"""Primal-dual interior-point solver of the collocation NLP as ``init / step / terminate /
finish`` over a :class:`~jaxavoid.solver.state.State` pytree; :func:`solve` is the loop.

Method, per :func:`step`:

* constraints ``c(x) >= 0`` (:mod:`jaxavoid.nlp.stencil`) with slacks, ``c(x) - s + v = 0``,
  ``s >= 0``; on the prism and obstacle rows an l1-elastic variable ``v >= 0`` with penalty
  ``options.elastic_penalty`` lets a start that lies inside a prism or a safety sphere (a
  straight line through a box, a replan from inside an inflated margin) move out without a
  separate restoration phase; ``v`` vanishes at a solution of the original NLP, and a solve
  that cannot drive it to zero keeps a violation and ends INFEASIBLE;
* prisms from the broad phase (:mod:`jaxavoid.nlp.broadphase`): each segment is constrained
  against its nearest ``config.candidate_prisms`` prisms, chosen again at every step;
* a positive-definite Gauss-Newton Newton matrix, block-pentadiagonal over the interior points
  with a tf border (:class:`~jaxavoid.nlp.stencil.Band`): cost Hessian, the convex curvature
  of the speed and acceleration rows, ``J^T Sigma J`` assembled from the stencil Jacobians by
  shifted slices, a small shift; symmetric diagonal scaling; block ``L D L^T`` by a scan
  (:mod:`jaxavoid.solver.banded`), no dense matrix;
* Mehrotra predictor-corrector on one factorisation, fraction-to-boundary, and a backtracking
  filter-style line search in a bounded ``while_loop``;
* the prism smoothing length shrinks with the barrier parameter (exact max at convergence).

Stopping (:func:`terminate`): CONVERGED at the strict or the acceptable KKT level (and only
when every prism the broad phase left out is clear of the path), NONFINITE, INFEASIBLE after
``options.stall_iters`` steps without progress on a violation that matters, ITERATION_LIMIT.
:func:`finish` checks the plan with the exact verifier: only a verified plan stays CONVERGED.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InvalidProblemError, SolveError
from ..nlp import broadphase, model, seeds, stencil
from ..nlp.verifier import verify
from ..problem import Config, Problem
from ..validate import check_problem
from . import banded
from .solution import Solution, SolverOptions, Status
from .state import State, where

_ALPHAS = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.02, 0.005, 0.001)


# ----------------------------------------------------------------------------- static layout


def _layout(problem: Problem, config: Config) -> stencil.Layout:
    return stencil.layout(config, problem.room.centers.shape[0],
                          problem.obstacles.coeffs.shape[0],
                          broadphase.num_candidates(config, problem.room.centers.shape[0]))


def elastic_rows(problem: Problem, config: Config) -> np.ndarray:
    """``(m,)`` bool, static: the rows that carry an elastic variable (prisms, obstacles)."""
    lay = _layout(problem, config)
    seg = np.zeros((lay.nseg, lay.m_seg), bool)
    seg[:, : lay.seg_prisms + (lay.obstacles if config.between_nodes else 0)] = True
    node = np.zeros((lay.nnode, lay.m_node), bool)
    if not config.between_nodes:
        node[:, 5:] = True
    trip = np.zeros((lay.nnode, 1), bool)
    return np.concatenate([seg.reshape(-1), node.reshape(-1), trip.reshape(-1)])


def _prism_block(problem: Problem, config: Config):
    """Where the prism rows sit in the flat constraint vector (static): the group's offset,
    its rows and width, and the prism columns ``[first, first + k)``."""
    lay = _layout(problem, config)
    if config.between_nodes:
        return 0, lay.nseg, lay.m_seg, 0, lay.seg_prisms
    return lay.nseg * lay.m_seg, lay.nnode, lay.m_node, 5, lay.node_prisms


def prism_rows(flat, problem: Problem, config: Config):
    """The prism rows of a flat ``(m,)`` vector, ``(R, k)`` (by slicing)."""
    start, rows, width, first, k = _prism_block(problem, config)
    return flat[start : start + rows * width].reshape(rows, width)[:, first : first + k]


def with_prism_rows(flat, new, problem: Problem, config: Config):
    """``flat`` with its prism rows replaced by ``new (R, k)`` (by slicing, no scatter)."""
    start, rows, width, first, k = _prism_block(problem, config)
    block = flat[start : start + rows * width].reshape(rows, width)
    block = jnp.concatenate([block[:, :first], new, block[:, first + k :]], axis=1)
    return jnp.concatenate([flat[:start], block.reshape(-1), flat[start + rows * width :]])


def _smoothing(mu, options: SolverOptions):
    """Prism smoothing length at barrier parameter ``mu``, metres."""
    return jnp.maximum(options.smoothing * jnp.minimum(1.0, mu / options.mu_init),
                       options.min_smoothing)


def _candidates(x, problem: Problem, config: Config):
    if not broadphase.enabled(config, problem.room.centers.shape[0]):
        return None
    positions, _ = model.unpack(x, problem, config)
    return broadphase.select(positions, problem.room, config)


# ----------------------------------------------------------------------------- init


def _initial_x(problem: Problem, config: Config, options: SolverOptions, init):
    dtype = problem.leg.start.dtype
    if init is None:
        return seeds.seed(problem, config, "line", perturbation=options.perturbation)
    if isinstance(init, Solution):
        return jnp.asarray(init.x, dtype)
    if isinstance(init, tuple) and len(init) == 2:
        return model.pack(jnp.asarray(init[0], dtype), jnp.asarray(init[1], dtype))
    return jnp.asarray(init, dtype)


def init(problem: Problem, config: Config, options: SolverOptions | None = None,
         init=None) -> State:
    """The state before the first step.

    Args:
      init: ``None`` (the ``line`` seed of :mod:`jaxavoid.nlp.seeds`: the scheduled straight
        line, slightly perturbed), a decision vector, a ``(positions (nstep, 3), tf)`` pair, or
        a previous :class:`Solution` of the same shapes (warm start with its slacks and
        multipliers).
    """
    if options is None:
        options = SolverOptions.for_dtype(problem.leg.start.dtype)
    x0 = _initial_x(problem, config, options, init)
    dtype = x0.dtype
    cand = _candidates(x0, problem, config)
    c0 = stencil.values(x0, problem, config, options.smoothing, cand)
    elastic = jnp.asarray(elastic_rows(problem, config)) & (options.elastic_penalty > 0)
    if isinstance(init, Solution):
        s0 = jnp.asarray(init.slacks, dtype)
        l0 = jnp.asarray(init.multipliers, dtype)
        if s0.shape != c0.shape:
            raise InvalidProblemError("init.slacks", s0.shape, f"must be {c0.shape} for this "
                                      "problem and config")
        if cand is not None and init.candidates is not None:
            c_rows = prism_rows(c0, problem, config)
            s_rows, _ = broadphase.carry_rows(init.candidates, cand,
                                              prism_rows(s0, problem, config), c_rows)
            l_rows, _ = broadphase.carry_rows(init.candidates, cand,
                                              prism_rows(l0, problem, config),
                                              options.mu_init / jnp.maximum(c_rows, 1e-2))
            s0 = with_prism_rows(s0, s_rows, problem, config)
            l0 = with_prism_rows(l0, l_rows, problem, config)
        s0 = jnp.maximum(s0, jnp.maximum(c0, 1e-8))
        l0 = jnp.maximum(l0, 1e-8)
        mu0 = jnp.maximum(jnp.mean(s0 * l0), options.mu_min)
    else:
        s0 = jnp.maximum(c0, 1e-2)
        l0 = options.mu_init / s0
        mu0 = jnp.asarray(options.mu_init, dtype)
    v0, w0 = _elastic_start(c0, s0, l0, mu0, elastic, options)
    f = functools.partial(jnp.asarray, dtype=dtype)
    return State(
        problem=problem, x=x0, slacks=s0, multipliers=l0, elastic=v0, elastic_duals=w0,
        candidates=cand, mu=f(mu0), kkt=f(jnp.inf), violation=f(jnp.inf),
        best_violation=f(jnp.inf), stall=jnp.asarray(0, jnp.int32),
        acceptable=jnp.asarray(0, jnp.int32), iteration=jnp.asarray(0, jnp.int32),
        step_size=f(0.0), trials=jnp.asarray(0, jnp.int32),
        status=jnp.asarray(Status.ITERATION_LIMIT, jnp.int32),
        done=jnp.asarray(False), config=config, options=options)


def _elastic_start(c, s, lam, mu, elastic, options: SolverOptions):
    """Elastic pair of rows (re)started with slack ``s`` and multiplier ``lam``: the dual
    ``w = rho - lam`` (dual feasible), and ``v`` closing the gap ``s - c`` plus ``mu / w``."""
    rho = options.elastic_penalty
    if rho <= 0:
        return jnp.zeros_like(s), jnp.ones_like(s)
    w = jnp.maximum(rho - lam, 0.5 * rho)
    v = jnp.maximum(s - c, 0.0) + mu / w
    return jnp.where(elastic, v, 0.0), jnp.where(elastic, w, 1.0)


# ----------------------------------------------------------------------------- the step


def _max_step(v, dv, tau):
    """Largest alpha in (0, 1] with ``v + alpha dv >= (1 - tau) v``."""
    ratio = jnp.where(dv < 0, -tau * v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio))


def _newton_band(lin, sigma, lam, x, problem, config, options):
    """The scaled Newton matrix's band, its factor, and the diagonal scaling."""
    lay = _layout(problem, config)
    band = stencil.gauss_newton_band(lin, sigma)
    band = stencil.difference_curvature(band, lam, lin, x, problem, config, lay)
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


def _newton_solve(fac, d, dt, rhs, config):
    """Solves the scaled system for an unscaled right-hand side ``(nvar,)``."""
    nb = d.shape[0]
    bs = d.shape[1]
    pts = rhs[:-1].reshape(nb, 3)[:, :bs]
    scaled = jnp.concatenate([(pts * d).reshape(-1), (rhs[-1] * dt)[None]])
    sol = banded.solve(fac, scaled)
    dp = sol[:-1].reshape(nb, bs) * d
    if config.horizontal_only:
        dp = jnp.concatenate([dp, jnp.zeros_like(dp[:, :1])], 1)
    return jnp.concatenate([dp.reshape(-1), (sol[-1] * dt)[None]])


def _refresh_candidates(state: State):
    """Broad phase at the current iterate. Rows that keep their prism keep their slack,
    multiplier and elastic pair; returns the moved state and the ``(R, k)`` mask of new rows
    (None without a broad phase)."""
    problem, config = state.problem, state.config
    cand = _candidates(state.x, problem, config)
    if cand is None:
        return state, None
    old = (state.slacks, state.multipliers, state.elastic, state.elastic_duals)
    moved, carried = [], None
    for o in old:
        rows = prism_rows(o, problem, config)
        values, carried = broadphase.carry_rows(state.candidates, cand, rows, rows)
        moved.append(with_prism_rows(o, values, problem, config))
    s, lam, v, w = moved
    return state.replace(candidates=cand, slacks=s, multipliers=lam, elastic=v,
                         elastic_duals=w), ~carried


def _restart_rows(state: State, c, fresh):
    """Slack, multiplier and elastic pair of rows whose prism is new, started as in
    :func:`init` from their constraint values ``c (m,)``."""
    if fresh is None:
        return state
    problem, config, options = state.problem, state.config, state.options
    cr = prism_rows(c, problem, config)
    s_new = jnp.maximum(cr, 1e-2)
    lam_new = state.mu / s_new
    v_new, w_new = _elastic_start(cr, s_new, lam_new, state.mu, True, options)

    def put(arr, new):
        return with_prism_rows(arr, jnp.where(fresh, new, prism_rows(arr, problem, config)),
                               problem, config)

    return state.replace(slacks=put(state.slacks, s_new), multipliers=put(state.multipliers,
                         lam_new), elastic=put(state.elastic, v_new),
                         elastic_duals=put(state.elastic_duals, w_new))


def step(state: State) -> State:
    """One interior-point iteration (a no-op once ``state.done``)."""
    problem, config, options = state.problem, state.config, state.options
    state0 = state
    state, fresh = _refresh_candidates(state)
    cand = state.candidates
    dtype = state.x.dtype
    e = jnp.asarray(elastic_rows(problem, config)) & (options.elastic_penalty > 0)
    ef = e.astype(dtype)
    rho = jnp.asarray(options.elastic_penalty, dtype)
    m_total = state.slacks.shape[0] + jnp.sum(ef)
    mu_start = jnp.maximum((jnp.dot(state.slacks, state.multipliers)
                            + jnp.dot(ef * state.elastic, state.elastic_duals)) / m_total,
                           options.mu_min)
    smoothing = _smoothing(mu_start, options)
    lin = stencil.linearize(state.x, problem, config, smoothing, cand)
    c = stencil.flatten(lin)
    state = _restart_rows(state.replace(mu=mu_start), c, fresh)
    x, s, lam, v, w = state.x, state.slacks, state.multipliers, state.elastic, state.elastic_duals
    mu = jnp.maximum((jnp.dot(s, lam) + jnp.dot(ef * v, w)) / m_total, options.mu_min)
    grad = jax.grad(model.objective)(x, problem, config)
    rd = grad - stencil.vjp(lin, lam)
    rv = ef * (rho - lam - w)
    rp = c - s + ef * v
    sd = jnp.maximum(100.0, jnp.sum(jnp.abs(lam)) / s.shape[0]) / 100.0
    violation = jnp.max(jnp.maximum(-c, 0.0))
    comp = jnp.maximum(jnp.max(jnp.maximum(c, 0.0) * lam), jnp.max(ef * v * w))
    kkt = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(rd)), jnp.max(jnp.abs(rv))) / sd,
                      jnp.maximum(violation, comp / sd))
    w_safe = jnp.where(e, w, 1.0)
    sigma = 1.0 / (s / lam + ef * v / w_safe)
    fac, dsc, dtsc = _newton_band(lin, sigma, lam, x, problem, config, options)

    def direction(rc_s, rc_v):
        q = rp + rc_s / lam - ef * (rc_v + v * rv) / w_safe
        dx = _newton_solve(fac, dsc, dtsc, -rd - stencil.vjp(lin, sigma * q), config)
        dlam = -sigma * (q + stencil.jvp(lin, dx))
        ds = -(rc_s + s * dlam) / lam
        dw = ef * (rv - dlam)
        dv = -ef * (rc_v + v * dw) / w_safe
        return dx, ds, dlam, dv, dw

    def step_bounds(d, tau):
        _, ds, dlam, dv, dw = d
        primal = jnp.minimum(_max_step(s, ds, tau), _max_step(jnp.where(e, v, 1.0), dv, tau))
        dual = jnp.minimum(_max_step(lam, dlam, tau), _max_step(w_safe, dw, tau))
        return primal, dual

    # Mehrotra: the predictor (affine scaling) sets the centering and the second-order term of
    # the corrector; both solve with the same factorisation (a loop of two, compiled once).
    def predictor_corrector(i, carry):
        rc_s, rc_v, mu_t, _ = carry
        d = direction(rc_s, rc_v)
        _, ds_a, dl_a, dv_a, dw_a = d
        ap, ad = step_bounds(d, 1.0)
        mu_aff = (jnp.dot(s + ap * ds_a, lam + ad * dl_a)
                  + jnp.dot(ef * (v + ap * dv_a), w + ad * dw_a)) / m_total
        mu_c = jnp.maximum(jnp.clip((mu_aff / mu) ** 3, 0.0, 1.0) * mu, options.mu_min)
        predictor = i == 0
        return (jnp.where(predictor, s * lam + ds_a * dl_a - mu_c, rc_s),
                jnp.where(predictor, ef * (v * w + dv_a * dw_a - mu_c), rc_v),
                jnp.where(predictor, mu_c, mu_t), d)

    zeros = (jnp.zeros_like(x), jnp.zeros_like(s), jnp.zeros_like(s), jnp.zeros_like(s),
             jnp.zeros_like(s))
    _, _, mu_t, d = jax.lax.fori_loop(0, 2, predictor_corrector,
                                      (s * lam, ef * v * w, mu, zeros))
    dx, ds, dlam, dv, dw = d
    ap_max, ad_max = step_bounds(d, jnp.maximum(0.99, 1.0 - mu_t))

    def merit(ct, xt, st, vt):
        theta = jnp.sum(jnp.abs(ct - st + ef * vt))
        phi = (model.objective(xt, problem, config) + rho * jnp.sum(ef * vt)
               - mu_t * jnp.sum(jnp.log(st)) - mu_t * jnp.sum(ef * jnp.log(jnp.where(e, vt, 1.0))))
        return theta, phi

    theta0, phi0 = merit(c, x, s, v)
    steps = jnp.asarray(_ALPHAS, dtype) * ap_max
    gamma = 1e-5
    # Below this infeasibility (the solver's tolerance, summed over rows) a step only needs
    # to keep phi from rising: near a solution the second-order error of a full step in the
    # constraints would otherwise always fail the pure decrease test.
    theta_small = options.tol * m_total

    def acceptable_step(theta, phi):
        finite = jnp.isfinite(theta) & jnp.isfinite(phi)
        better = (theta <= (1.0 - gamma) * theta0) | (phi <= phi0 - gamma * theta0)
        tiny = (theta <= theta_small) & (phi <= phi0 + 1e-12 * jnp.abs(phi0))
        bounded = theta <= options.infeasibility_growth * jnp.maximum(theta0, theta_small)
        return finite & (better | tiny) & bounded

    # Backtracking over the fixed list of step lengths, one trial at a time (most steps
    # accept the first).
    def search_cond(carry):
        k, ok, _ = carry
        return ~ok & (k < len(_ALPHAS) - 1)

    def search_body(carry):
        k, _, _ = carry
        a = steps[k + 1]
        xt, st, vt = x + a * dx, s + a * ds, v + a * dv
        ct = stencil.values(xt, problem, config, smoothing, cand)
        return k + 1, acceptable_step(*merit(ct, xt, st, vt)), ct

    first, accepted, c_new = jax.lax.while_loop(
        search_cond, search_body, (jnp.asarray(-1), jnp.asarray(False), c))
    alpha = steps[first]
    x_new = x + alpha * dx
    s_new = s + alpha * ds
    v_new = jnp.where(e, v + alpha * dv, 0.0)
    lam_new = jnp.maximum(lam + ad_max * dlam, jnp.finfo(dtype).tiny)
    w_new = jnp.where(e, jnp.maximum(w + ad_max * dw, jnp.finfo(dtype).tiny), 1.0)
    # Safeguard: a slack never lags far behind its constraint value.
    s_new = jnp.maximum(s_new, jnp.minimum(c_new + ef * v_new, s_new + 10.0 * jnp.abs(ds) + 1.0))
    good = (jnp.all(jnp.isfinite(x_new)) & jnp.all(jnp.isfinite(s_new))
            & jnp.all(jnp.isfinite(lam_new)) & jnp.all(jnp.isfinite(v_new))
            & jnp.all(jnp.isfinite(w_new)))
    violation_new = jnp.max(jnp.maximum(-c_new, 0.0))
    progress = violation_new < 0.99 * state.best_violation
    stuck = ~progress & (violation_new > options.infeasible_violation)
    stall = jnp.where(stuck, state.stall + 1, 0)
    clear = _left_out_clear(x, problem, config, cand)
    strict = (kkt < options.tol) & (mu <= 10 * options.tol) & clear
    near = (kkt < options.acceptable_tol) & (violation < options.tol) & clear
    acceptable = jnp.where(near, state.acceptable + 1, 0)
    converged = strict | (acceptable >= options.acceptable_iter)
    iteration = state.iteration + 1
    nonfinite = ~good | ~jnp.isfinite(kkt)
    out_of_budget = iteration >= options.max_iter
    stalled = stall >= options.stall_iters
    status = jnp.where(
        converged, Status.CONVERGED,
        jnp.where(nonfinite, Status.NONFINITE,
                  jnp.where(stalled | (violation_new > options.infeasible_violation),
                            Status.INFEASIBLE, Status.ITERATION_LIMIT))).astype(jnp.int32)
    done = converged | nonfinite | out_of_budget | stalled
    take = good & ~converged
    new = state.replace(
        x=jnp.where(take, x_new, x), slacks=jnp.where(take, s_new, s),
        multipliers=jnp.where(take, lam_new, lam), elastic=jnp.where(take, v_new, v),
        elastic_duals=jnp.where(take, w_new, w),
        mu=mu, kkt=kkt, violation=jnp.where(take, violation_new, violation),
        best_violation=jnp.minimum(state.best_violation, violation_new), stall=stall,
        acceptable=acceptable, iteration=jnp.where(converged, state.iteration, iteration),
        step_size=jnp.where(accepted, alpha, -alpha), trials=(first + 1).astype(jnp.int32),
        status=status, done=done)
    return where(state0.done, state0, new)


def _left_out_clear(x, problem, config, cand):
    """Every prism the broad phase left out is clear of the path (always, without it)."""
    if cand is None or (not config.between_nodes and config.prism_form == "closest"):
        return jnp.asarray(True)
    positions, _ = model.unpack(x, problem, config)
    return broadphase.left_out_clearance(positions, problem.room, config, cand) > 0.0


def terminate(state: State):
    """``(done, status)``: whether the solve has ended, and its status so far (int32)."""
    return state.done, state.status


# ----------------------------------------------------------------------------- finish


def _exact_violation(x, problem, config):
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
        multipliers=state.multipliers, candidates=state.candidates, report=report)


# ----------------------------------------------------------------------------- the loop


def iterate(state: State) -> State:
    """Steps until :func:`terminate` says done (a bounded ``while_loop``)."""
    return jax.lax.while_loop(lambda st: ~terminate(st)[0], step, state)


def _solve(problem, config, options, init_value):
    return finish(iterate(init(problem, config, options, init_value)))


_solve_jit = jax.jit(_solve, static_argnums=(1, 2))


def cache_size() -> int:
    """Compiled variants of :func:`solve` in this process: a testing and diagnosis hook (a new
    value of a dynamic field must not add one; a new static configuration or shape does)."""
    return _solve_jit._cache_size()


def solve(problem: Problem, config: Config, options: SolverOptions | None = None, init=None,
          *, throw: bool = False) -> Solution:
    """Solves the avoidance NLP; works under ``jit`` and ``vmap`` (``throw=False`` there).

    ``solve`` is ``finish(iterate(init(problem, config, options, init)))``, compiled once per
    static configuration and shape.

    Args:
      problem: the dynamic data (a :class:`~jaxavoid.problem.Problem` pytree).
      config: static configuration (nstep, horizontal-only mode, prism form, candidates).
      options: solver settings (default: :meth:`SolverOptions.for_dtype` of the problem).
      init: see :func:`init`.
      throw: raise :class:`~jaxavoid.errors.SolveError` unless the status is CONVERGED
        (only outside transformations).

    Returns:
      A :class:`~jaxavoid.solver.solution.Solution`.
    """
    if options is None:
        options = SolverOptions.for_dtype(problem.leg.start.dtype)
    check_problem(problem, config)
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
