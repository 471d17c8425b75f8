"""Pytree helpers for batched problems on the host: size, index, stack, broadcast (numpy)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import numpy as np

from ..errors import InvalidProblemError

PyTree = Any
"""A JAX pytree: nested tuples, lists, dicts and NamedTuples (e.g. a Problem) of arrays."""


def batch_size(tree: PyTree) -> int:
    """Length of the leading axis shared by every leaf of ``tree``."""
    sizes = {np.shape(x)[0] for x in jax.tree_util.tree_leaves(tree)}
    if len(sizes) != 1:
        raise InvalidProblemError("batch", sorted(sizes), "leaves disagree on the batch size")
    return sizes.pop()


def take(tree: PyTree, index: int | np.ndarray) -> PyTree:
    """Rows ``index`` of every leaf (numpy on the host)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[index], tree)


def stack(trees: Sequence[PyTree]) -> PyTree:
    """Stacks equal-shaped pytrees (e.g. problems) along a new leading axis (numpy)."""
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *trees)


def broadcast(tree: PyTree, n: int) -> PyTree:
    """``n`` copies of an unbatched pytree along a new leading axis (numpy)."""
    def rep(x):
        x = np.asarray(x)
        return np.broadcast_to(x, (n,) + x.shape).copy()

    return jax.tree_util.tree_map(rep, tree)


def to_host(tree: PyTree) -> PyTree:
    """Every leaf as a numpy array."""
    return jax.tree_util.tree_map(np.asarray, tree)


def concat(trees: Sequence[PyTree]) -> PyTree:
    """Concatenates batched pytrees along the leading axis (numpy)."""
    return jax.tree_util.tree_map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *trees)
