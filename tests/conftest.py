import os
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# The suite runs in two worker processes (pytest-xdist): on a GPU neither may take most of its
# memory up front.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# The commands turn JAX's persistent compilation cache on; in tests it lives in a fresh
# temporary directory, not in the user's ~/.cache.
os.environ.setdefault("JAXAVOID_CACHE_DIR", tempfile.mkdtemp(prefix="jaxavoid-test-cache-"))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
