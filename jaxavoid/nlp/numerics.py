"""Small numerical helpers shared by the NLP, the verifier, perception and the mission runner.

Everything is ``jax.numpy`` and works under ``jit`` and ``vmap``; numpy inputs are accepted.
Units follow the caller (metres and seconds in jaxavoid).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

GOLDEN = 0.6180339887498949
"""The golden ratio's conjugate, ``(sqrt(5) - 1) / 2``."""


def golden_section(fun, lo, hi, iterations: int):
    """Minimiser of a unimodal ``fun`` on ``[lo, hi]`` by golden-section search.

    Elementwise over arrays: ``fun`` maps an array of trial points shaped like ``lo`` to values
    of the same shape. Returns ``(x, fun(x))`` at the centre of the final bracket, whose width is
    ``GOLDEN ** iterations`` times the initial one.
    """

    def body(_, bracket):
        a, b = bracket
        c = b - GOLDEN * (b - a)
        d = a + GOLDEN * (b - a)
        left = fun(c) <= fun(d)
        return jnp.where(left, a, c), jnp.where(left, d, b)

    a, b = jax.lax.fori_loop(0, iterations, body, (jnp.asarray(lo), jnp.asarray(hi)))
    x = 0.5 * (a + b)
    return x, fun(x)


def golden_min(fun, lo, hi, iterations: int):
    """Minimum of a unimodal ``fun`` on ``[lo, hi]``: the golden-section minimum, or an end
    point where that is lower (so a monotone function gives its exact end value)."""
    _, inner = golden_section(fun, lo, hi, iterations)
    return jnp.minimum(jnp.minimum(fun(jnp.asarray(lo)), fun(jnp.asarray(hi))), inner)


def powers(t, ncoef: int):
    """``(1, t, t^2, ..., t^(ncoef-1))`` along a new last axis: ``t (...)`` to ``(..., ncoef)``.

    Built by repeated products, so it is exact and differentiable at ``t = 0``.
    """
    t = jnp.asarray(t)
    out = [jnp.ones_like(t)]
    for _ in range(ncoef - 1):
        out.append(out[-1] * t)
    return jnp.stack(out, axis=-1)


def polyval(coeffs, t):
    """``sum_i coeffs[..., i] t^i`` for ``coeffs (..., D)`` and ``t`` broadcastable to ``(...)``."""
    return jnp.sum(coeffs * powers(t, coeffs.shape[-1]), axis=-1)


def safe_norm(v, axis=-1, eps=1e-9):
    """Euclidean norm that is differentiable at 0 and never exceeds the true norm."""
    return jnp.sqrt(jnp.sum(v * v, axis=axis) + eps * eps) - eps


def leg_frame(start, end):
    """Unit vectors ``(along, side, up)`` of the leg ``start -> end``, each ``(..., 3)``.

    ``side`` is horizontal and points to the left of the direction of travel; a leg with no
    horizontal extent (vertical, below 1e-9 m) takes ``side = +x``. ``along`` of a zero-length
    leg is ``+x`` too. ``up`` is ``+z``.
    """
    start = jnp.asarray(start)
    end = jnp.asarray(end)
    d = end - start
    length = jnp.linalg.norm(d, axis=-1, keepdims=True)
    ex = jnp.zeros_like(d).at[..., 0].set(1.0)
    along = jnp.where(length > 1e-9, d / jnp.where(length > 1e-9, length, 1.0), ex)
    horiz = jnp.stack([-d[..., 1], d[..., 0], jnp.zeros_like(d[..., 0])], axis=-1)
    hn = jnp.linalg.norm(horiz, axis=-1, keepdims=True)
    side = jnp.where(hn > 1e-9, horiz / jnp.where(hn > 1e-9, hn, 1.0), ex)
    up = jnp.zeros_like(d).at[..., 2].set(1.0)
    return along, side, up
