"""Block Cholesky factorisation and solves of the pentadiagonal Newton matrix with a tf border.

The matrix (a :class:`~jaxavoid.nlp.stencil.Band`) has ``nb`` diagonal blocks of size ``bs``
(3, or 2 in horizontal-only mode), two sub-diagonals of blocks from the acceleration stencil,
and one border row and column for tf. The band part is factorised ``L L^T`` by one
``lax.scan`` over the block rows, with closed-form ``bs x bs`` Cholesky factors and triangular
solves written element by element: XLA fuses each step into a few kernels, and under ``vmap``
every operation is elementwise over the batch (no per-matrix LAPACK call). Triangular solves
rather than explicit block inverses keep the error growth at the square root of the pivot
blocks' condition number, which matters late in a solve, when the barrier weights span many
orders of magnitude.

Row j: ``L[j, j-2] = K[j, j-2] G_{j-2}^{-T}``,
``L[j, j-1] = (K[j, j-1] - L[j, j-2] L[j-1, j-2]^T) G_{j-1}^{-T}`` and
``G_j = chol(K[j, j] - L[j, j-1] L[j, j-1]^T - L[j, j-2] L[j, j-2]^T)``.

The border is eliminated by a Schur complement: with ``y_c = L^{-1} c``, ``K [x; t] = [r; r_t]``
gives ``t = (r_t - y_c . L^{-1} r) / (k_tt - |y_c|^2)`` and ``x = L^{-T} (L^{-1} r - y_c t)``.

The factor keeps the reciprocals of its pivots (one reciprocal square root each), so the
solves multiply instead of dividing: under XLA:CPU every division inside a scan step is a
kernel of its own, and this cut the kernels a step at batch 1 launches by a third.

Cost per factorisation O(nb bs^3), per solve O(nb bs^2); no dense matrix is formed.

A block cyclic reduction (pairs of points as 2 bs blocks, log2(nb) levels) was measured in its
place at nstep 50: 13 % faster per step at batch 1, 12 % slower per lane at batch 256 (8 times
the flops in its 2 bs blocks) and half again the compile time, so the scan stays.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp


class Factor(NamedTuple):
    """Cholesky factor of a band matrix with border.

    Attributes:
      chol: ``(nb, bs, bs)`` lower-triangular diagonal blocks ``G_j``.
      inverse_diagonal: ``(nb, bs)`` the reciprocals of their diagonals ``1 / G_j[i, i]``.
      sub1: ``(nb, bs, bs)`` blocks ``L[j, j-1]``. sub2: ``(nb, bs, bs)`` blocks ``L[j, j-2]``.
      border: ``(nb, bs)`` ``y_c = L^{-1} c``. schur: ``()`` ``k_tt - |y_c|^2``.
    """

    chol: jnp.ndarray
    inverse_diagonal: jnp.ndarray
    sub1: jnp.ndarray
    sub2: jnp.ndarray
    border: jnp.ndarray
    schur: jnp.ndarray


def _e(a: jnp.ndarray, i: int, j: int) -> jnp.ndarray:
    return a[..., i, j]


def _mat(rows: Sequence[Sequence[jnp.ndarray]]) -> jnp.ndarray:
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def _mul_t(a: jnp.ndarray, b: jnp.ndarray, n: int) -> jnp.ndarray:
    """``a b^T`` for ``n x n`` blocks, element by element."""
    return _mat([[sum(_e(a, i, k) * _e(b, j, k) for k in range(n)) for j in range(n)]
                 for i in range(n)])


def _matvec(a: jnp.ndarray, v: jnp.ndarray, n: int) -> jnp.ndarray:
    """``a v``."""
    return jnp.stack([sum(_e(a, i, k) * v[..., k] for k in range(n)) for i in range(n)], -1)


def _tmatvec(a: jnp.ndarray, v: jnp.ndarray, n: int) -> jnp.ndarray:
    """``a^T v``."""
    return jnp.stack([sum(_e(a, k, i) * v[..., k] for k in range(n)) for i in range(n)], -1)


def _chol(a: jnp.ndarray, n: int,
          floor: float | jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Lower Cholesky factor of an ``n x n`` SPD block and the reciprocals of its diagonal
    ``(..., n)``; pivots are floored at ``floor``. Each pivot costs one reciprocal square root
    and the rest are products: a division's result is kept in memory for every use, so under
    XLA:CPU each one would be a kernel of its own inside the scan."""
    g = [[None] * n for _ in range(n)]
    inv = [None] * n
    zero = jnp.zeros_like(_e(a, 0, 0))
    for j in range(n):
        pivot = jnp.maximum(_e(a, j, j) - sum(g[j][k] * g[j][k] for k in range(j)), floor)
        inv[j] = jax.lax.rsqrt(pivot)
        g[j][j] = pivot * inv[j]
        for i in range(j + 1, n):
            g[i][j] = (_e(a, i, j) - sum(g[i][k] * g[j][k] for k in range(j))) * inv[j]
    return (_mat([[g[i][j] if j <= i else zero for j in range(n)] for i in range(n)]),
            jnp.stack(inv, -1))


def _lower_solve(g: jnp.ndarray, inv: jnp.ndarray, v: jnp.ndarray, n: int) -> jnp.ndarray:
    """``g^{-1} v`` for lower-triangular ``g`` (``inv`` the reciprocals of its diagonal) and a
    vector ``v (..., n)``."""
    y = []
    for i in range(n):
        y.append((v[..., i] - sum(_e(g, i, k) * y[k] for k in range(i))) * inv[..., i])
    return jnp.stack(y, -1)


def _upper_solve(g: jnp.ndarray, inv: jnp.ndarray, v: jnp.ndarray, n: int) -> jnp.ndarray:
    """``g^{-T} v`` for lower-triangular ``g``."""
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (v[..., i] - sum(_e(g, k, i) * x[k] for k in range(i + 1, n))) * inv[..., i]
    return jnp.stack(x, -1)


def _right_solve_t(a: jnp.ndarray, g: jnp.ndarray, inv: jnp.ndarray, n: int) -> jnp.ndarray:
    """``a g^{-T}``: each row of ``a`` solved against ``g`` (lower triangular)."""
    return jnp.stack([_lower_solve(g, inv, a[..., i, :], n) for i in range(n)], -2)


def factor(diag: jnp.ndarray, sub1: jnp.ndarray, sub2: jnp.ndarray, border: jnp.ndarray,
           corner: jnp.ndarray, floor: float | jnp.ndarray | None = None) -> Factor:
    """Factorises the band matrix (blocks as in :class:`~jaxavoid.nlp.stencil.Band`, of size
    ``bs``: ``diag, sub1, sub2 (nb, bs, bs)``, ``border (nb, bs)``, ``corner ()``).

    ``floor`` (default: the dtype's smallest normal number) bounds the pivots from below, so
    round-off cannot take a square root of a negative number.
    """
    n = diag.shape[-1]
    if floor is None:
        floor = jnp.finfo(diag.dtype).tiny
    eye = jnp.eye(n, dtype=diag.dtype)
    ones_v = jnp.ones_like(border[0])
    zeros_m = jnp.zeros_like(diag[0])
    zeros_v = jnp.zeros_like(border[0])

    def step(carry, row):
        # G_{j-1} and G_{j-2} with their inverse diagonals, L[j-1, j-2], y_c at j-1 and j-2
        g1, i1, g2, i2, f1_prev, y1, y2 = carry
        d, a1, a2, c = row
        f2 = _right_solve_t(a2, g2, i2, n)
        f1 = _right_solve_t(a1 - _mul_t(f2, f1_prev, n), g1, i1, n)
        g, inv = _chol(d - _mul_t(f1, f1, n) - _mul_t(f2, f2, n), n, floor)
        y = _lower_solve(g, inv, c - _matvec(f1, y1, n) - _matvec(f2, y2, n), n)
        return (g, inv, g1, i1, f1, y, y1), (g, inv, f1, f2, y)

    init = (eye, ones_v, eye, ones_v, zeros_m, zeros_v, zeros_v)
    _, (chol, inv, f1, f2, yc) = jax.lax.scan(step, init, (diag, sub1, sub2, border))
    return Factor(chol, inv, f1, f2, yc, corner - jnp.sum(yc * yc))


def solve(fac: Factor, rhs: jnp.ndarray) -> jnp.ndarray:
    """Solves ``K x = rhs`` for ``rhs (nb * bs + 1,)`` (points row-major, then tf); ``x`` has
    the same layout."""
    nb, n = fac.border.shape
    r = rhs[:-1].reshape(nb, n)
    zeros_v = jnp.zeros_like(fac.border[0])

    def forward(carry, row):
        y1, y2 = carry
        g, inv, f1, f2, b = row
        y = _lower_solve(g, inv, b - _matvec(f1, y1, n) - _matvec(f2, y2, n), n)
        return (y, y1), y

    _, y = jax.lax.scan(forward, (zeros_v, zeros_v),
                        (fac.chol, fac.inverse_diagonal, fac.sub1, fac.sub2, r))
    t = (rhs[-1] - jnp.sum(fac.border * y)) / fac.schur
    z = y - fac.border * t
    zeros_m = jnp.zeros_like(fac.chol[0])
    # Row j of the back substitution needs L[j+1, j] and L[j+2, j].
    next1 = jnp.concatenate([fac.sub1[1:], zeros_m[None]], 0)
    next2 = jnp.concatenate([fac.sub2[2:], zeros_m[None], zeros_m[None]], 0)[:nb]

    def backward(carry, row):
        x1, x2 = carry  # x_{j+1}, x_{j+2}
        g, inv, l1, l2, b = row
        x = _upper_solve(g, inv, b - _tmatvec(l1, x1, n) - _tmatvec(l2, x2, n), n)
        return (x, x1), x

    _, x = jax.lax.scan(backward, (zeros_v, zeros_v),
                        (fac.chol, fac.inverse_diagonal, next1, next2, z), reverse=True)
    return jnp.concatenate([x.reshape(-1), t[None]])


def dense(diag: jnp.ndarray, sub1: jnp.ndarray, sub2: jnp.ndarray, border: jnp.ndarray,
          corner: jnp.ndarray) -> jnp.ndarray:
    """The dense ``(nb * bs + 1, nb * bs + 1)`` matrix of a band (blocks as in :func:`factor`;
    for tests and diagnosis only)."""
    nb, n = border.shape
    k = jnp.zeros((nb * n + 1, nb * n + 1), diag.dtype)
    for j in range(nb):
        k = k.at[j * n:(j + 1) * n, j * n:(j + 1) * n].set(diag[j])
        for off, blocks in ((1, sub1), (2, sub2)):
            if j - off >= 0:
                k = k.at[j * n:(j + 1) * n, (j - off) * n:(j - off + 1) * n].set(blocks[j])
                k = k.at[(j - off) * n:(j - off + 1) * n, j * n:(j + 1) * n].set(blocks[j].T)
    k = k.at[:-1, -1].set(border.reshape(-1)).at[-1, :-1].set(border.reshape(-1))
    return k.at[-1, -1].set(corner)
