"""Small numerical helpers shared by the NLP, the verifier, perception and the mission runner.

Everything works under ``jit`` and ``vmap``. The searches and polynomial powers also run on the
host: given numpy arrays (no JAX array among the inputs) they compute in numpy with a Python
loop, so the mission's host-side geometry neither dispatches JAX operations one by one nor
compiles a loop body per call; with JAX input they are ``jax.numpy`` with ``lax.fori_loop``.
Units follow the caller (metres and seconds in jaxavoid).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

GOLDEN = 0.6180339887498949
"""The golden ratio's conjugate, ``(sqrt(5) - 1) / 2``."""

_Array = jax.Array | np.ndarray
"""A JAX array (or tracer), or a numpy array on the host path."""


def array_module(*arrays: object) -> ModuleType:
    """``numpy`` when no input is a JAX array (or tracer), else ``jax.numpy``."""
    return jnp if any(isinstance(a, jax.Array) for a in arrays) else np


def _loop(iterations: int, body: Callable[[Any, Any], Any], init: Any, xp: ModuleType) -> Any:
    """``body(i, state)`` ``iterations`` times: ``lax.fori_loop`` for JAX, a Python loop on the
    host."""
    if xp is jnp:
        return jax.lax.fori_loop(0, iterations, body, init)
    state = init
    for i in range(iterations):
        state = body(i, state)
    return state


def golden_section(fun: Callable[[_Array], _Array], lo: npt.ArrayLike, hi: npt.ArrayLike,
                   iterations: int) -> tuple[_Array, _Array]:
    """Minimiser of a unimodal ``fun`` on ``[lo, hi]`` by golden-section search.

    Elementwise over arrays: ``fun`` maps an array of trial points shaped like ``lo`` to values
    of the same shape. Returns ``(x, fun(x))`` at the centre of the final bracket, whose width is
    ``GOLDEN ** iterations`` times the initial one. Numpy ``lo`` and ``hi`` run on the host.

    One new evaluation per iteration: the interior point that stays in the shrunk bracket is
    the new bracket's other interior point (the golden ratio's property), so its value is kept.
    """
    xp = array_module(lo, hi)
    a, b = xp.asarray(lo), xp.asarray(hi)
    c, d = b - GOLDEN * (b - a), a + GOLDEN * (b - a)

    def body(_, state):
        a, b, c, d, fc, fd = state
        left = fc <= fd
        a, b = xp.where(left, a, c), xp.where(left, d, b)
        new = xp.where(left, b - GOLDEN * (b - a), a + GOLDEN * (b - a))
        f_new = fun(new)
        return (a, b, xp.where(left, new, d), xp.where(left, c, new),
                xp.where(left, f_new, fd), xp.where(left, fc, f_new))

    a, b, *_ = _loop(iterations, body, (a, b, c, d, fun(c), fun(d)), xp)
    x = 0.5 * (a + b)
    return x, fun(x)


def golden_min(fun: Callable[[_Array], _Array], lo: npt.ArrayLike, hi: npt.ArrayLike,
               iterations: int) -> _Array:
    """Minimum of a unimodal ``fun`` on ``[lo, hi]``: the golden-section minimum, or an end
    point where that is lower (so a monotone function gives its exact end value)."""
    xp = array_module(lo, hi)
    _, inner = golden_section(fun, lo, hi, iterations)
    return xp.minimum(xp.minimum(fun(xp.asarray(lo)), fun(xp.asarray(hi))), inner)


def bisect_root(fun: Callable[[_Array], _Array], lo: npt.ArrayLike, hi: npt.ArrayLike,
                iterations: int) -> _Array:
    """Where ``fun`` turns negative in ``[lo, hi]`` (``fun(lo) >= 0 > fun(hi)``), by bisection.

    Elementwise like :func:`golden_section`; returns the right end of the final bracket (a point
    where ``fun < 0``), ``hi`` itself after zero iterations.
    """
    xp = array_module(lo, hi)

    def body(_, bracket):
        a, b = bracket
        mid = 0.5 * (a + b)
        neg = fun(mid) < 0
        return xp.where(neg, a, mid), xp.where(neg, mid, b)

    _, b = _loop(iterations, body, (xp.asarray(lo), xp.asarray(hi)), xp)
    return b


def powers(t: npt.ArrayLike, ncoef: int) -> _Array:
    """``(1, t, t^2, ..., t^(ncoef-1))`` along a new last axis: ``t (...)`` to ``(..., ncoef)``.

    Built by repeated products, so it is exact and differentiable at ``t = 0``. Numpy (or Python
    float) ``t`` gives a numpy array.
    """
    xp = array_module(t)
    t = xp.asarray(t)
    out = [xp.ones_like(t)]
    for _ in range(ncoef - 1):
        out.append(out[-1] * t)
    return xp.stack(out, axis=-1)


def polyval(coeffs: _Array, t: npt.ArrayLike) -> _Array:
    """``sum_i coeffs[..., i] t^i`` for ``coeffs (..., D)`` and ``t`` broadcastable to ``(...)``."""
    xp = array_module(coeffs, t)
    return xp.sum(coeffs * powers(t, coeffs.shape[-1]), axis=-1)


def safe_norm(v: jax.Array, axis: int | tuple[int, ...] = -1, eps: float = 1e-9) -> jax.Array:
    """Euclidean norm over ``axis`` that is differentiable at 0 and never exceeds the true norm
    (low by at most ``eps``, in the units of ``v``)."""
    return jnp.sqrt(jnp.sum(v * v, axis=axis) + eps * eps) - eps


def leg_frame(start: npt.ArrayLike,
              end: npt.ArrayLike) -> tuple[jax.Array, jax.Array, jax.Array]:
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


def smooth_max(values: Sequence[jax.Array],
               s: float | jax.Array | None) -> tuple[jax.Array, list[jax.Array]]:
    """Conservative smooth maximum of a list of equally shaped arrays, and its weights.

    Pairs are combined by ``m(a, b) = (a + b + sqrt((a - b)^2 + s^2) - s) / 2`` in a balanced
    tree. ``m`` lies in ``[max(a, b) - s / 2, max(a, b)]`` and is smooth, so the result is a
    lower bound of the exact max within ``s / 2`` per tree level (three levels for six values)
    and tends to it as ``s -> 0``; square roots only, no exponentials. ``s = None`` is the exact
    max, with the weight on the first maximal entry.

    Returns:
      ``(value, weights)``: the smooth max and the list of its derivatives with respect to each
      entry (non-negative, summing to 1).
    """
    if s is None:
        top = functools.reduce(jnp.maximum, values)
        weights, taken = [], jnp.zeros(top.shape, bool)
        for g in values:
            pick = (g == top) & ~taken
            weights.append(pick.astype(top.dtype))
            taken = taken | pick
        return top, weights
    level = [(v, [jnp.ones_like(v) if j == i else None for j in range(len(values))])
             for i, v in enumerate(values)]
    while len(level) > 1:
        nxt = []
        for k in range(0, len(level) - 1, 2):
            (a, wa), (b, wb) = level[k], level[k + 1]
            diff = a - b
            root = jnp.sqrt(diff * diff + s * s)
            da, db = 0.5 * (1.0 + diff / root), 0.5 * (1.0 - diff / root)
            merged = [None if x is None and y is None else
                      (0.0 if x is None else da * x) + (0.0 if y is None else db * y)
                      for x, y in zip(wa, wb, strict=True)]
            nxt.append((0.5 * (a + b + root - s), merged))
        if len(level) % 2:
            nxt.append(level[-1])
        level = nxt
    value, weights = level[0]
    return value, [jnp.zeros_like(value) if w is None else w for w in weights]
