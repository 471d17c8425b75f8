"""Lanes over local devices: the 1-D ``"lanes"`` mesh, placement on it and ``shard_map``."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import numpy as np

from ..errors import InvalidProblemError
from .trees import PyTree

Devices = int | Sequence[jax.Device] | None
"""Devices to spread lanes over: None (every local device), a count, or the devices."""


def local_mesh(devices: Devices = None) -> jax.sharding.Mesh | None:
    """A 1-D :class:`jax.sharding.Mesh` with axis ``"lanes"`` over ``devices``.

    ``devices=None`` takes every local device; an int takes the first that many; a sequence is
    used as given. Returns ``None`` for a single device (no sharding needed).
    """
    if devices is None:
        devs = jax.local_devices()
    elif isinstance(devices, int):
        devs = jax.local_devices()[:devices]
        if len(devs) < devices:
            raise InvalidProblemError("devices", devices,
                                      f"only {len(jax.local_devices())} local devices")
    else:
        devs = list(devices)
    if len(devs) <= 1:
        return None
    return jax.sharding.Mesh(np.asarray(devs), ("lanes",))


def local_members(n: int) -> np.ndarray:
    """Indices of the members this process solves in a multi-host run (round robin)."""
    return np.arange(jax.process_index(), n, jax.process_count())


def shard_lanes(fn: Callable, mesh: jax.sharding.Mesh | None, n_args: int) -> Callable:
    """``shard_map`` over the lane axis of every argument but the first (the context)."""
    if mesh is None:
        return fn
    spec = jax.sharding.PartitionSpec
    return jax.shard_map(fn, mesh=mesh, in_specs=(spec(),) + (spec("lanes"),) * n_args,
                         out_specs=spec("lanes"), check_vma=False)


def put_replicated(tree: PyTree, mesh: jax.sharding.Mesh | None) -> PyTree:
    """``tree`` on the device, or a copy on every device of ``mesh``."""
    if mesh is None:
        return jax.device_put(tree)
    spec = jax.sharding.PartitionSpec()
    return jax.device_put(tree, jax.sharding.NamedSharding(mesh, spec))


def put_lanes(tree: PyTree, mesh: jax.sharding.Mesh | None) -> PyTree:
    """``tree`` split along its leading (lane) axis over the devices of ``mesh`` (as is
    without a mesh)."""
    if mesh is None:
        return tree
    spec = jax.sharding.PartitionSpec("lanes")
    return jax.device_put(tree, jax.sharding.NamedSharding(mesh, spec))
