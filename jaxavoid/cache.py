"""JAX's persistent compilation cache for jaxavoid's programs: compiled once per machine.

A first solve compiles for several seconds, and a lane pool compiles one program per pool size
(``IterationPolicy.ladder``: about a minute for the default ladder of a 64-lane pool). With the
cache on, later processes on the same machine load those programs instead. Every CLI command
turns it on; a notebook or a planner calls :func:`enable_compilation_cache` once, before its
first solve.
"""

from __future__ import annotations

import os
import warnings

DEFAULT_CACHE_DIR = os.path.join("~", ".cache", "jaxavoid", "jax")
"""Where the cache lives unless a directory or ``$JAXAVOID_CACHE_DIR`` says otherwise."""
MIN_COMPILE_SECONDS = 0.5
"""Programs that compile faster than this are not cached (the tiny helper programs)."""


def enable_compilation_cache(directory: str | os.PathLike | None = None) -> str | None:
    """Turns on JAX's persistent compilation cache in ``directory`` (default
    ``$JAXAVOID_CACHE_DIR``, else :data:`DEFAULT_CACHE_DIR`), creating it.

    Returns the directory in use, or ``None`` when it cannot be created (a read-only home):
    the cache then stays off, with a warning, and nothing else changes.
    """
    import jax

    path = os.path.expanduser(os.fspath(directory or os.environ.get("JAXAVOID_CACHE_DIR")
                                        or DEFAULT_CACHE_DIR))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        warnings.warn(f"compilation cache disabled: {e}", RuntimeWarning, stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return path
