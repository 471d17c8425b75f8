"""The closed-loop campaign: deviations of the ground truth, evasive stops, scored missions."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from jaxavoid import campaign
from jaxavoid.batch.trees import take
from jaxavoid.campaign import oracle
from jaxavoid.errors import InvalidProblemError
from jaxavoid.mission import MissionOptions, run_mission
from jaxavoid.mission.geometry import evade, max_acceleration
from jaxavoid.world.path import Path
from jaxavoid.world.scenario import PAPER_CASES, ObstacleSpec, load_scenario

SCENARIOS = {name: load_scenario(name) for name in PAPER_CASES}


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(PAPER_CASES), st.integers(0, 2**31 - 1))
def test_a_deviation_changes_the_truth_only_after_its_time(name, seed):
    scenario = SCENARIOS[name]
    deviation = campaign.draw_deviation(scenario, np.random.default_rng(seed))
    changed = campaign.deviate(scenario, deviation)
    before = np.linspace(-3.0, deviation.time - 1e-3, 20)
    for old, new in zip(scenario.obstacles, changed.obstacles, strict=False):
        np.testing.assert_allclose(new.position(before), old.position(before), atol=1e-9)
    if deviation.kind == "late_crosser":
        assert len(changed.obstacles) == len(scenario.obstacles) + 1
        crosser = changed.obstacles[-1]
        t_cross = deviation.time + campaign.deviations.CROSSER_OFFSET / \
            campaign.deviations.WALK_SPEED
        on_leg = campaign.deviations.leg_point(scenario, t_cross)
        np.testing.assert_allclose(crosser.position(t_cross)[0, :2], on_leg[:2], atol=1e-9)
        assert np.linalg.norm(crosser.position(before)[:, :2] - on_leg[:2], axis=-1) == \
            pytest.approx(campaign.deviations.CROSSER_OFFSET)
    elif deviation.kind != "none":
        k = deviation.obstacle
        after = np.array([deviation.time + 1.0])
        moved = np.linalg.norm(changed.obstacles[k].position(after)
                               - scenario.obstacles[k].position(after))
        assert moved > 0.1, deviation


@pytest.mark.parametrize("field, deviation", [
    ("deviation.kind", campaign.Deviation(kind="teleport")),
    ("deviation.time", campaign.Deviation(kind="stop", time=0.0)),
    ("deviation.obstacle", campaign.Deviation(kind="stop", obstacle=3)),
])
def test_a_bad_deviation_names_the_field(field, deviation):
    with pytest.raises(InvalidProblemError, match=field):
        campaign.deviate(SCENARIOS["hall_perpendicular"], deviation)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 2.0), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi),
       st.floats(0.0, 2.0))
def test_an_evasive_stop_keeps_the_limits_and_ends_at_rest(speed, heading, push_dir, push):
    v = speed * np.array([np.cos(heading), np.sin(heading), 0.0])
    target = 2.0 * np.array([np.cos(push_dir), np.sin(push_dir), 0.0])
    p = evade([1.0, 2.0, 1.5], v, 3.0, target, push, decel=1.0)
    assert p.start == 3.0 and p.positions[0] == pytest.approx([1.0, 2.0, 1.5])
    _, speeds = p.speed_profile()
    assert np.max(speeds, initial=0.0) <= 2.0 + 1e-9
    assert max_acceleration(p) <= 1.0 + 1e-6
    assert np.concatenate([[0.0], speeds])[-1] <= 0.05 + 1e-9  # the brake's last 0.05 s


def test_a_long_evasive_push_flies_on_at_the_target_velocity():
    # From 2 m/s along x, steer to 2 m/s along y: 2.83 s at 1 m/s^2, then fly on until 4 s.
    p = evade([0.0, 0.0, 1.0], [2.0, 0.0, 0.0], 0.0, [0.0, 2.0, 0.0], 4.0, decel=1.0)
    np.testing.assert_allclose(p.velocity(np.array([3.5]))[0], [0.0, 2.0, 0.0], atol=1e-9)
    steer = np.sqrt(8.0)
    np.testing.assert_allclose(p.at(np.array([4.0]))[0],
                               [steer, steer + 2.0 * (4.0 - steer), 1.0], atol=1e-9)
    assert p.end == pytest.approx(6.0)


def _walker_case(p_obs, v_obs):
    """hall_perpendicular with one walker (radius 0.3 m, maneuver time = mission time) and a
    UAV flying along x at 2 m/s from (4, 6, 1.2) at t = 0."""
    spec = ObstacleSpec(name="walker", coeffs=tuple((float(p), float(v))
                                                    for p, v in zip(p_obs, v_obs, strict=True)),
                        radius=0.3, d_safety=1.0)
    scenario = dataclasses.replace(SCENARIOS["hall_perpendicular"], obstacles=(spec,))
    flown = Path(np.array([0.0, 4.0]), np.array([[4.0, 6.0, 1.2], [12.0, 6.0, 1.2]]))
    return scenario, flown


def test_the_oracle_certifies_a_head_on_walker_at_arm_s_length():
    scenario, flown = _walker_case([5.0, 6.0, 1.2], [-1.0, 0.0, 0.0])
    verdict = oracle.oracle(scenario, flown, 0.0, np.array([0.55]), 0.0)
    assert verdict.certified and verdict.verdict == "unavoidable"
    assert verdict.best_margin < 0.0


def test_the_oracle_finds_a_way_round_a_distant_crosser():
    scenario, flown = _walker_case([8.0, 3.0, 1.2], [0.0, 1.5, 0.0])
    verdict = oracle.oracle(scenario, flown, 0.0, np.array([0.55]), 0.0)
    assert not verdict.certified and verdict.verdict == "avoidable"
    assert verdict.best_margin >= 0.0 and verdict.best_maneuver != "flown path"


def test_one_oracle_run_answers_every_threshold_set_as_separate_runs_do():
    scenario, flown = _walker_case([8.0, 3.0, 1.2], [0.0, 1.5, 0.0])
    sets = np.array([[0.55], [1.0], [2.5]])
    together = oracle.oracles(scenario, flown, 0.5, sets, 0.0)
    assert together == tuple(oracle.oracle(scenario, flown, 0.5, row, 0.0) for row in sets)
    assert together[0].best_margin > together[2].best_margin


@settings(max_examples=40, deadline=None)
@given(st.floats(4.5, 9.0), st.floats(4.0, 8.0), st.floats(-np.pi, np.pi), st.floats(0.0, 1.5),
       st.floats(0.3, 2.0))
def test_a_certified_collision_has_no_way_out(x, y, heading, speed, threshold):
    v = speed * np.array([np.cos(heading), np.sin(heading), 0.0])
    scenario, flown = _walker_case([x, y, 1.2], v)
    verdict = oracle.oracle(scenario, flown, 0.0, np.array([threshold]), 0.0, horizon=4.0)
    if verdict.certified:  # sound: no maneuver of the family (nor the flown path) keeps it
        assert verdict.best_margin < 0.0, verdict


@pytest.fixture(scope="module")
def outcomes():
    jax.config.update("jax_enable_x64", True)
    scenario = SCENARIOS["hall_perpendicular"]
    # The walker speeds up 1.5 s before it meets the UAV: the replan is infeasible and the
    # fallback must evade (braking along the plan runs into the walker).
    late = campaign.Deviation(kind="faster", time=2.3, factor=1.5)
    # Head-on, the walker speeds up: the UAV evades sideways next to a column, and its retry
    # from there must not fly the straight line to the waypoint through the column.
    beside = campaign.Deviation(kind="faster", time=1.869, factor=1.5)
    return ([campaign.fly(scenario, 0.1, seed) for seed in range(2)],
            campaign.fly(scenario, 0.02, 100003, late),
            campaign.fly(SCENARIOS["hall_colinear"], 0.1, 100001, beside))


def test_nominal_missions_are_safe_and_counted(outcomes):
    nominal, _, _ = outcomes
    summary = campaign.summarize(nominal)
    assert summary["missions"] == 2 and summary["errors"] == 0
    assert summary["collisions"] == 0 and summary["violations"] == 0
    assert summary["completed"] == 2
    p, lo, hi = summary["p_collision"]
    assert p == 0.0 and lo == 0.0 and 0.0 < hi < 1.0


def test_a_late_deviation_is_evaded_and_explained(outcomes):
    _, late, _ = outcomes
    assert late.status == "completed" and late.fallbacks >= 1
    assert late.fallback_modes[0].startswith("evade"), late.fallback_modes
    assert late.kind == "faster" and "speeds up x1.5" in late.deviation
    assert not late.collision
    if late.violation:
        assert late.cause_class in ("inside the reaction time", "late detection"), late.cause
        assert "speeds up x1.5" in late.cause and "noticed" in late.cause
        assert late.oracle_safety in ("unavoidable", "avoidable", "undecided")


def test_a_retry_from_off_the_route_keeps_clear_of_the_prisms(outcomes):
    _, _, beside = outcomes
    assert beside.status == "completed" and beside.fallbacks >= 1
    assert beside.prism_clearance >= 0.0 and not beside.collision, beside


# ----------------------------------------------------------------------------- generated cases


@pytest.fixture(scope="module", params=[True, False], ids=["horizontal", "3d"])
def generated(request):
    jax.config.update("jax_enable_x64", True)
    return campaign.generate(40, seed=5, horizontal_only=request.param)


def test_generated_cases_cover_the_features(generated):
    problems, config, infos = generated
    assert np.asarray(problems.leg.start).shape == (40, 3) and config.nstep == 50
    assert all(3 <= len(i.boxes) <= campaign.generator.MAX_BOXES for i in infos)
    assert all(4.0 - 1e-9 <= i.leg_length for i in infos if i.expectation != "infeasible")
    assert any(i.line_blocked for i in infos) and any(i.starts_beside for i in infos)
    assert any(i.expectation == "infeasible" for i in infos)
    assert {o.split()[0] for i in infos for o in i.obstacles} >= {"static", "velocity"}


def test_a_case_infeasible_by_construction_has_no_passage(generated):
    problems, config, infos = generated
    for info in infos:
        if info.expectation != "infeasible":
            continue
        problem = take(problems, info.index)
        w, d = info.room
        ys, zs = np.linspace(0.0, d, 301), np.linspace(0.0, info.h_max, 41)
        if config.horizontal_only:
            zs = np.asarray(problem.leg.start)[2:3]
        grid = np.stack(np.meshgrid([w / 2], ys, zs, indexing="ij"), -1).reshape(-1, 3)
        mask = np.asarray(problem.room.mask)
        c = np.asarray(problem.room.centers)[mask]
        h = np.asarray(problem.room.halves)[mask] + float(problem.room.clearance)
        in_prism = np.any(np.all(np.abs(grid[:, None] - c[None]) < h[None], axis=-1), axis=1)
        static = np.asarray(problem.obstacles.coeffs)[0, :, 0]
        near = np.linalg.norm(grid - static, axis=-1) < float(problem.obstacles.d_safety[0])
        closed = in_prism | near
        assert closed.all(), (info, grid[~closed][:3])


def test_the_dense_check_agrees_with_the_verifier(generated):
    from jaxavoid import verify

    problems, config, infos = generated
    rng = np.random.default_rng(0)
    for info in infos[:10]:
        problem = take(problems, info.index)
        start, end = np.asarray(problem.leg.start), np.asarray(problem.leg.end)
        s = np.linspace(0.0, 1.0, config.nstep)[:, None]
        plan = start + s * (end - start) + rng.normal(0.0, 0.3, (config.nstep, 3)) * [1, 1, 0]
        plan[[0, -1]] = start, end
        tf = float(problem.leg.tf_sched)
        report = campaign.dense_check(problem, plan, tf)
        exact = jax.jit(verify)(problem, plan, tf)
        for mine, theirs in ((report.prism, exact.min_prism_clearance),
                             (report.obstacle, exact.min_obstacle_clearance)):
            theirs = float(theirs)
            assert mine >= theirs - 1e-9  # sampling never finds less than the exact minimum
            assert mine <= theirs + 0.05  # ... and misses little at 32 samples per segment


def test_recent_bias_flags_a_fit_that_misses_the_samples_since_an_exit():
    from jaxavoid.mission.tracks import Track, recent_bias

    rng = np.random.default_rng(0)
    track = Track(index=0, name="person", radius=0.3, d_floor=1.0)
    for i in range(60):  # 5 s standing, then 1 s walking at 0.8 m/s along y
        t = 0.1 * i
        y = 0.8 * max(t - 5.0, 0.0)
        track.add(t, [2.0, 3.0 + y, 1.2] + rng.normal(0.0, 0.05, 3))
    standing = {"coeffs": np.array([[2.0, 0, 0], [3.0, 0, 0], [1.2, 0, 0]]), "t_ref": 5.9}
    assert recent_bias(track, standing, since=5.3, sigma=0.05)
    early = Track(index=0, name="person", radius=0.3, d_floor=1.0)
    for t, p in zip(track.times[:50], track.positions[:50], strict=True):
        early.add(t, p)
    assert not recent_bias(early, standing, since=4.0, sigma=0.05)


# ----------------------------------------------------------------------------- generated missions


@pytest.fixture(scope="module")
def generated_missions():
    jax.config.update("jax_enable_x64", True)
    from jaxavoid.campaign import missions

    return missions, missions.generated_scenarios(12, seed=0, horizontal_only=True)


def test_a_generated_case_becomes_its_mission(generated_missions):
    missions, (scenarios, infos) = generated_missions
    problems, _, _ = campaign.generate(12, seed=0, horizontal_only=True)
    for i, (scenario, info) in enumerate(zip(scenarios, infos, strict=True)):
        problem = take(problems, i)
        mask = np.asarray(problem.room.mask)
        assert len(scenario.room.prisms) == int(mask.sum())
        np.testing.assert_allclose([p.center for p in scenario.room.prisms],
                                   np.asarray(problem.room.centers)[mask])
        assert scenario.room.clearance == pytest.approx(float(problem.room.clearance))
        np.testing.assert_allclose(scenario.start, np.asarray(problem.leg.start))
        assert len(scenario.obstacles) == int(np.asarray(problem.obstacles.mask).sum())
        for o, c in zip(scenario.obstacles, np.asarray(problem.obstacles.coeffs), strict=False):
            # the truth the mission flies against is the case's motion at every time
            t = np.array([0.0, 1.7, 4.0])
            np.testing.assert_allclose(o.position(t),
                                       np.polynomial.polynomial.polyval(t, c.T).T, atol=1e-12)
        assert f"case {info.index}" in scenario.description


def test_unflyable_cases_say_why(generated_missions):
    missions, (scenarios, infos) = generated_missions
    reasons = [missions.unflyable(s) for s in scenarios]
    assert any(reasons) and not all(reasons)
    assert all(r.startswith("route: ") or "hovering UAV" in r for r in reasons if r)
    for scenario in scenarios:
        deviation = missions.deviation_for(scenario, np.random.default_rng(0))
        assert deviation.kind != "none"
        if not scenario.obstacles:
            assert deviation.kind == "late_crosser"


@pytest.mark.parametrize("horizontal_only", [True, False], ids=["horizontal", "3d"])
def test_generated_missions_fly_safely(horizontal_only):
    """The first four flyable cases of ``bench/closed_loop_generated.py`` per mode, flown as
    generated with the bench's noise and seed: no collision, no violation."""
    from jaxavoid.campaign import missions

    scenarios, _ = missions.generated_scenarios(12, seed=0, horizontal_only=horizontal_only)
    flyable = [(i, s) for i, s in enumerate(scenarios) if not missions.unflyable(s)][:4]
    assert len(flyable) == 4
    for i, scenario in flyable:
        sigma, _ = missions.draw_flight(scenario, 0, horizontal_only, i)
        outcome = campaign.fly(scenario, sigma, i, options=MissionOptions(preflight="plan"))
        assert outcome.status in ("completed", "aborted"), outcome
        assert not outcome.collision and not outcome.violation, outcome


def test_a_start_taken_for_a_smooth_motion_is_tested_again_later():
    """Generated 3D case 20 with its deviation (``bench/closed_loop_generated.py``): a person
    who stood still starts walking. The first corridor exit's refit takes the motion as smooth
    (a quadratic through the standing and the first steps); a later fit finds the change
    (a deferred ``motion_change``) and the mission keeps d_safety. Without the later test the
    quadratic's growing speed estimate brought the UAV 0.119 m inside d_safety."""
    from jaxavoid.campaign import missions

    scenarios, _ = missions.generated_scenarios(21, seed=0, horizontal_only=False)
    scenario = scenarios[20]
    sigma, deviation = missions.draw_flight(scenario, 0, False, 20)
    flown = campaign.deviate(campaign.with_sigma(scenario, sigma), deviation)
    result = run_mission(flown, MissionOptions(preflight="plan", seed=100_020))
    changes = [e for e in result.events if e["event"] in ("motion_smooth", "motion_change")
               and e["obstacle"] == "late crosser"]
    assert [e["event"] for e in changes[:2]] == ["motion_smooth", "motion_change"], changes
    assert changes[1]["deferred"] and changes[1]["onset"] <= changes[1]["time"]
    assert result.safe and result.status == "completed"


def test_a_walker_that_turns_is_refitted_with_a_velocity():
    """``bench/closed_loop.py`` deviating hall_oblique 8: the walker turns by 71 deg and leaves
    its corridor 4 samples later, at a periodic re-check. The refit from those 4 samples used
    to be order 0 (the order test needs 5 for a velocity): it predicted the walker standing
    still, the re-plan flew into its new path, and the UAV came 0.285 m inside contact. The
    refit after a change is now order 1 at least, and the UAV keeps clear of contact."""
    deviation = campaign.Deviation(kind="turn", obstacle=0, time=2.2566525077496387,
                                   angle=1.2364043794034658)
    outcome = campaign.fly(load_scenario("hall_oblique"), 0.05, 100_008, deviation)
    assert outcome.status == "completed" and not outcome.collision, outcome
    assert outcome.min_contact_margin > 0.1, outcome


def test_a_collision_carries_the_oracle_at_the_detection_and_at_the_runner_s_reaction():
    """``bench/closed_loop.py`` deviating hall_perpendicular 20 (sigma 0.1 m): the walker turns
    by 123 deg 0.54 s before the closest approach. The oracle certifies the contact unavoidable
    3 sensor periods after the turn, with a negative best margin; the runner reacts later
    still, and a certificate cannot lapse (the reachable set only shrinks), so it is
    unavoidable from there too. The summary counts both verdicts."""
    deviation = campaign.Deviation(kind="turn", obstacle=0, time=2.991608205994426,
                                   angle=2.1457704502829595)
    outcome = campaign.fly(load_scenario("hall_perpendicular"), 0.1, 100_020, deviation)
    assert outcome.collision, outcome
    assert outcome.oracle_contact == "unavoidable" and outcome.oracle_contact_margin < 0.0
    assert outcome.oracle_contact_noticed == "unavoidable", outcome
    summary = campaign.summarize([outcome])
    assert summary["collision_oracle_noticed"]["unavoidable"] == 1
    assert sum(summary["collision_oracle_noticed"].values()) == 1
