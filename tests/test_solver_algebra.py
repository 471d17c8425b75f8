"""The solver's algebra against autodiff and dense linear algebra, and its public step seam.

The constraint rows carry hand-derived derivatives (``jaxavoid.nlp.rows``) in a stencil layout
(``jaxavoid.nlp.stencil``); the Newton matrix is assembled into bands and factorised by a block
Cholesky scan (``jaxavoid.solver.banded``). Each is checked here against the generic tool it
replaces: ``jax.jvp``/``jax.vjp``/``jax.jacfwd`` of the constraint values and a dense solve.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxavoid import Config, paper_scenarios, solver
from jaxavoid.batch import random_problems
from jaxavoid.nlp import broadphase, model, stencil
from jaxavoid.solver import banded
from jaxavoid.solver.solution import SolverOptions

NSTEP = 20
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


def _products(problem, config, x, cand, dx, w, sigma, smoothing):
    """The stencil's products and their autodiff counterparts, under one ``jit``."""

    def flat_values(z):
        return stencil.flatten(stencil.values(z, problem, config, smoothing, cand))

    lin = stencil.linearize(x, problem, config, smoothing, cand)
    _, want_jvp = jax.jvp(flat_values, (x,), (dx,))
    _, pullback = jax.vjp(flat_values, x)
    (want_vjp,) = pullback(stencil.flatten(w))
    jac = jax.jacfwd(flat_values)(x)
    band = stencil.gauss_newton_band(lin, sigma, problem, config)
    return dict(
        jvp=(stencil.flatten(stencil.jvp(lin, dx, problem, config)), want_jvp),
        vjp=(stencil.vjp(lin, w, problem, config), want_vjp),
        band=(banded.dense(*band), jac.T @ (stencil.flatten(sigma)[:, None] * jac)))


_PRODUCTS = jax.jit(_products, static_argnums=(1, 7))


# The exact (unsmoothed) form of the point and horizontal layouts is slow-only: the segment
# layout (the default) keeps its exact form in the default run.
@pytest.mark.parametrize("name, smoothing", [
    pytest.param(name, smoothing, marks=[pytest.mark.slow] if smoothing is None
                 and name != "segments" else [], id=f"{smoothing}-{name}")
    for smoothing in (0.05, None) for name in sorted(CONFIGS)])
def test_stencil_products_match_autodiff(name, smoothing):
    for seed in (0, 1):
        problem, config, x, cand = _case(name, seed)
        shapes = stencil.values(x, problem, config, smoothing, cand)
        rng = np.random.default_rng(10 + seed)
        dx = jnp.asarray(rng.normal(size=x.shape))
        w = {k: jnp.asarray(rng.normal(size=v.shape)) for k, v in shapes.items()}
        sigma = {k: jnp.asarray(rng.uniform(0.1, 2.0, v.shape)) for k, v in shapes.items()}
        out = _PRODUCTS(problem, config, x, cand, dx, w, sigma, smoothing)
        for what, (got, want) in out.items():
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9, err_msg=what)


@pytest.mark.parametrize("block", [2, 3])
@pytest.mark.parametrize("nb", [1, 2, 5, 12, 23])
def test_banded_factor_solves_like_a_dense_solve(block, nb):
    rng = np.random.default_rng(block + 10 * nb)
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


def test_step_loop_equals_solve():
    # The shapes of tests/test_solver.py (its compiled solve is reused).
    scenario = paper_scenarios()[1]
    problem, config = scenario.problem(b=1.0), scenario.config(25)
    options = SolverOptions()
    want = solver.solve(problem, config, options)
    step = jax.jit(solver.step)
    state = jax.jit(solver.init, static_argnums=(1, 2))(problem, config, options)
    while not bool(solver.terminate(state)[0]):
        state = step(state)
    got = solver.finish(state)
    assert int(got.status) == int(want.status) == solver.Status.CONVERGED
    assert int(got.iterations) == int(want.iterations) == int(state.iteration)
    np.testing.assert_allclose(got.x, want.x, rtol=1e-12, atol=1e-12)
    # A step after the end changes nothing.
    again = step(state)
    np.testing.assert_array_equal(again.x, state.x)
    assert int(again.iteration) == int(state.iteration)
