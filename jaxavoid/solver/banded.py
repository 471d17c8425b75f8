"""Block cyclic-reduction factorisation and solves of the pentadiagonal Newton matrix with a
tf border.

The matrix (a :class:`~jaxavoid.nlp.stencil.Band`) has ``nb`` diagonal blocks of size ``bs``
(3, or 2 in horizontal-only mode), two sub-diagonals of blocks from the acceleration stencil,
and one border row and column for tf. Pairs of points make ``2 bs`` super-blocks, so the band
part is block tridiagonal with ``N = ceil(nb / 2)`` blocks, padded with identity blocks to
``2^k - 1``.

Cyclic reduction eliminates the even-numbered blocks in terms of the odd ones, which leaves a
block tridiagonal system of half the size, ``k - 1`` times, then solves the last block. With
``D`` the diagonal and ``L_i = K[i, i-1]`` the sub-diagonal blocks of a level, each eliminated
block ``e`` keeps ``G^{-1}`` (``G G^T = D_e``, closed-form Cholesky with floored pivots),
``V_l = G^{-1} L_e`` and ``V_r = G^{-1} L_{e+1}^T``; a kept block ``k = e + 1`` becomes
``D_k - V_r(e)^T V_r(e) - V_l(e + 2)^T V_l(e + 2)`` with the sub-diagonal
``-V_r(e)^T V_l(e)``. A solve reduces the right-hand side level by level (``y_e = G^{-1} b_e``,
``b_k - V_r(e)^T y_e - V_l(e + 2)^T y_{e+2}``) and substitutes back
(``x_e = G^{-T} (y_e - V_l x_{e-1} - V_r x_{e+1})``). This is the block Cholesky
factorisation of the matrix in odd-even order: the updates are Gram products of the factor's
blocks, so round-off keeps the reduced blocks positive definite as Cholesky does (updates
``L D^{-1} L^T`` through explicit block inverses lost that on the ill-conditioned matrices of
a solve's last iterations).

Every level is a handful of array operations over all its blocks (and, under ``vmap``, over
the batch), where the previous form, a ``lax.scan`` over the ``nb`` block rows (commit
8acb5d4), launched about fifty small kernels per row on XLA:CPU. At nstep 50 one factorisation
with two solves took 29 us against 59 us for the scan (``python bench/factor_forms.py``, batch
1), and a solver iteration on the paper cases about 0.145 ms against 0.175 ms; at batch 256 it
costs about 2 us more per problem (the 6x6 super-blocks and the padding take more flops),
and the first solve compiles about 1 s longer.

The border is eliminated by a Schur complement: with ``y = K_pp^{-1} c``, ``K [x; t] = [r; r_t]``
gives ``t = (r_t - c . K_pp^{-1} r) / (k_tt - c . y)`` and ``x = K_pp^{-1} r - y t``.

Cost per factorisation O(nb bs^3), per solve O(nb bs^2); no dense matrix is formed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp


class Factor(NamedTuple):
    """Cyclic-reduction factor of a band matrix with border (``N`` super-blocks of size ``B =
    2 bs``, ``N = 2^k - 1``).

    Attributes:
      levels: per reduction level, ``(G^{-1} (E, B, B), V_l (E, B, B), V_r (E, B, B))`` of its
        ``E`` eliminated blocks, largest level first (see the module docstring).
      inverse: ``(1, B, B)`` the inverse ``G^{-1}`` of the last block's Cholesky factor.
      coupling: ``(N, B)`` the border column ``c`` in super-block layout.
      border: ``(N, B)`` ``y = K_pp^{-1} c``. schur: ``()`` ``k_tt - c . y``.
    """

    levels: tuple[tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray], ...]
    inverse: jnp.ndarray
    coupling: jnp.ndarray
    border: jnp.ndarray
    schur: jnp.ndarray


def _e(a: jnp.ndarray, i: int, j: int) -> jnp.ndarray:
    return a[..., i, j]


def _mat(rows: Sequence[Sequence[jnp.ndarray]]) -> jnp.ndarray:
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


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


def _t(a: jnp.ndarray) -> jnp.ndarray:
    return jnp.swapaxes(a, -1, -2)


def _mm(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    return jnp.einsum("...ij,...jk->...ik", a, b)


def _mv(a: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
    return jnp.einsum("...ij,...j->...i", a, v)


def _mtv(a: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
    return jnp.einsum("...ji,...j->...i", a, v)


def _mtm(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    return jnp.einsum("...ki,...kj->...ij", a, b)


def _chol_inverse(a: jnp.ndarray, n: int, floor: float | jnp.ndarray) -> jnp.ndarray:
    """``G^{-1}`` of the closed-form Cholesky factor ``G`` of ``n x n`` SPD blocks ``(..., n,
    n)``, lower triangular and written element by element."""
    g, inv = _chol(a, n, floor)
    x = [[None] * n for _ in range(n)]
    zero = jnp.zeros_like(_e(g, 0, 0))
    for j in range(n):
        x[j][j] = inv[..., j]
        for i in range(j + 1, n):
            x[i][j] = -sum(_e(g, i, k) * x[k][j] for k in range(j, i)) * inv[..., i]
    return _mat([[x[i][j] if j <= i else zero for j in range(n)] for i in range(n)])


def _super_blocks(diag: jnp.ndarray, sub1: jnp.ndarray, sub2: jnp.ndarray,
                  border: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray, jnp.ndarray]:
    """The band as block tridiagonal ``(D (N, 2 bs, 2 bs), L (N, 2 bs, 2 bs), c (N, 2 bs))``
    over pairs of points, padded with identity blocks to ``N = 2^k - 1``."""
    nb, bs = border.shape
    size = 2 ** math.ceil(math.log2(-(-nb // 2) + 1)) - 1
    pad = 2 * size - nb
    zeros = jnp.zeros((pad, bs, bs), diag.dtype)
    diag = jnp.concatenate([diag, zeros + jnp.eye(bs, dtype=diag.dtype)])
    sub1, sub2 = jnp.concatenate([sub1, zeros]), jnp.concatenate([sub2, zeros])
    border = jnp.concatenate([border, jnp.zeros((pad, bs), border.dtype)])
    # point 2J couples to 2J-2 (sub2) and 2J-1 (sub1); point 2J+1 to 2J-1 (sub2) and 2J (sub1)
    d = jnp.concatenate([jnp.concatenate([diag[0::2], _t(sub1[1::2])], -1),
                         jnp.concatenate([sub1[1::2], diag[1::2]], -1)], -2)
    low = jnp.concatenate([jnp.concatenate([sub2[0::2], sub1[0::2]], -1),
                           jnp.concatenate([jnp.zeros_like(sub2[1::2]), sub2[1::2]], -1)], -2)
    return d, low, border.reshape(size, 2 * bs)


def factor(diag: jnp.ndarray, sub1: jnp.ndarray, sub2: jnp.ndarray, border: jnp.ndarray,
           corner: jnp.ndarray, floor: float | jnp.ndarray | None = None) -> Factor:
    """Factorises the band matrix (blocks as in :class:`~jaxavoid.nlp.stencil.Band`, of size
    ``bs``: ``diag, sub1, sub2 (nb, bs, bs)``, ``border (nb, bs)``, ``corner ()``).

    ``floor`` (default: the dtype's smallest normal number) bounds the Cholesky pivots of the
    blocks from below, so round-off cannot take a square root of a negative number.
    """
    if floor is None:
        floor = jnp.finfo(diag.dtype).tiny
    d, low, c = _super_blocks(diag, sub1, sub2, border)
    n = d.shape[-1]
    levels = []
    while d.shape[0] > 1:
        g_inv = _chol_inverse(d[0::2], n, floor)
        kept_low = low[1::2]
        v_left = _mm(g_inv, low[0::2])
        v_right = _mm(g_inv, _t(jnp.concatenate([kept_low, jnp.zeros_like(kept_low[:1])])))
        d = d[1::2] - _mtm(v_right[:-1], v_right[:-1]) - _mtm(v_left[1:], v_left[1:])
        low = -_mtm(v_right[:-1], v_left[:-1])
        levels.append((g_inv, v_left, v_right))
    g_inv = _chol_inverse(d, n, floor)
    y = _solve_points(tuple(levels), g_inv, c)
    return Factor(tuple(levels), g_inv, c, y, corner - jnp.sum(c * y))


def _solve_points(levels: tuple, g_inv: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """``K_pp^{-1} b`` for ``b (N, B)`` in super-block layout."""
    reduced = []
    for inv, v_left, v_right in levels:
        y_e = _mv(inv, b[0::2])
        b = b[1::2] - _mtv(v_right[:-1], y_e[:-1]) - _mtv(v_left[1:], y_e[1:])
        reduced.append(y_e)
    x = _mtv(g_inv, _mv(g_inv, b))
    for (inv, v_left, v_right), y_e in zip(reversed(levels), reversed(reduced), strict=True):
        zero = jnp.zeros_like(x[:1])
        x_e = _mtv(inv, y_e - _mv(v_left, jnp.concatenate([zero, x]))
                   - _mv(v_right, jnp.concatenate([x, zero])))
        x = jnp.concatenate([jnp.stack([x_e[:-1], x], 1).reshape(-1, x.shape[-1]), x_e[-1:]])
    return x


def solve(fac: Factor, rhs: jnp.ndarray) -> jnp.ndarray:
    """Solves ``K x = rhs`` for ``rhs (nb * bs + 1,)`` (points row-major, then tf); ``x`` has
    the same layout."""
    size, n = fac.coupling.shape
    points = rhs.shape[0] - 1
    r = jnp.concatenate([rhs[:-1], jnp.zeros(size * n - points, rhs.dtype)]).reshape(size, n)
    z = _solve_points(fac.levels, fac.inverse, r)
    t = (rhs[-1] - jnp.sum(fac.coupling * z)) / fac.schur
    x = z - fac.border * t
    return jnp.concatenate([x.reshape(-1)[:points], t[None]])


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
