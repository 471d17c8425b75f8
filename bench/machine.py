"""What the benchmarks record about the machine they ran on, and the thread settings they pin.

Import this module, and call :func:`pin_threads`, before jax is imported: XLA reads its flags
once.
"""

from __future__ import annotations

import os
import platform
import sys

XLA_CPU_FLAGS = "--xla_cpu_multi_thread_eigen=false"
"""The benchmarks' XLA flags: Eigen's own thread pool off. XLA:CPU still splits a program's
large loops over its intra-op pool (a thread per core), so a wide vmap on one device uses
more than one core; a program of small arrays runs on one."""


def pin_threads() -> None:
    """:data:`XLA_CPU_FLAGS`, and one thread for OpenBLAS/OpenMP/MKL (IPOPT's linear algebra),
    unless the environment already says otherwise."""
    os.environ.setdefault("XLA_FLAGS", XLA_CPU_FLAGS)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages, rounded to 0.01 (None where the OS has none)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def describe(script: str, argv: list[str] | None) -> dict:
    """The command line, platform, CPU count, jax version, thread settings and load average."""
    import jax

    return dict(command=f"python bench/{script} " + " ".join(sys.argv[1:] if argv is None
                                                              else argv),
                machine=platform.platform(), cpus=os.cpu_count(), jax=jax.__version__,
                load_start=load_average(),
                threads=f"XLA_FLAGS={os.environ.get('XLA_FLAGS')!r}, "
                        f"OPENBLAS/OMP/MKL_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")


def header(meta: dict) -> str:
    """The markdown sentence naming the command, the machine and the thread settings."""
    return (f"`{meta['command']}` on {meta['machine']}, {meta['cpus']} CPUs, jax {meta['jax']}, "
            f"load average {meta['load_start']} at the start. Threads: {meta['threads']}.")
