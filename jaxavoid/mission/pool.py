"""Many missions at once: a pool of processes, each flying missions one after another.

A mission's closed loop is sequential host code (sensing, decisions, and with
``dynamics="mujoco"`` the MuJoCo steps and the controller at the control rate), so the way to
use several cores is several processes. ``mujoco.rollout`` is not used: it steps open-loop
control sequences (or a compiled policy) in C, while our controller and decisions run in
Python between steps. Each worker process compiles the solver once per shape it meets (or
loads it from the persistent compilation cache when ``cache_dir`` is given) and keeps it for
the missions that follow. Workers start with ``spawn``, so no JAX state is forked.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import multiprocessing
import os
from collections.abc import Sequence

from ..errors import JaxavoidError, MissionOptionsError
from ..world.scenario import Scenario
from .runner import MissionOptions, run_mission
from .summary import MissionResult


def _start_worker(cache_dir: str | None) -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    if cache_dir:
        jax.config.update("jax_compilation_cache_dir", cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


_WARMED: set = set()
"""The (room type, nstep, dynamics) shapes this process has flown once."""


def _fly(job: tuple[Scenario, MissionOptions], warm: bool = False,
         errors: str = "raise") -> MissionResult | JaxavoidError:
    scenario, options = job
    shape = (scenario.horizontal_only, options.nstep, options.dynamics)
    try:
        if warm and shape not in _WARMED:
            run_mission(*job)  # compiles everything this shape's missions use
            _WARMED.add(shape)
        return run_mission(*job)
    except JaxavoidError as e:
        if errors == "raise":
            raise
        return e


def run_missions(jobs: Sequence[tuple[Scenario, MissionOptions]], workers: int | None = None,
                 cache_dir: str | None = None, warm: bool = False,
                 errors: str = "raise") -> list[MissionResult | JaxavoidError]:
    """Flies every ``(scenario, options)`` of ``jobs`` with :func:`run_mission`, in
    ``workers`` processes (default: the CPU count, at most the number of jobs); returns the
    results in the order of ``jobs``. ``workers=1`` flies them in this process (which must
    have float64 on). ``cache_dir``: the workers' persistent compilation cache (None: off;
    the calling process's settings are not inherited by spawned workers). ``warm``: a process
    flies the first job of each shape (room type, nstep, dynamics) twice and returns the
    second flight, so every result's ``wall_time`` leaves compilation out.

    ``errors``: ``"raise"`` re-raises the first typed error of a job (a
    :class:`~jaxavoid.errors.PreflightError`, say), in job order; ``"return"`` puts each
    job's error in its place in the list.

    Raises:
      JaxavoidError: with ``errors="raise"``, a job's; ``MissionOptionsError`` for an
        ``errors`` value other than ``"raise"`` or ``"return"``.
    """
    if errors not in ("raise", "return"):
        raise MissionOptionsError("errors", errors, "must be 'raise' or 'return'")
    jobs = list(jobs)
    workers = min(workers or os.cpu_count() or 1, max(len(jobs), 1))
    fly = functools.partial(_fly, warm=warm, errors=errors)
    if workers <= 1:
        return [fly(job) for job in jobs]
    context = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker,
                                initargs=(cache_dir,)) as pool:
        return list(pool.map(fly, jobs))
