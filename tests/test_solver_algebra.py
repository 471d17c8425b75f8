"""The solver's algebra against autodiff and dense linear algebra, and its public step seam.

The constraint rows carry hand-derived derivatives (``jaxavoid.nlp.rows``) in a stencil layout
(``jaxavoid.nlp.stencil``); the Newton matrix is assembled into bands and factorised by a block
Cholesky scan (``jaxavoid.solver.banded``). Each is checked here against the generic tool it
replaces: ``jax.jvp``/``jax.vjp``/``jax.jacfwd`` of the constraint values and a dense solve.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxavoid import Config, solver
from jaxavoid.batch import random_problems
from jaxavoid.nlp import broadphase, model, stencil
from jaxavoid.solver import banded
from jaxavoid.solver.solution import SolverOptions

NSTEP = 10
CONFIGS = {
    "segments": Config(nstep=NSTEP, candidate_prisms=4),
    "points": Config(nstep=NSTEP, between_nodes=False),
    "horizontal": Config(nstep=NSTEP, horizontal_only=True, candidate_prisms=4),
}


def _member(batched, i):
    return jax.tree_util.tree_map(lambda a: a[i], batched)


def _case(name, seed):
    """A random problem, a perturbed iterate near its straight line, and the prism candidates
    of that iterate (held fixed: the selection is piecewise constant)."""
    config = CONFIGS[name]
    problems, _, _ = random_problems(1, seed=seed, nstep=NSTEP, min_boxes=3, max_boxes=10,
                                     horizontal_only=config.horizontal_only, blocked=0.5)
    problem = _member(problems, 0)
    x = model.initial_guess(problem, config)
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 0.3, x.shape)
    noise[-1] = 0.5
    x = x + noise
    if config.horizontal_only:
        x = jnp.asarray(x).at[2:-1:3].set(model.initial_guess(problem, config)[2:-1:3])
    positions, _ = model.unpack(x, problem, config)
    cand = (broadphase.select(positions, problem.room, config)
            if broadphase.enabled(config, problem.room.centers.shape[0]) else None)
    return problem, config, jnp.asarray(x), cand


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize("smoothing", [0.05, None])
@pytest.mark.parametrize("seed", [0, 1])
def test_stencil_products_match_autodiff(name, smoothing, seed):
    problem, config, x, cand = _case(name, seed)

    def flat_values(z):
        return stencil.flatten(stencil.values(z, problem, config, smoothing, cand))

    lin = stencil.linearize(x, problem, config, smoothing, cand)
    rng = np.random.default_rng(10 + seed)
    dx = jnp.asarray(rng.normal(size=x.shape))
    _, want_jvp = jax.jvp(flat_values, (x,), (dx,))
    got_jvp = stencil.flatten(stencil.jvp(lin, dx, problem, config))
    np.testing.assert_allclose(got_jvp, want_jvp, rtol=1e-9, atol=1e-9)

    w = {k: jnp.asarray(rng.normal(size=g.c.shape)) for k, g in lin.items()}
    _, pullback = jax.vjp(flat_values, x)
    (want_vjp,) = pullback(stencil.flatten(w))
    np.testing.assert_allclose(stencil.vjp(lin, w, problem, config), want_vjp, rtol=1e-9,
                               atol=1e-9)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_gauss_newton_band_is_the_dense_product(name):
    problem, config, x, cand = _case(name, 2)
    smoothing = 0.05
    lin = stencil.linearize(x, problem, config, smoothing, cand)
    rng = np.random.default_rng(3)
    sigma = {k: jnp.asarray(rng.uniform(0.1, 2.0, g.c.shape)) for k, g in lin.items()}
    band = stencil.gauss_newton_band(lin, sigma, problem, config)
    got = banded.dense(*band)
    jac = jax.jacfwd(lambda z: stencil.flatten(stencil.values(z, problem, config, smoothing,
                                                              cand)))(x)
    want = jac.T @ (stencil.flatten(sigma)[:, None] * jac)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("block", [2, 3])
def test_banded_factor_solves_like_a_dense_solve(block):
    rng = np.random.default_rng(block)
    nb = 12
    a = rng.normal(size=(nb * block + 1, nb * block + 1))
    # A random symmetric positive definite matrix with block bandwidth 2 and a dense border.
    j = np.arange(nb * block) // block
    a[:-1, :-1] *= np.abs(j[:, None] - j[None, :]) <= 2
    k = a @ a.T * (np.abs(np.append(j, 0)[:, None] - np.append(j, 0)[None, :]) <= 2)
    k[-1, :], k[:, -1] = a[-1] @ a.T, a @ a[-1]
    k = k + (nb * block + 1) * np.eye(nb * block + 1)
    diag = np.stack([k[i * block:(i + 1) * block, i * block:(i + 1) * block] for i in range(nb)])

    def sub(off):
        return np.stack([k[i * block:(i + 1) * block, (i - off) * block:(i - off + 1) * block]
                         if i >= off else np.zeros((block, block)) for i in range(nb)])

    parts = (diag, sub(1), sub(2), k[:-1, -1].reshape(nb, block), k[-1, -1])
    parts = tuple(jnp.asarray(p) for p in parts)
    np.testing.assert_allclose(banded.dense(*parts), k, atol=1e-12)
    rhs = rng.normal(size=nb * block + 1)
    got = jax.jit(lambda p, r: banded.solve(banded.factor(*p), r))(parts, jnp.asarray(rhs))
    np.testing.assert_allclose(got, np.linalg.solve(k, rhs), rtol=1e-10, atol=1e-12)


def test_step_loop_equals_solve_and_resumes_anywhere():
    problems, config, _ = random_problems(2, seed=5, nstep=NSTEP, min_boxes=3, max_boxes=8)
    problem = _member(problems, 1)
    options = SolverOptions()
    want = solver.solve(problem, config, options)
    step = jax.jit(solver.step)
    state = jax.jit(solver.init, static_argnums=(1, 2))(problem, config, options)
    states = [state]
    while not bool(solver.terminate(state)[0]):
        state = step(state)
        states.append(state)
    got = solver.finish(state)
    assert int(got.status) == int(want.status)
    assert int(got.iterations) == int(want.iterations)
    np.testing.assert_allclose(got.x, want.x, rtol=1e-12, atol=1e-12)
    # A state is all a solve needs: restarting the loop from a middle state ends the same way.
    middle = states[len(states) // 2]
    resumed = solver.finish(solver.iterate(middle))
    np.testing.assert_allclose(resumed.x, want.x, rtol=1e-12, atol=1e-12)
    # Steps after the end change nothing.
    again = step(state)
    np.testing.assert_array_equal(again.x, state.x)
    assert int(again.iteration) == int(state.iteration)


def test_budget_counts_newton_steps():
    problems, config, _ = random_problems(1, seed=7, nstep=NSTEP, min_boxes=3, max_boxes=8)
    problem = _member(problems, 0)
    full = solver.solve(problem, config, SolverOptions())
    assert full.status == solver.Status.CONVERGED
    n = int(full.iterations)
    exact = solver.solve(problem, config, dataclasses.replace(SolverOptions(), max_iter=n))
    short = solver.solve(problem, config, dataclasses.replace(SolverOptions(), max_iter=n - 1))
    assert exact.status == solver.Status.CONVERGED and int(exact.iterations) == n
    assert short.status != solver.Status.CONVERGED and int(short.iterations) == n - 1
