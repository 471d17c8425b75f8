"""Pre-flight route checks: no mission flies, and no flight plan is exported, for a bad route."""

from __future__ import annotations

import json

import pytest

from jaxavoid.cli import main
from jaxavoid.errors import PreflightError, UnsafeExportError
from jaxavoid.mission import MissionOptions, run_mission
from jaxavoid.output import export
from jaxavoid.world.preflight import preflight, route_problems
from jaxavoid.world.scenario import SCENARIO_DIR, load_scenario

HALL = SCENARIO_DIR / "rooms" / "hall.toml"  # columns S1..S3 at y = 3.5, x = 3, 8.5, 13.5
MTI = SCENARIO_DIR / "rooms" / "mti.toml"


def scenario_file(tmp_path, waypoints, tf_sched, *, room=HALL, horizontal=True, obstacle=False,
                  v_start=None):
    """A scenario file with the given route (the [leg] is the first leg)."""
    wps = ", ".join(str(list(map(float, w))) for w in waypoints)
    tfs = ", ".join(str(float(t)) for t in tf_sched)
    text = [f'room = "{room}"', f"horizontal_only = {str(horizontal).lower()}",
            "[route]", f"waypoints = [{wps}]", f"tf_sched = [{tfs}]",
            "[leg]", f"start = {list(map(float, waypoints[0]))}",
            f"end = {list(map(float, waypoints[1]))}", f"tf_sched = {float(tf_sched[0])}"]
    if v_start is not None:
        text.append(f"v_start = {list(map(float, v_start))}")
    text += ["[limits]", "v_max = 2.0", "a_max = 1.0"]
    if obstacle:
        text += ["[[obstacle]]", 'name = "box"', "position = [20.0, 9.0, 1.2]"]
    path = tmp_path / "route.toml"
    path.write_text("\n".join(text) + "\n")
    return path


def test_shipped_scenarios_pass_the_preflight():
    for path in SCENARIO_DIR.glob("**/*.toml"):
        if not {"rooms", "vehicles", "fleet"} & set(path.parts):
            assert route_problems(load_scenario(path)) == [], path


def test_leg_through_a_column_names_the_leg_waypoint_and_prism(tmp_path):
    sc = load_scenario(scenario_file(tmp_path, [[5, 3.5, 1.2], [12, 3.5, 1.2]], [4.0]))
    with pytest.raises(PreflightError) as err:
        run_mission(sc, MissionOptions(nstep=40))
    e = err.value
    assert (e.check, e.leg, e.waypoint, e.prism) == ("crosses_prism", 0, 0, "column S2")
    assert "route.leg[0]" in str(e) and "column S2" in str(e)


@pytest.mark.parametrize("goal, check", [
    ([17.0, 6.0, 3.0], "height"),          # above h_max = 2.5 m (horizontal-only hall)
    ([17.0, 6.0, 1.0e6], "height"),        # z = 1e6 m
    ([8.5, 3.5, 1.2], "inside_prism"),     # inside column S2
    ([30.0, 6.0, 1.2], "crosses_prism"),   # outside the room: through the east wall
])
def test_bad_goal_is_rejected_before_flying(tmp_path, goal, check):
    sc = load_scenario(scenario_file(tmp_path, [[5, 6, 1.2], goal], [60.0]))
    with pytest.raises(PreflightError) as err:
        preflight(sc)
    assert err.value.check == check
    assert err.value.waypoint == (0 if check == "crosses_prism" else 1)


def test_goal_at_1e6_m_is_also_too_fast(tmp_path):
    sc = load_scenario(scenario_file(tmp_path, [[5, 10, 1.5], [5, 10, 1.0e6]], [6.0], room=MTI,
                                     horizontal=False))
    checks = {e.check for e in route_problems(sc)}
    assert {"height", "speed"} <= checks


def test_scheduled_speed_and_braking(tmp_path):
    fast = load_scenario(scenario_file(tmp_path, [[5, 6, 1.2], [17, 6, 1.2]], [5.0]))
    (e,) = route_problems(fast)
    assert e.check == "speed" and e.leg == 0 and "2.4 m/s" in str(e)
    # arriving at 2 m/s 0.9 m before the east wall's clearance: it cannot brake (2 m needed)
    wall = load_scenario(scenario_file(tmp_path, [[13, 6, 1.2], [22.5, 6, 1.2]], [4.75]))
    (e,) = route_problems(wall)
    assert e.check == "boundary" and e.waypoint == 1 and e.prism == "wall east"
    too_fast_start = load_scenario(scenario_file(tmp_path, [[5, 6, 1.2], [17, 6, 1.2]], [6.0],
                                                 v_start=[3.0, 0.0, 0.0]))
    assert [e.check for e in route_problems(too_fast_start)][0] == "boundary"


def test_cli_route_through_a_column_exports_nothing_and_exits_nonzero(tmp_path, capsys):
    path = scenario_file(tmp_path, [[5, 3.5, 1.2], [12, 3.5, 1.2]], [4.0], obstacle=True)
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--nstep", "40", "--no-cache"])
    assert code != 0
    assert "column S2" in capsys.readouterr().err
    assert not (out / "mission.plan").exists() and not (out / "trajectory.csv").exists()


def test_cli_goal_above_h_max_exits_nonzero(tmp_path, capsys):
    path = scenario_file(tmp_path, [[5, 6, 1.2], [17, 6, 3.0]], [6.0])
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-cache"]) != 0
    assert "h_max" in capsys.readouterr().err
    assert not (out / "mission.plan").exists()


def test_plan_around_detours_the_column_and_flies_safely(tmp_path, capsys):
    path = scenario_file(tmp_path, [[5, 3.5, 1.2], [11, 3.5, 1.2]], [4.0])
    r = run_mission(load_scenario(path), MissionOptions(nstep=40, preflight="plan"))
    assert r.completed and r.safe
    assert len(r.scenario.route.waypoints) > 2
    assert route_problems(r.scenario) == []
    assert r.path.positions[-1].tolist() == pytest.approx([11.0, 3.5, 1.2])
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--plan-around", "--no-cache"]) == 0
    assert (out / "mission.plan").exists()


def test_unsafe_mission_is_not_exported_unless_forced(tmp_path):
    r = run_mission(load_scenario(scenario_file(tmp_path, [[5, 6, 1.2], [17, 6, 1.2]], [6.0])),
                    MissionOptions(nstep=40, max_time=2.0))
    assert r.status == "timeout"
    with pytest.raises(UnsafeExportError, match="timeout"):
        export.result_plan(r)
    with pytest.raises(UnsafeExportError):
        export.write_result_csv(r, tmp_path / "t.csv")
    assert not (tmp_path / "t.csv").exists()
    doc = export.result_plan(r, force=True)
    assert "NOT SAFE" in doc["warning"]
    export.write_result_csv(r, tmp_path / "t.csv", force=True)
    assert (tmp_path / "t.csv").read_text().startswith("# WARNING: NOT SAFE")
    json.dumps(doc, allow_nan=False)
