"""The README's library snippet runs as written, and float64 without x64 is a clear error."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _snippet() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Library use", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def _derivative_snippet() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("### Derivatives of a plan", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def _run(code: str):
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=900)


def test_readme_snippet_runs_as_written_and_converges():
    out = _run(_snippet())
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[0] == "CONVERGED", out.stdout
    assert "verified: True" in out.stdout


@pytest.mark.slow
def test_readme_derivative_snippet_runs_after_the_library_snippet():
    out = _run(_snippet() + _derivative_snippet())
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert float(lines[2]) < 0.0, out.stdout  # a faster UAV finishes sooner
    assert "Solve status: CONVERGED." in out.stdout


@pytest.mark.slow
def test_readme_fleet_snippet_runs_and_deconflicts():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Several UAVs", 1)[1]
    out = _run(re.search(r"```python\n(.*?)```", section, re.S).group(1))
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert lines[0].split()[0] == "deconflicted" and lines[1] == "deconflicted", out.stdout


def test_float64_problem_without_x64_is_a_precision_error():
    code = ("import jaxavoid as ja\n"
            "try:\n"
            "    ja.load_scenario('hall_static').problem()\n"
            "except ja.PrecisionError as e:\n"
            "    print('raised', e.field, e)\n"
            "p = ja.load_scenario('hall_static').problem(dtype='float32')\n"
            "print(p.leg.start.dtype)\n")
    out = _run(code)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.startswith("raised dtype") and "jax_enable_x64" in out.stdout
    assert out.stdout.split()[-1] == "float32"


def test_readme_documents_statuses_columns_and_units():
    from jaxavoid import Status
    from jaxavoid.commands.demo import table
    from jaxavoid.output.export import CSV_HEADER, DEFAULT_HOME

    text = (ROOT / "README.md").read_text()
    for name in [s.name for s in Status] + ["INVALID", "completed", "aborted", "timeout"]:
        assert f"`{name}`" in text, name
    head = table([]).splitlines()[0]
    for column in ("lat m", "rise m", "d_min m", "prism m", "solve s", "tf s", "replan"):
        assert column in head and f"`{column}`" in text, column
    for column in CSV_HEADER:
        assert column in text, column
    assert f"{DEFAULT_HOME[0]},{DEFAULT_HOME[1]}" in text and "--heading" in text
    assert "expected failures" in text and "x64" in text
