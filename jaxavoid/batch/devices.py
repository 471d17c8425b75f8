"""Lanes over local devices: the 1-D ``"lanes"`` mesh, placement on it and ``shard_map``, and
one CPU device per core (:func:`use_cpu_cores`)."""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence

import jax
import numpy as np

from ..errors import InvalidProblemError
from .trees import PyTree

Devices = int | Sequence[jax.Device] | None
"""Devices to spread lanes over: None (every local device), a count, or the devices."""


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def use_cpu_cores(count: int | None = None) -> int:
    """Makes JAX's CPU backend ``count`` devices (default :func:`usable_cores`), so that a lane
    pool on the CPU spreads its lanes over the cores, a device each; returns the CPU devices
    in use.

    XLA:CPU runs one device's program on one core, splitting only large loops over the others.
    On a 2-core CPU, 256 random rooms at nstep 50 solved 1.38 times as fast over two devices,
    in tiles of :data:`~jaxavoid.batch.policy.CPU_TILE_LANES` lanes, as on one, and 64 rooms
    1.23 times (``python bench/cores.py``, ``bench/results/cores.md``). Call it right after
    ``import jax``, before
    any JAX operation: the device count is fixed once the backend starts. Called later with
    another count it changes nothing and warns. Every CLI command calls it.
    """
    import jax

    count = usable_cores() if count is None else count
    if not isinstance(count, int) or count < 1:
        raise InvalidProblemError("count", count, "must be None or an integer >= 1")
    try:
        jax.config.update("jax_num_cpu_devices", count)
    except RuntimeError:
        warnings.warn(f"use_cpu_cores({count}) came after JAX started; its CPU devices stay "
                      "as they are", RuntimeWarning, stacklevel=2)
    return len(jax.devices("cpu"))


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
