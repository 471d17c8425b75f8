"""Mission runner (jaxavoid.mission): the Figure-1 decision tree flown in closed loop.

Every run shares two compiled solver shapes (Hall: horizontal only, MTI: 3D) at nstep 40,
P = 16 prisms and K = 4 obstacle slots, so the module compiles the solver twice.
"""

from __future__ import annotations

import functools
import json
import warnings

import numpy as np
import pytest

from jaxavoid.errors import MissionOptionsError
from jaxavoid.mission.geometry import (
    brake_along,
    lateral_deviation,
    prism_distances,
    true_min_distance,
)
from jaxavoid.mission.runner import MissionOptions, run_mission
from jaxavoid.perception import Prediction, path_conflict
from jaxavoid.world.path import Path, hover, straight
from jaxavoid.world.scenario import PAPER_CASES, SCENARIO_DIR, load_scenario

NSTEP = 40


@functools.cache
def flown(name: str, b: float = 0.0, **kw) -> object:
    """One closed-loop mission (cached: the tests share the runs)."""
    return run_mission(load_scenario(name), MissionOptions(nstep=NSTEP, b=b, **kw))


def extra(name):
    return str(SCENARIO_DIR / "extra" / f"{name}.toml")


def _leg(r):
    leg = r.avoidance_leg()
    assert leg is not None and leg["completed"], r.events[-3:]
    return leg


# ------------------------------------------------------------------------------------------
# every paper case flies safely (ground truth, continuous time)
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("b", [0.0, 10.0])
@pytest.mark.parametrize("name", PAPER_CASES)
def test_paper_case_flies_safely(name, b):
    r = flown(name, b)
    assert r.status == "completed", [e for e in r.events if e["event"] in ("abort", "solve")]
    assert r.path.positions[-1] == pytest.approx(np.asarray(r.scenario.route.waypoints[-1]))
    for o in r.obstacle_distances:
        assert o["min_distance"] >= o["d_safety_spec"], o
    for p in r.prism_distances:
        assert p["min_clearance_distance"] >= -1e-6, p
    assert r.safe
    # a conflict was predicted and avoided with a verified plan (all paper cases need one)
    assert any(s["status"] == "CONVERGED" for s in r.solves)
    # the flown avoidance leg respects the vehicle limits between nodes
    t, v = r.path.speed_profile()
    assert np.max(v) <= r.scenario.v_max * (1 + 1e-4)


def test_true_distance_is_the_continuous_minimum():
    r = flown("hall_perpendicular", 0.0)
    spec = r.scenario.obstacles[0]
    T = np.linspace(r.path.start, r.path.end, 200001)
    dense = np.min(np.linalg.norm(r.path.at(T) - spec.position(T - r.t_origin), axis=-1))
    reported = r.obstacle_distances[0]["min_distance"]
    assert reported <= dense + 1e-9
    assert reported == pytest.approx(dense, abs=1e-4)


# ------------------------------------------------------------------------------------------
# the paper's qualitative results (section 3.2) with the shipped scenarios
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["hall_perpendicular", "hall_oblique"])
def test_large_b_is_straighter_and_slower(name):
    fast, straight_ = _leg(flown(name, 0.0)), _leg(flown(name, 10.0))
    assert straight_["max_lateral_deviation"] < fast["max_lateral_deviation"] - 0.1, (
        fast["max_lateral_deviation"], straight_["max_lateral_deviation"])
    assert straight_["avoidance_tf"] > fast["avoidance_tf"] + 0.1, (
        fast["avoidance_tf"], straight_["avoidance_tf"])


def test_colinear_case_flies_an_arc():
    r = flown("hall_colinear", 0.0)
    leg = _leg(r)
    seg = r.path.slice(leg["t_start"], leg["t_end"])
    a, b = np.asarray(leg["from"]), np.asarray(leg["to"])
    side = (seg.positions[:, 1] - a[1]) * np.sign(b[0] - a[0])
    dev = lateral_deviation(seg.positions, a, b)
    assert dev.max() >= 0.9  # around the obstacle: about the safety distance
    # one-sided and unimodal: rises to one peak, then returns to the line at the waypoint
    signs = np.sign(side[np.abs(side) > 1e-3])
    assert np.all(signs == signs[0])
    peak = int(np.argmax(dev))
    assert np.all(np.diff(dev[: peak + 1]) >= -1e-6) and np.all(np.diff(dev[peak:]) <= 1e-6)
    assert dev[-1] < 1e-6


def test_vertical_case_rises_above_the_obstacle():
    r = flown("mti_vertical", 0.0)
    leg = _leg(r)
    assert leg["max_vertical_deviation"] >= 0.7
    assert leg["max_lateral_deviation"] < 0.1
    o = r.obstacle_distances[0]
    assert o["uav_position"][2] > o["obstacle_position"][2] + 0.5  # above it when closest


def test_curved_case_sideways_for_b0_vertical_for_large_b():
    side, up = _leg(flown("mti_curved", 0.0)), _leg(flown("mti_curved", 10.0))
    assert side["max_lateral_deviation"] >= 0.5, side
    assert up["max_lateral_deviation"] < 0.1, up
    assert up["max_vertical_deviation"] >= 0.5, up


# ------------------------------------------------------------------------------------------
# re-planning and fallback (scenarios/extra/)
# ------------------------------------------------------------------------------------------


def test_obstacle_that_stops_triggers_a_replan_and_stays_safe():
    r = flown(extra("hall_stop"), 0.0)
    kinds = [e["event"] for e in r.events]
    assert "corridor_exit" in kinds and "motion_change" in kinds
    replans = [s for s in r.solves if s["reason"] == "replan"]
    assert replans and replans[-1]["status"] == "CONVERGED"
    assert replans[0]["time"] > r.solves[0]["time"]  # after the first avoidance plan
    assert np.linalg.norm(replans[0]["v_start"]) > 0.5  # from the current state, in flight
    assert r.status == "completed" and r.safe
    assert {o["obstacle"] for o in r.obstacle_distances} == {"walker", "bystander"}
    for o in r.obstacle_distances:
        assert o["min_distance"] >= o["d_safety_spec"], o


def test_obstacle_parked_on_the_waypoint_leads_to_the_fallback():
    r = flown(extra("hall_parked"), 0.0)
    kinds = [e["event"] for e in r.events]
    assert r.status == "aborted" and not r.completed
    assert kinds.count("retry") == MissionOptions().max_retries
    assert "fallback_hold" in kinds and kinds[-1] == "abort"
    assert not any(s["status"] == "CONVERGED" for s in r.solves)
    # the UAV held at waypoint 2 and never flew into the person
    assert r.path.positions[-1] == pytest.approx(np.asarray(r.scenario.route.waypoints[1]))
    assert r.safe and r.obstacle_distances[0]["min_distance"] > 5.0
    rep = r.report()
    assert rep["status"] == "aborted" and rep["avoidance_leg"]["completed"] is False
    json.dumps(rep, allow_nan=False)


def test_parked_obstacle_that_leaves_lets_the_retry_succeed():
    r = flown(extra("hall_parked_leaves"), 0.0)
    kinds = [e["event"] for e in r.events]
    assert "retry" in kinds and r.status == "completed" and r.safe


def _with_walker(walker):
    import dataclasses

    return dataclasses.replace(load_scenario("hall_static"), obstacles=(walker,))


def test_a_walker_predicted_to_cross_the_hover_waypoint_is_waited_for():
    from jaxavoid.world.scenario import ObstacleSpec

    # hall_static's UAV hovers at waypoint 2, (5, 6, 1.2), to sense during mission times
    # [3, 5] s (maneuver times [-2, 0]); this person walks through that point at t = -0.5 s and
    # is tracked before the departure: the leg is clear, but the hover after it is not.
    walker = ObstacleSpec(name="walker", coeffs=((5.0, 0.0), (5.4, -1.2), (1.2, 0.0)),
                          radius=0.3, d_safety=1.0)
    r = run_mission(_with_walker(walker), MissionOptions(nstep=NSTEP))
    checks = [e for e in r.events if e["event"] == "conflict_check"
              and e["path"] in ("hover after the leg", "hover after the plan")]
    assert checks and checks[0]["time"] == pytest.approx(0.0) and checks[0]["conflict"]
    waits = [e for e in r.events if e["event"] in ("fallback_hold", "fallback_brake")]
    assert waits and waits[0]["why"] == "the hover at the waypoint conflicts", r.events
    assert r.status == "completed" and r.safe, r.obstacle_distances


def test_no_hover_is_checked_after_the_last_leg():
    import dataclasses

    from jaxavoid.world.scenario import ObstacleSpec

    # This person reaches the route's end, (17, 6, 1.2), 3 s after the UAV does (t = 9 s): a
    # hover there would conflict, but the mission completes on arrival, even though
    # route.hover_at lists the last waypoint.
    walker = ObstacleSpec(name="walker", coeffs=((17.0, 0.0), (11.4, -0.6), (1.2, 0.0)),
                          radius=0.3, d_safety=1.0)
    scenario = _with_walker(walker)
    scenario = dataclasses.replace(
        scenario, route=dataclasses.replace(scenario.route, hover_at=(1, 2)))
    r = run_mission(scenario, MissionOptions(nstep=NSTEP))
    assert not [e for e in r.events if e["event"] == "conflict_check"
                and e["path"].startswith("hover after")], r.events
    assert not [e for e in r.events if e["event"] in ("fallback_hold", "fallback_brake")]
    assert r.status == "completed" and r.safe


def test_a_walker_heading_for_the_hovering_uav_is_evaded():
    from jaxavoid.world.scenario import MotionChange, ObstacleSpec

    # This person stands 2.4 m from waypoint 2 until the hover there begins (t = -2 s), then
    # walks through it: nothing predicts it at the departure, so the hover's guard must evade.
    walker = ObstacleSpec(name="walker", coeffs=((5.0, 0.0), (8.4, 0.0), (1.2, 0.0)),
                          changes=(MotionChange(time=-2.0, velocity=(0.0, -1.2, 0.0)),),
                          radius=0.3, d_safety=1.0)
    r = run_mission(_with_walker(walker), MissionOptions(nstep=NSTEP))
    evasions = [e for e in r.events if e["event"] == "fallback_brake"
                and e["why"] == "an obstacle approaches the hovering UAV"]
    assert evasions and 3.0 <= evasions[0]["time"] <= 4.5, r.events
    assert evasions[0]["mode"].startswith("evade")
    contact = MissionOptions().safety.uav_radius + walker.radius
    assert r.obstacle_distances[0]["min_distance"] > contact, r.obstacle_distances


def _one_obstacle(coeffs, cov):
    from jaxavoid.problem import make_obstacles

    obs = make_obstacles([np.asarray(coeffs, float)], [1.0], cov=[np.asarray(cov, float)],
                         pad_to=4)
    return Prediction.from_obstacles(obs, 0.0)


def test_contact_probability_matches_the_gaussian_of_an_uncertain_position():
    from math import erf, sqrt

    from jaxavoid.mission.fallback import contact_probability, drawn_centres

    # A standing obstacle 0.8 m from a hovering UAV along x, its x known to sigma = 0.3 m:
    # contact within r = 0.6 m has probability Phi((r - d) / s) - Phi((-r - d) / s). Its y
    # velocity's variance is left slightly negative, as rounding can: no warning, no error.
    d, r, sigma = 0.8, 0.6, 0.3
    cov = np.zeros((3, 3, 3))
    cov[0, 0, 0] = sigma**2
    cov[1, 1, 1] = -1e-6
    pred = _one_obstacle([[d, 0, 0], [0, 0, 0], [1.0, 0, 0]], cov)
    times = np.arange(0.0, 2.0 + 1e-9, 0.05)
    p = contact_probability(hover([0.0, 0.0, 1.0], 0.0, 2.0), pred, np.full(4, r), times,
                            drawn_centres(pred, times, count=20_000, seed=1))
    phi = lambda z: 0.5 * (1.0 + erf(z / sqrt(2.0)))  # noqa: E731
    assert p == pytest.approx(phi((r - d) / sigma) - phi((-r - d) / sigma), abs=0.015)


def test_contact_probability_weighs_where_an_uncertain_velocity_leads():
    from math import erf, sqrt

    from jaxavoid.mission.fallback import contact_probability, drawn_centres

    # An obstacle 2 m away along x whose velocity is known to 0.5 m/s, over 2 s: it reaches
    # the contact distance r = 0.5 m when v <= -(d - r) / T, probability Phi(-(d - r) / (T s)).
    d, r, sigma_v, horizon = 2.0, 0.5, 0.5, 2.0
    cov = np.zeros((3, 3, 3))
    cov[0, 1, 1] = sigma_v**2
    pred = _one_obstacle([[d, 0, 0], [0, 0, 0], [1.0, 0, 0]], cov)
    times = np.arange(0.0, horizon + 1e-9, 0.01)
    path = hover([0.0, 0.0, 1.0], 0.0, horizon)
    centres = drawn_centres(pred, times, count=20_000, seed=2)
    p = contact_probability(path, pred, np.full(4, r), times, centres)
    expected = 0.5 * (1.0 + erf(-(d - r) / (horizon * sigma_v) / sqrt(2.0)))
    assert p == pytest.approx(expected, abs=0.015)
    far = contact_probability(hover([-3.0, 0.0, 1.0], 0.0, horizon), pred, np.full(4, r),
                              times, centres)
    assert far < p / 5


def test_a_standing_obstacle_that_starts_walking_is_evaded_by_the_least_likely_contact():
    """``bench/closed_loop.py`` deviating hall_static 16 (sigma 0.1 m): the box starts
    walking beside the avoiding UAV, whose re-plan is infeasible. Ranked by the predicted
    margin, whose minimum every candidate shares once the UAV is inside the safety distance,
    the fallback flew on ahead of the walker and touched it (0.021 m inside contact). Ranked
    by the probability of contact under the prediction's uncertainty, it steers away."""
    from jaxavoid import campaign

    deviation = campaign.Deviation(kind="walk", obstacle=0, time=3.4266989694090086,
                                   angle=-0.38180015395238)
    outcome = campaign.fly(load_scenario("hall_static"), 0.1, 100_016, deviation)
    assert outcome.status == "completed" and not outcome.collision, outcome
    assert outcome.fallback_modes and outcome.fallback_modes[0].startswith("evade"), outcome
    assert outcome.min_contact_margin > 0.0, outcome


def test_brake_stays_within_a_max():
    p = straight([0, 0, 1], [10, 0, 1], 0.0, 5.0)  # 2 m/s
    brake = brake_along(p, 1.0, 2.0, 1.0)
    assert brake.end == pytest.approx(3.0)
    assert brake.positions[-1] == pytest.approx([4.0, 0.0, 1.0])
    _, v = brake.speed_profile()
    dv = np.diff(np.concatenate([[2.0], v, [0.0]]))
    dt = np.diff(brake.times).mean()
    assert np.max(np.abs(dv)) <= 1.0 * dt + 1e-9


@pytest.mark.parametrize("field, value", [("replan_policy", "never"), ("starts", "many"),
                                          ("max_retries", -1), ("sense_period", 0.0),
                                          ("corridor_hits", 1.5), ("max_retries", 2.0),
                                          ("pad_obstacles", True)])
def test_bad_options_name_the_field(field, value):
    with pytest.raises(MissionOptionsError, match=f"options.{field}") as err:
        run_mission(load_scenario("hall_static"), MissionOptions(nstep=NSTEP, **{field: value}))
    assert err.value.field == f"options.{field}" and err.value.value == value


# ------------------------------------------------------------------------------------------
# report
# ------------------------------------------------------------------------------------------


def test_report_is_json_with_solves_events_and_distances():
    r = flown("mti_vertical", 0.0)
    rep = json.loads(json.dumps(r.report(), allow_nan=False))
    assert rep["status"] == "completed" and rep["safe"] is True
    times = [e["time"] for e in rep["events"]]
    assert times == sorted(times)
    assert {"mission_start", "sense_window", "track_fit", "conflict_check", "solve",
            "waypoint_reached", "mission_complete"} <= {e["event"] for e in rep["events"]}
    for s in rep["solves"]:
        for key in ("wall_time_s", "status", "objective", "tf", "max_lateral_deviation",
                    "attempts"):
            assert key in s
        assert s["wall_time_s"] > 0
    assert [o["obstacle"] for o in rep["obstacles"]] == ["person"]
    assert len(rep["prisms"]) == len(r.scenario.room.prisms)


# ------------------------------------------------------------------------------------------
# numpy geometry against the project's JAX implementations
# ------------------------------------------------------------------------------------------


def test_path_conflict_agrees_with_find_conflict():
    from jaxavoid import perception
    from jaxavoid.problem import make_leg, make_obstacles

    leg = make_leg([5.0, 6.0, 1.2], [17.0, 6.0, 1.2], 6.0)
    cov = np.zeros((3, 3, 3))
    cov[:, 0, 0], cov[:, 1, 1] = 0.01, 0.002
    obs = make_obstacles([np.array([[10.5, 0, 0], [2.25, 1.0, 0.05], [1.2, 0, 0]])], [1.0],
                         cov=[cov], inflation=[2.0], pad_to=4)
    ref = perception.find_conflict(leg, obs)
    mine = path_conflict(straight(leg.start, leg.end, 0.0, 6.0),
                         Prediction.from_obstacles(obs, 0.0))
    assert bool(ref.conflict) == mine.conflict
    assert mine.margin == pytest.approx(float(ref.margin), abs=1e-6)
    assert mine.time == pytest.approx(float(ref.time), abs=1e-4)


def test_true_min_distance_and_prism_distance_are_exact_on_simple_cases():
    p = straight([0, 0, 0], [10, 0, 0], 0.0, 10.0)
    d, t = true_min_distance(p, lambda T: np.stack([T, 2 + 0 * T, 0 * T], -1) * [0, 1, 0]
                             + np.array([5.0, 0, 0]))
    assert d == pytest.approx(2.0) and t == pytest.approx(5.0, abs=1e-3)
    # moving obstacle crossing the line: closest approach at the crossing
    d, t = true_min_distance(p, lambda T: np.stack([0 * T + 5.0, T - 5.0, 0 * T], -1))
    assert d == pytest.approx(0.0, abs=1e-6) and t == pytest.approx(5.0, abs=1e-4)
    raw, infl = prism_distances(p, np.array([[5.0, 3.0, 0.0]]), np.array([[1.0, 1.0, 1.0]]), 0.3)
    assert raw[0] == pytest.approx(2.0) and infl[0] == pytest.approx(1.7)
    path = Path([0, 1, 2], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    assert path.velocity(1.0)[0] == pytest.approx([1, 0, 0])  # left-continuous
    assert path.velocity(1.5)[0] == pytest.approx([0, 1, 0])


# ------------------------------------------------------------------------------------------
# figures and CLI
# ------------------------------------------------------------------------------------------


def test_figures_and_gif(tmp_path):
    from PIL import Image

    from jaxavoid.output import plot

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = plot.scenario_figure([flown("hall_perpendicular", 0.0),
                                  flown("hall_perpendicular", 10.0)], tmp_path / "hall.png")
        b = plot.scenario_figure([flown("mti_vertical", 0.0)], tmp_path / "mti.png")
        g = plot.animate(flown("hall_perpendicular", 0.0), tmp_path / "m.gif", step=1.0)
    for f in (a, b):
        with Image.open(f) as im:
            assert im.format == "PNG" and im.size[0] > 800
    with Image.open(g) as im:
        assert im.format == "GIF" and im.n_frames > 3
    assert g.stat().st_size < 500_000


def test_cli_run_writes_report_csv_plan_figure(tmp_path, capsys):
    from jaxavoid.cli import main

    code = main(["run", "hall_static", "--out", str(tmp_path), "--nstep", str(NSTEP),
                 "--no-cache"])
    assert code == 0
    out = capsys.readouterr().out
    assert "hall_static: completed, safe" in out and "solve" in out
    for name in ("report.json", "trajectory.csv", "mission.plan", "mission.png"):
        assert (tmp_path / name).stat().st_size > 0
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["status"] == "completed"


def test_cli_run_reports_an_abort_with_exit_code_1(tmp_path, capsys):
    from jaxavoid.cli import main

    code = main(["run", extra("hall_parked"), "--out", str(tmp_path), "--nstep", str(NSTEP),
                 "--no-cache"])
    assert code == 1
    assert "aborted" in capsys.readouterr().out
    assert (tmp_path / "report.json").exists()
    assert not (tmp_path / "mission.plan").exists() and not (tmp_path / "trajectory.csv").exists()
    code = main(["run", extra("hall_parked"), "--out", str(tmp_path), "--nstep", str(NSTEP),
                 "--no-cache", "--force"])
    assert code == 1
    assert "NOT SAFE" in json.loads((tmp_path / "mission.plan").read_text())["warning"]


@pytest.mark.slow
def test_cli_demo(tmp_path, capsys):
    from jaxavoid.cli import main

    code = main(["demo", "--out", str(tmp_path), "--nstep", str(NSTEP), "--no-cache"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "all completed and safe: True" in out
    for name in PAPER_CASES:
        assert (tmp_path / f"{name}.png").exists()
    assert (tmp_path / "hall_perpendicular_b0.gif").exists()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert len(summary["rows"]) == 18
