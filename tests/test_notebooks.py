"""The notebooks are stored without outputs and run top to bottom (small sizes).

Executed with nbclient on the ``python3`` kernel; jupyter_client starts it with this test's own
interpreter (the venv), and ``JAXAVOID_SMALL=1`` shrinks the studies. Each notebook compiles
its own solve programs in a fresh kernel, into a persistent compilation cache of its own
(``$JAXAVOID_CACHE_DIR`` in the test's directory): together they take about 5-6 minutes on two
shared CPU cores.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
NAMES = [p.name for p in NOTEBOOKS]


def test_notebooks_exist():
    assert {"parametric_study.ipynb", "monte_carlo.ipynb", "sensitivities.ipynb"} <= set(NAMES)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=NAMES)
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name}: a cell has outputs"
            assert cell.execution_count is None, f"{path.name}: a cell has an execution count"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=NAMES)
def test_notebook_runs(path, tmp_path, monkeypatch):
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    monkeypatch.setenv("JAXAVOID_SMALL", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    cache = tmp_path / "compilation_cache"
    monkeypatch.setenv("JAXAVOID_CACHE_DIR", str(cache))
    # the kernel runs in tmp_path: make it import this checkout's jaxavoid, not whichever one
    # the interpreter has installed
    root = str(Path(__file__).resolve().parent.parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    monkeypatch.setenv("XLA_FLAGS", os.environ.get(
        "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false"))
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
    # the notebook turns the persistent compilation cache on: its solver programs are kept
    assert cache.is_dir() and any(cache.iterdir()), f"{path.name}: nothing cached"
