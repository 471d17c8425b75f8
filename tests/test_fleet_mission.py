"""Fleets in closed loop (issue 16): every shipped multi-UAV scenario flies without a
separation violation or a collision, checked by dense sampling independent of the planner."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jaxavoid.cli import main as cli
from jaxavoid.errors import FleetError
from jaxavoid.fleet.mission import FleetMissionOptions, run_fleet_mission
from jaxavoid.world.fleet_scenario import fleet_scenario_names, load_fleet_scenario


def _dense_pair_gap(result) -> float:
    """Smallest distance minus separation over all pairs of flown paths, every 5 ms."""
    end = max(p.times[-1] for p in result.flown)
    t = np.linspace(0.0, end, int(end / 0.005) + 2)
    pos = [p.position(t) for p in result.flown]
    return min(float(np.min(np.linalg.norm(pos[i] - pos[j], axis=1) - result.required[i, j]))
               for i in range(len(pos)) for j in range(i + 1, len(pos)))


def _check(result) -> None:
    assert result.separation_violations == 0 and result.collisions == 0
    assert _dense_pair_gap(result) >= -1e-6
    for name, outcome, path in zip(result.names, result.outcome, result.flown, strict=True):
        assert outcome == "completed" or outcome.startswith("aborted: "), (name, outcome)
        assert np.all(np.diff(path.times) > 0)
    for d in result.decisions:
        assert set(d.committed) | set(d.waiting) == set(d.deciders)


@pytest.mark.parametrize("scheme", ["priority", "jacobi"])
def test_head_on_in_the_corridor_flies_both_uavs_to_their_ends(scheme):
    scenario = load_fleet_scenario("corridor_head_on")
    result = run_fleet_mission(scenario, FleetMissionOptions(scheme=scheme))
    _check(result)
    assert result.outcome == ("completed", "completed")
    for uav, path in zip(scenario.uavs, result.flown, strict=True):
        np.testing.assert_allclose(path.nodes[-1], uav.waypoints[-1], atol=1e-9)
    assert result.decisions[0].batches[0] == 2  # both planned in one batch


@pytest.mark.slow
@pytest.mark.parametrize("name", fleet_scenario_names())
@pytest.mark.parametrize("scheme", ["priority", "jacobi"])
def test_every_shipped_fleet_flies_safely(name, scheme):
    result = run_fleet_mission(load_fleet_scenario(name), FleetMissionOptions(scheme=scheme))
    _check(result)
    assert all(o == "completed" for o in result.outcome), result.outcome


def test_the_cli_flies_a_fleet_scenario_and_writes_its_report(tmp_path):
    code = cli(["run", "fleet/corridor_head_on", "--out", str(tmp_path), "--scheme", "jacobi",
                "--nstep", "30"])
    assert code == 0
    report = json.loads((tmp_path / "fleet_report.json").read_text())
    assert report["jacobi"]["safe"] and report["jacobi"]["separation_violations"] == 0
    assert report["jacobi"]["decision_log"][0]["batches"]
    for name in ("fleet_jacobi_top.png", "fleet_jacobi_distances.png"):
        assert (tmp_path / name).stat().st_size > 1000


@pytest.mark.parametrize("kwargs, field", [
    (dict(scheme="vote"), "options.scheme"), (dict(nstep=3), "options.nstep"),
    (dict(wait=0.0), "options.wait"), (dict(max_retries=-1), "options.max_retries"),
])
def test_bad_mission_options_are_refused_by_name(kwargs, field):
    with pytest.raises(FleetError, match=field):
        FleetMissionOptions(**kwargs)
