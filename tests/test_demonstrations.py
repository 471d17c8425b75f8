"""Flown paths from CSV (``jaxavoid.derivatives.read_flights`` / ``leg_flight``) and the
``jaxavoid fit-weights`` command that fits the planner's weights to them."""

from __future__ import annotations

import json

import numpy as np
import pytest

import jaxavoid as ja
from jaxavoid.cli import main
from jaxavoid.derivatives import leg_flight, read_flights

NSTEP = 25


def _write(path, header, rows, comment=None):
    lines = ([comment] if comment else []) + [",".join(header)]
    lines += [",".join(str(v) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_flights_are_read_by_name_and_cut_to_the_leg(tmp_path):
    start, end = np.array([0.0, 0.0, 1.0]), np.array([4.0, 0.0, 1.0])
    hover = [(t, 0.0, 0.0, 1.0) for t in (0.0, 0.5, 1.0)]
    leg = [(1.0 + t, t, 0.0, 1.0) for t in (0.5, 1.0, 2.0, 3.0, 4.0)]
    after = [(5.5, 4.0, 0.0, 1.0), (6.0, 5.0, 0.0, 1.0)]
    rows = [("A", *r) for r in hover + leg + after] + [("B", *r) for r in leg]
    file = _write(tmp_path / "flown.csv", ["flight", "t_s", "x_m", "y_m", "z_m", "vx_m_s"],
                  [r + (0.0,) for r in rows], comment="# WARNING: forced export")
    flights = read_flights(file)
    assert [f.name for f in flights] == ["A", "B"]
    cut = leg_flight(flights[0], start, end)
    np.testing.assert_allclose(cut.times, [0.0, 0.5, 1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(cut.points[[0, -1]], [start, end])
    with pytest.raises(ja.DemonstrationFileError, match="never flies"):
        leg_flight(flights[0], end, start)


@pytest.mark.parametrize("header, rows, match", [
    (["t_s", "x_m", "y_m"], [(0, 0, 0), (1, 1, 0)], "z_m or z"),
    (["t", "x", "y", "z"], [(0, 0, 0, 1), (1, "nan", 0, 1)], "row 3 x"),
    (["t", "x", "y", "z"], [(0, 0, 0, 1), (1, "a", 0, 1)], "must be a number"),
    (["t", "x", "y", "z"], [(1, 0, 0, 1), (0, 1, 0, 1)], "increasing times"),
    (["t", "x", "y", "z"], [(0, 0, 0, 1)], "at least two rows"),
])
def test_bad_files_are_typed_errors_that_name_the_field(tmp_path, header, rows, match):
    file = _write(tmp_path / "bad.csv", header, rows)
    with pytest.raises(ja.DemonstrationFileError, match=match):
        read_flights(file)
    with pytest.raises(ja.DemonstrationFileError, match="not found"):
        read_flights(tmp_path / "missing.csv")


@pytest.mark.slow
def test_fit_weights_command_recovers_b_from_a_flown_leg(tmp_path):
    scenario = ja.load_scenario("hall_perpendicular")
    config = scenario.config(NSTEP)
    sol = ja.solve(scenario.problem(a=1.0, b=4.0), config)
    assert sol.status == ja.Status.CONVERGED
    times = np.linspace(0.0, float(sol.tf), NSTEP)
    hover = [(t - 1.0, *np.asarray(sol.positions[0])) for t in (0.0, 0.5)]
    rows = hover + [(t, *p) for t, p in zip(times, np.asarray(sol.positions))]
    file = _write(tmp_path / "flown.csv", ["t_s", "x_m", "y_m", "z_m"], rows)
    code = main(["fit-weights", str(file), "--scenario", "hall_perpendicular", "--nstep",
                 str(NSTEP), "--steps", "40", "--out", str(tmp_path / "out")])
    assert code == 0
    record = json.loads((tmp_path / "out" / "fit_weights.json").read_text())
    assert abs(record["b"] - 4.0) <= 0.05 * 4.0, record["b"]
    assert record["identifiable"] == [True]
    assert "| flown |" in (tmp_path / "out" / "fit_weights.md").read_text()
