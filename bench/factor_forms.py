"""Factor forms of the Newton matrix, timed inside one compiled loop at batch 1 (issue 10).

The solver's block scan (``jaxavoid.solver.banded``: 3x3 blocks, two sub-diagonals, the tf
border by a Schur complement) against a dense Cholesky of the same matrix and a super-block
factor (``--points`` points per block: block tridiagonal, LAPACK per block), each doing one
factorisation and two solves, ``--iters`` times in a ``fori_loop`` (each call depending on
the last), on a seeded random band of the nstep-50 shape (48 point blocks). Prints the error
against the dense answer and microseconds per factorisation with two solves.

    python bench/factor_forms.py
"""

from __future__ import annotations

import machine

machine.pin_threads()

import argparse  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)
from jax.scipy.linalg import cho_factor, cho_solve, solve_triangular  # noqa: E402

from jaxavoid.solver import banded  # noqa: E402

BLOCKS, SIZE = 48, 3


def random_band(seed: int = 0) -> tuple:
    """``(diag, sub1, sub2, border, corner)`` of a positive definite band with a tf border."""
    rng = np.random.default_rng(seed)
    diag = rng.standard_normal((BLOCKS, SIZE, SIZE))
    diag = diag @ diag.transpose(0, 2, 1) + 6.0 * np.eye(SIZE)
    sub1 = 0.5 * rng.standard_normal((BLOCKS, SIZE, SIZE))
    sub2 = 0.3 * rng.standard_normal((BLOCKS, SIZE, SIZE))
    sub1[0], sub2[:2] = 0.0, 0.0
    border = 0.1 * rng.standard_normal((BLOCKS, SIZE))
    return tuple(jnp.asarray(v) for v in (diag, sub1, sub2, border, np.array(10.0)))


def scan_form(band, rhs):
    fac = banded.factor(*band)
    return banded.solve(fac, banded.solve(fac, rhs))


def dense_form(band, rhs):
    factor = cho_factor(banded.dense(*band), lower=True)
    return cho_solve(factor, cho_solve(factor, rhs))


def super_block_form(band, rhs, points: int):
    """Block-tridiagonal Cholesky over blocks of ``points`` points (the blocks are taken from
    the dense matrix, which this form would assemble directly in the solver)."""
    size, count = points * SIZE, BLOCKS // points
    k = banded.dense(*band)
    n = BLOCKS * SIZE
    blocks = k[:n, :n].reshape(count, size, count, size)
    diag = jnp.stack([blocks[i, :, i, :] for i in range(count)])
    lower = jnp.stack([blocks[i, :, i - 1, :] if i else jnp.zeros((size, size))
                       for i in range(count)])
    border = band[3].reshape(count, size)

    def factor_row(carry, row):
        g_prev, y_prev = carry
        d, b, c = row
        link = solve_triangular(g_prev, b.T, lower=True).T
        g = jnp.linalg.cholesky(d - link @ link.T)
        y = solve_triangular(g, c - link @ y_prev, lower=True)
        return (g, y), (g, link, y)

    _, (chol, links, yc) = jax.lax.scan(factor_row, (jnp.eye(size), jnp.zeros(size)),
                                        (diag, lower, border))
    schur = band[4] - jnp.sum(yc * yc)
    after = jnp.concatenate([links[1:], jnp.zeros((1, size, size))])

    def solve(r):
        def forward(y_prev, row):
            g, link, b = row
            y = solve_triangular(g, b - link @ y_prev, lower=True)
            return y, y

        _, y = jax.lax.scan(forward, jnp.zeros(size), (chol, links, r[:-1].reshape(count, size)))
        t = (r[-1] - jnp.sum(yc * y)) / schur

        def backward(x_next, row):
            g, link, b = row
            x = solve_triangular(g.T, b - link.T @ x_next, lower=False)
            return x, x

        _, x = jax.lax.scan(backward, jnp.zeros(size), (chol, after, y - yc * t), reverse=True)
        return jnp.concatenate([x.reshape(-1), t[None]])

    return solve(solve(rhs))


def in_loop_seconds(form, band, rhs, iters: int, reps: int = 5) -> float:
    """Seconds per call of ``form`` inside one compiled loop of ``iters`` dependent calls."""

    @jax.jit
    def loop(band, rhs):
        def body(i, acc):
            diag = band[0] + (1e-12 * i) * jnp.eye(SIZE)
            return acc + form((diag,) + band[1:], rhs + 1e-12 * acc)
        return jax.lax.fori_loop(0, iters, body, jnp.zeros_like(rhs))

    jax.block_until_ready(loop(band, rhs))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(loop(band, rhs))
        times.append(time.perf_counter() - t0)
    return min(times) / iters


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iters", type=int, default=300)
    parser.add_argument("--points", type=int, default=8, help="points per super-block")
    args = parser.parse_args(argv)
    band = random_band()
    rhs = jnp.asarray(np.random.default_rng(1).standard_normal(BLOCKS * SIZE + 1))
    forms = {"block scan (solver)": scan_form, "dense Cholesky": dense_form,
             f"super-block ({args.points} points)":
                 lambda b, r: super_block_form(b, r, args.points)}
    reference = jax.jit(dense_form)(band, rhs)
    print(f"{machine.header(machine.describe('factor_forms.py', argv))}")
    for name, form in forms.items():
        error = float(jnp.max(jnp.abs(jax.jit(form)(band, rhs) - reference)))
        us = 1e6 * in_loop_seconds(form, band, rhs, args.iters)
        print(f"{name:24s} {us:7.1f} us per factorisation + 2 solves  (max error {error:.1e})")


if __name__ == "__main__":
    main()
