"""``jaxavoid.sensitivity`` and ``jaxavoid sensitivity``: derivatives with units, against
finite differences of re-solves."""

from __future__ import annotations

import numpy as np
import pytest

import jaxavoid as ja
from jaxavoid.cli import main
from jaxavoid.derivatives import input_unit

NSTEP = 25


def test_units_of_inputs():
    assert input_unit("limits.a_max", ()) == "m/s^2"
    assert input_unit("obstacles.coeffs", (0, 1, 0)) == "m"
    assert input_unit("obstacles.coeffs", (0, 1, 1)) == "m/s"
    assert input_unit("obstacles.coeffs", (0, 2, 2)) == "m/s^2"
    assert input_unit("obstacles.cov", (0, 0, 1, 2)) == "m^2/s^3"


def test_unknown_output_is_a_typed_error():
    scenario = ja.load_scenario("hall_perpendicular")
    with pytest.raises(ja.InvalidProblemError, match="outputs"):
        ja.sensitivity(scenario.problem(), scenario.config(NSTEP), outputs=("speed",))


@pytest.mark.slow
def test_report_matches_differences_and_leaves_out_masked_slots(tmp_path):
    scenario = ja.load_scenario("hall_perpendicular")
    count = len(scenario.problem().room.mask)
    problem = scenario.problem(a=1.0, b=1.0, pad_prisms=count + 2)
    config = scenario.config(NSTEP)
    options = ja.SolverOptions(tol=1e-9, acceptable_tol=3e-9, acceptable_iter=3)
    report = ja.sensitivity(problem, config, options)
    assert report.status == ja.Status.CONVERGED
    row = next(r for r in report.rows if r["output"] == "tf" and r["input"] == "limits.v_max")
    assert row["unit"] == "s/(m/s)"

    def tf(v_max):
        q = problem._replace(limits=problem.limits._replace(v_max=v_max))
        return float(ja.solve(q, config, options).tf)

    v, h = float(problem.limits.v_max), 1e-5
    fd = (tf(v + h) - tf(v - h)) / (2 * h)
    assert abs(row["derivative"] - fd) <= 1e-4 * abs(fd)
    masked = [i for i, m in enumerate(np.asarray(problem.room.mask)) if not m]
    assert len(masked) == 2
    assert not [r for r in report.rows
                if r["field"] == "room.centers" and r["index"][0] in masked]
    assert report.top("tf", 3) == sorted(report.top("tf", 3), key=lambda r: -abs(r["effect"]))
    code = main(["sensitivity", "hall_perpendicular", "--nstep", str(NSTEP), "--top", "3",
                 "--out", str(tmp_path)])
    assert code == 0
    text = (tmp_path / "sensitivity.md").read_text()
    assert "### tf =" in text and "limits.v_max" in (tmp_path / "sensitivity.csv").read_text()
