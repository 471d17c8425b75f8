"""What every sub-command shares: the JAX set-up, common flags, progress, output fall-backs.

* :func:`setup_jax`: 64-bit mode (unless ``--dtype float32``) and JAX's persistent compilation
  cache (``--cache-dir``, else ``$JAXAVOID_CACHE_DIR``, else ``~/.cache/jaxavoid/jax``; off with
  ``--no-cache``), for every command, before any array is created;
* :func:`add_cache_options`, :func:`add_mission_options`, :func:`add_batch_options`: the flags;
* :class:`Spinner`: a phase of work with its elapsed time on stderr (animated on a terminal,
  one line at the start and one at the end otherwise); :func:`compiling` is the phase that
  compiles the solver (:data:`COMPILE_MESSAGE`); :class:`BatchProgress` shows that phase until a
  batch's first member is done, then a bar;
* :func:`write_or_fallback`: writes a command's results where asked, or, when that fails after
  the work, to a fresh directory under the temporary directory, and says where.

Exit codes of every command: 0 success, 1 the work ran but did not succeed (a mission that is
not completed and safe, unconverged sweep cells), 2 bad input (nothing computed), 3 the results
could not be written where asked and were saved to the fall-back directory instead.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import threading
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from ..cache import DEFAULT_CACHE_DIR, enable_compilation_cache

if TYPE_CHECKING:
    from ..batch.policy import IterationPolicy

Written = TypeVar("Written")

COMPILE_MESSAGE = "compiling (first call; cached for next time)"
EXIT_FALLBACK = 3


class Subparsers(Protocol):
    """What ``argparse.ArgumentParser.add_subparsers`` returns, as the commands use it."""

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        """Adds the parser of sub-command ``name``."""


def setup_jax(args: argparse.Namespace | None = None) -> ModuleType:
    """Makes a CPU device per core (:func:`jaxavoid.batch.use_cpu_cores`; nothing changes once
    JAX has started, as in a test that calls the CLI in-process), enables float64 (unless
    ``args.dtype == "float32"``) and the persistent compilation cache.

    Returns the ``jax`` module. The cache directory is ``args.cache_dir``, else
    ``$JAXAVOID_CACHE_DIR``, else ``~/.cache/jaxavoid/jax``; ``args.no_cache`` turns it off. A
    directory that cannot be created leaves the cache off with a warning.
    """
    import jax

    from ..batch.devices import use_cpu_cores

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        use_cpu_cores()
    if getattr(args, "dtype", "float64") == "float64":
        jax.config.update("jax_enable_x64", True)
    if getattr(args, "no_cache", False):
        return jax
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        enable_compilation_cache(getattr(args, "cache_dir", None))
    for w in caught:  # read-only home: run without the cache
        print(f"warning: {w.message}", file=sys.stderr)
    return jax


def point_argument(text: str) -> tuple:
    """An ``x,y,z`` command-line point in metres (argparse ``type``)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: expected x,y,z in metres, e.g. 1.0,2.5,1.2")
    return values


def add_cache_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cache-dir", default=None,
                   help=f"persistent XLA compilation cache (default $JAXAVOID_CACHE_DIR or "
                        f"{DEFAULT_CACHE_DIR})")
    p.add_argument("--no-cache", action="store_true", help="do not use the compilation cache")


def add_mission_options(p: argparse.ArgumentParser) -> None:
    """``--nstep`` (40), ``--seed`` and the cache flags of the mission commands."""
    p.add_argument("--nstep", type=int, default=40, help="collocation points (default 40)")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    add_cache_options(p)


def add_batch_options(p: argparse.ArgumentParser) -> None:
    """Options shared by the batch commands (lanes, slices, devices, dtype, progress, cache)."""
    p.add_argument("--nstep", type=int, default=50, help="collocation points (50)")
    p.add_argument("--chunk", type=int, default=64,
                   help="lanes solved side by side; bounds the memory of one call (64)")
    p.add_argument("--slice", type=int, default=25, dest="slice_iters",
                   help="iterations per call before finished lanes are refilled (25)")
    p.add_argument("--max-iter", type=int, default=None,
                   help="total iteration budget per member (the solver's max_iter)")
    p.add_argument("--devices", type=int, default=None,
                   help="local devices to shard over (default: all)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64",
                   help="floating dtype of the solve (float64; float32 leaves JAX's x64 off)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar or spinner")
    add_cache_options(p)


def policy_from(args: argparse.Namespace) -> IterationPolicy:
    """The batch :class:`~jaxavoid.batch.IterationPolicy` of the batch flags."""
    from ..batch.policy import IterationPolicy

    return IterationPolicy(chunk_size=args.chunk, slice_iters=args.slice_iters,
                           max_iter=args.max_iter)


class Spinner:
    """Context manager: ``label`` with a spinner and the elapsed seconds on ``stream``.

    On a terminal the line is redrawn every 0.1 s; elsewhere (logs, tests) one line is printed
    at the start and one with the elapsed time at the end. ``enabled=False`` prints nothing.
    """

    FRAMES = "|/-\\"

    def __init__(self, label: str, *, stream=None, enabled: bool = True):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and getattr(self.stream, "isatty", lambda: False)()
        self._stop = threading.Event()
        self._thread = None
        self.t0 = None
        self.elapsed = 0.0

    def __enter__(self):
        self.t0 = time.perf_counter()
        if self.tty:
            self._thread = threading.Thread(target=self._spin, daemon=True)
            self._thread.start()
        elif self.enabled:
            print(f"{self.label} ...", file=self.stream, flush=True)
        return self

    def _spin(self):
        for frame in itertools.cycle(self.FRAMES):
            if self._stop.wait(0.1):
                return
            self.stream.write(f"\r{self.label} {frame} {time.perf_counter() - self.t0:5.1f} s")
            self.stream.flush()

    def stop(self, failed: bool = False) -> None:
        """Ends the phase (idempotent) and prints its elapsed time."""
        if self.t0 is None:
            return
        self.elapsed = time.perf_counter() - self.t0
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self.stream.write("\r")
        if self.enabled:
            end = "failed after" if failed else "done in"
            print(f"{self.label}: {end} {self.elapsed:.1f} s", file=self.stream, flush=True)
        self.t0 = None

    def __exit__(self, kind, value, tb):
        if self.t0 is not None:
            self.stop(failed=kind is not None)
        return False


def compiling(enabled: bool = True) -> Spinner:
    """The phase that compiles the solver (from the persistent cache when it holds it)."""
    return Spinner(COMPILE_MESSAGE, enabled=enabled)


class BatchProgress:
    """Progress of a batch of ``total`` solves: the compile phase, then a tqdm bar.

    Pass it as ``progress`` to the batch functions (they call :meth:`update` with the number of
    members just finished) and :meth:`close` it when the batch returns.
    """

    def __init__(self, total: int, desc: str, enabled: bool = True):
        self.total, self.desc, self.enabled = total, desc, enabled
        self.spinner = compiling(enabled).__enter__()
        self.bar = None

    def update(self, k: int) -> None:
        if self.spinner.t0 is not None:
            self.spinner.stop()
        if self.bar is None and self.enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.total, desc=self.desc, unit="solve", leave=False)
        if self.bar is not None:
            self.bar.update(int(k))

    def close(self) -> None:
        if self.spinner.t0 is not None:
            self.spinner.stop()
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def write_or_fallback(command: str, out: Path | None,
                      write: Callable[[Path | None], Written]) -> tuple[Written, int]:
    """Runs ``write(directory)`` on ``out``; if that raises ``OSError``, on a fall-back directory.

    ``out`` None stands for the paths the command was given (``write`` then knows them).
    Returns ``(paths, exit_code)``: ``write``'s result and 0, or the fall-back's result and
    :data:`EXIT_FALLBACK` after printing where the results went.
    """
    from ..output.files import fallback_dir

    try:
        return write(out), 0
    except OSError as e:
        fb = fallback_dir(command)
        where = "the requested path" if out is None else repr(str(out))
        print(f"error: writing to {where} failed after the work ({e}); saving the results "
              f"to {fb} instead", file=sys.stderr)
        paths = write(fb)
        print(f"saved to {fb}", file=sys.stderr)
        return paths, EXIT_FALLBACK
