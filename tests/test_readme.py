"""The README's library snippet runs as written, and float64 without x64 is a clear error."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _snippet() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Library use", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def _run(code: str):
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=900)


def test_readme_snippet_runs_as_written_and_converges():
    out = _run(_snippet())
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[0] == "CONVERGED", out.stdout
    assert "verified: True" in out.stdout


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
