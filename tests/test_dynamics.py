"""Vehicle dynamics (jaxavoid.dynamics): the MuJoCo quadrotor, its controller and references,
vehicle files, flyability, and missions flown with ``dynamics="mujoco"``."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from jaxavoid.cli import main
from jaxavoid.dynamics import (
    DEFAULT_VEHICLE,
    Quadrotor,
    Reference,
    Vehicle,
    flight_report,
    flyability,
    load_vehicle,
    ramped_straight,
)
from jaxavoid.errors import MissionOptionsError, PreflightError, VehicleFileError
from jaxavoid.mission import MissionOptions, run_mission, run_missions
from jaxavoid.world.path import Path, hover, straight
from jaxavoid.world.scenario import load_scenario

VEHICLE = load_vehicle()


def test_default_vehicle_file_is_the_default_vehicle():
    assert load_vehicle(DEFAULT_VEHICLE) == Vehicle()


def test_hover_holds_position_within_a_centimetre():
    sim = Quadrotor(VEHICLE, [3.0, 4.0, 1.5], 0.0)
    sim.advance(hover([3.0, 4.0, 1.5], 0.0, 10.0), 10.0)
    err = sim.record.tracking_errors()
    assert err.shape[0] == 2500
    assert err.max() <= 0.01
    assert np.linalg.norm(sim.position - [3.0, 4.0, 1.5]) <= 1e-3


def test_hover_recovers_from_a_push():
    sim = Quadrotor(VEHICLE, [0.0, 0.0, 1.5], 0.0)
    sim.data.qvel[:3] = [0.3, -0.2, 0.1]  # a gust
    sim.advance(hover([0.0, 0.0, 1.5], 0.0, 4.0), 4.0)
    err = sim.record.tracking_errors()
    times = np.asarray(sim.record.times)
    assert err.max() < 0.1
    assert err[times >= 2.0].max() <= 0.01


def test_straight_leg_is_tracked_within_five_centimetres():
    sim = Quadrotor(VEHICLE, [1.0, 1.0, 1.2], 0.0)
    leg = ramped_straight([1.0, 1.0, 1.2], [13.0, 3.0, 1.6], 0.0, 6.0, v_max=2.0, a_max=1.0)
    sim.advance(leg, leg.end)
    sim.advance(hover(leg.positions[-1], leg.end, 2.0), leg.end + 2.0)
    err = sim.record.tracking_errors()
    assert err.max() <= 0.05
    assert np.linalg.norm(sim.position - [13.0, 3.0, 1.6]) <= 0.01
    report = flight_report(sim.record, VEHICLE)
    assert report["contacts"] == []
    assert report["tilt"]["max_deg"] < math.degrees(VEHICLE.max_tilt)
    assert report["thrust"]["max_ratio"] < 1.0


def test_contact_with_a_wall_is_detected_and_reported():
    wall = ("wall east", (6.0, 0.0, 1.5), (0.1, 3.0, 1.5))
    sim = Quadrotor(VEHICLE, [1.0, 0.0, 1.2], 0.0, prisms=[wall])
    leg = ramped_straight([1.0, 0.0, 1.2], [10.0, 0.0, 1.2], 0.0, 6.0, v_max=2.0, a_max=1.0)
    sim.advance(leg, leg.end)
    contacts = sim.record.contacts
    assert contacts, "flying through a wall must touch it"
    assert all(c["other"] == "prism wall east" for c in contacts)
    first = contacts[0]
    # the UAV's front reaches the wall's face (x = 5.9) when its centre is an arm's reach away
    at = np.interp(first["time"], np.asarray(sim.record.times),
                   np.asarray(sim.record.positions)[:, 0])
    assert 5.9 - VEHICLE.arm_length - VEHICLE.rotor_radius - 0.05 <= at <= 5.9
    assert flight_report(sim.record, VEHICLE)["contacts"] == contacts


def test_moving_obstacle_contact_is_detected():
    def walker(T):  # crosses the UAV at T = 4 s
        return np.stack([5.0 + 0 * T, -4.0 + 1.0 * T, 1.2 + 0 * T], -1)

    sim = Quadrotor(VEHICLE, [1.0, 0.0, 1.2], 0.0, obstacles=[("walker", 0.3, walker)])
    sim.advance(straight([1.0, 0.0, 1.2], [9.0, 0.0, 1.2], 0.0, 8.0), 8.0)
    assert any(c["other"] == "obstacle walker" for c in sim.record.contacts)


def test_reference_keeps_straight_lines_and_feeds_the_plans_acceleration():
    line = straight([0.0, 0.0, 1.0], [6.0, 3.0, 1.0], 0.0, 5.0)
    ref = Reference(line, 0.2)
    p, v, a = ref.sample(np.linspace(0.0, 5.0, 41))
    np.testing.assert_allclose(p, line.at(np.linspace(0.0, 5.0, 41)), atol=1e-9)
    np.testing.assert_allclose(v, np.broadcast_to([1.2, 0.6, 0.0], v.shape), atol=1e-9)
    np.testing.assert_allclose(a, 0.0, atol=1e-9)
    t = np.linspace(0.0, 4.0, 21)
    parabola = Path(t, np.stack([0.35 * t ** 2, 0 * t, 1.0 + 0 * t], -1))
    _, v, a = Reference(parabola, 0.2).sample(np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(a[:, 0], 0.7, atol=1e-9)
    np.testing.assert_allclose(v[:, 0], 0.7 * np.array([1.0, 2.0, 3.0]), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=12),
       st.floats(0.05, 0.4), st.floats(0.05, 0.5))
def test_reference_stays_near_the_plan(offsets, spacing, h):
    """The averaged plan is within ``max |second difference| h^2 / 6`` of a plan whose nodes
    are ``spacing`` apart, and its acceleration never exceeds the plan's largest one."""
    n = len(offsets)
    t = np.arange(n) * spacing
    pos = np.stack([t, np.cumsum(offsets) * spacing, np.ones(n)], -1)
    plan = Path(t, pos)
    v = np.diff(pos, axis=0) / spacing
    a_max = np.abs(np.diff(v, axis=0) / spacing).max() if n > 2 else 0.0
    ref = Reference(plan, h)
    tt = np.linspace(0.0, t[-1], 50)
    p, _, a = ref.sample(tt)
    window_a = a_max * max(1.0, spacing / h)  # a node step spread over one window
    assert np.abs(p - plan.at(tt)).max() <= window_a * h * h / 6.0 + 1e-9
    assert np.abs(a).max() <= window_a + 1e-6


def test_ramped_straight_keeps_the_limits_and_the_schedule_when_it_can():
    leg = ramped_straight([0.0, 0.0, 1.0], [20.0, 0.0, 1.0], 0.0, 14.0, v_max=2.0, a_max=1.0)
    assert leg.end == pytest.approx(14.0, abs=1e-6)
    _, speeds = leg.speed_profile()
    assert speeds.max() <= 2.0 + 1e-9
    fast = ramped_straight([0.0, 0.0, 1.0], [12.0, 0.0, 1.0], 0.0, 6.0, v_max=2.0, a_max=1.0)
    assert fast.end == pytest.approx(8.0, abs=1e-6)  # 6 s at 2 m/s plus the two ramps
    np.testing.assert_allclose(fast.positions[-1], [12.0, 0.0, 1.0])


def test_flyability_rejects_a_velocity_jump_and_accepts_a_ramp():
    ok = flyability(ramped_straight([0, 0, 1], [10, 0, 1], 0.0, 6.0, 2.0, 1.0), VEHICLE)
    assert ok.flyable and ok.score < 1.0
    assert ok.max_tilt < math.radians(10.0)
    jump = flyability(straight([0, 0, 1], [10, 0, 1], 0.0, 5.0), VEHICLE)
    assert not jump.flyable and jump.limiting == "tilt"
    assert jump.worst_time == pytest.approx(0.0, abs=0.3)
    moving = flyability(straight([0, 0, 1], [10, 0, 1], 0.0, 5.0), VEHICLE, v_start=None)
    assert moving.flyable  # already at 2 m/s along the line: nothing to do


def _vehicle_file(tmp_path, text):
    path = tmp_path / "v.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, field", [
    ("[body]\nmass = -1.0\n", "body.mass"),
    ("[body]\ninertia = [0.01, 0.01]\n", "body.inertia"),
    ("[body]\nmass = 'heavy'\n", "body.mass"),
    ("[limits]\nmax_tilt_deg = 95.0\n", "limits.max_tilt_deg"),
    ("[rotors]\nmax_thrust = 3.0\n", "rotors.max_thrust"),
    ("[simulation]\nphysics_hz = 300.0\n", "simulation.physics_hz"),
    ("[controller]\nsmoothing_s = 0.001\n", "controller.smoothing_s"),
    ("[controller]\nkp = 3.0\n", "controller.kp"),
    ("[wings]\nspan = 3.0\n", "wings"),
    ("[body]\nrotor_radius = 0.3\n", "body.rotor_radius"),
    ("[drag]\nlinear = nan\n", "drag.linear"),
])
def test_bad_vehicle_values_get_typed_errors(tmp_path, text, field):
    with pytest.raises(VehicleFileError) as info:
        load_vehicle(_vehicle_file(tmp_path, text))
    assert info.value.field == field
    assert field in str(info.value)


def test_unreadable_vehicle_files_get_typed_errors(tmp_path):
    with pytest.raises(VehicleFileError, match="file not found"):
        load_vehicle(tmp_path / "missing.toml")
    with pytest.raises(VehicleFileError, match="not valid TOML"):
        load_vehicle(_vehicle_file(tmp_path, "[body\nmass = 1"))


def test_a_vehicle_file_changes_the_airframe(tmp_path):
    v = load_vehicle(_vehicle_file(tmp_path, "name = 'heavy'\n[body]\nmass = 2.5\n"
                                              "[rotors]\nmax_thrust = 12.0\n"))
    assert v == dataclasses.replace(Vehicle(), name="heavy", mass=2.5, max_thrust=12.0)


def test_mission_options_name_a_bad_dynamics_mode_or_vehicle(tmp_path):
    with pytest.raises(MissionOptionsError, match="options.dynamics"):
        run_mission(load_scenario("hall_static"), MissionOptions(dynamics="rigid"))
    with pytest.raises(MissionOptionsError, match="options.vehicle"):
        run_mission(load_scenario("hall_static"), MissionOptions(dynamics="mujoco", vehicle=3))
    with pytest.raises(VehicleFileError, match="file not found"):
        run_mission(load_scenario("hall_static"),
                    MissionOptions(dynamics="mujoco", vehicle=str(tmp_path / "none.toml")))


def test_cli_rejects_a_bad_vehicle_file_before_flying(tmp_path, capsys):
    bad = _vehicle_file(tmp_path, "[body]\nmass = 0\n")
    code = main(["run", "hall_static", "--out", str(tmp_path / "out"), "--dynamics", "mujoco",
                 "--vehicle", str(bad)])
    assert code == 2
    assert "body.mass" in capsys.readouterr().err
    assert not (tmp_path / "out" / "report.json").exists()


@functools.cache
def flown(name: str):
    return run_mission(load_scenario(name), MissionOptions(nstep=40, dynamics="mujoco"))


def test_paper_case_flown_by_the_simulated_quadrotor():
    result = flown("hall_perpendicular")
    d = result.dynamics
    assert result.completed and result.safe
    assert d["contacts"] == []
    assert d["tracking_error"]["p95"] <= 0.10
    assert d["tracking_error"]["max"] <= 0.25
    for achieved, planned in zip(result.obstacle_distances, d["planned_obstacles"], strict=True):
        assert achieved["min_distance"] >= achieved["d_safety_spec"] - d["tracking_error"]["max"]
        assert abs(achieved["min_distance"] - planned["min_distance"]) <= \
            d["tracking_error"]["max"] + 1e-6
    # the flown path is the simulated one, the plan path the plans; both reach the waypoint
    assert result.path.times.shape[0] > 10 * result.plan_path.times.shape[0]
    np.testing.assert_allclose(result.plan_path.positions[-1], [17.0, 6.0, 1.2], atol=1e-9)
    np.testing.assert_allclose(result.path.positions[-1], [17.0, 6.0, 1.2], atol=0.05)
    report = result.report()
    assert report["dynamics"]["vehicle"] == VEHICLE.name
    checks = d["plan_flyability"]
    assert len(checks) == len(result.plans) >= 1
    assert all(c["flyable"] and c["score"] < 1.0 for c in checks)
    # with dynamics the avoidance plan into the last waypoint ends at rest: its last segment
    # is at most one acceleration step (a_max dt) fast
    avoid = result.plans[0]["path"]
    dt = avoid.times[-1] - avoid.times[-2]
    assert np.linalg.norm(avoid.velocity(avoid.end)[0]) <= 1.0 * dt + 1e-6


def test_kinematic_missions_report_no_dynamics():
    result = run_mission(load_scenario("hall_static"), MissionOptions(nstep=40))
    assert result.dynamics is None and result.planned is None
    assert result.plan_path is result.path


def test_missions_fly_in_a_pool_of_processes_in_job_order():
    empty = dataclasses.replace(load_scenario("hall_static"), obstacles=())
    slow = dataclasses.replace(empty, route=dataclasses.replace(
        empty.route, tf_sched=tuple(2.0 * t for t in empty.route.tf_sched)))
    jobs = [(empty, MissionOptions(nstep=40, dynamics="mujoco")),
            (slow, MissionOptions(nstep=40)), (empty, MissionOptions(nstep=40))]
    pooled = run_missions(jobs, workers=2)
    alone = [run_mission(*job) for job in jobs]
    for p, a in zip(pooled, alone, strict=True):
        assert p.status == a.status == "completed"
        assert p.path.end == pytest.approx(a.path.end)
        np.testing.assert_allclose(p.path.positions[-1], a.path.positions[-1], atol=1e-9)
    assert pooled[0].dynamics is not None and pooled[1].dynamics is None
    assert pooled[1].path.end > pooled[2].path.end


def test_pool_returns_or_raises_a_jobs_typed_error():
    empty = dataclasses.replace(load_scenario("hall_static"), obstacles=())
    too_fast = dataclasses.replace(empty, v_max=1.0)  # the legs are scheduled at 2 m/s
    jobs = [(too_fast, MissionOptions(nstep=40)), (empty, MissionOptions(nstep=40))]
    first, second = run_missions(jobs, workers=2, errors="return")
    assert isinstance(first, PreflightError) and first.check and "route.leg" in first.field
    assert second.status == "completed"
    with pytest.raises(PreflightError) as info:
        run_missions(jobs, workers=2)
    assert info.value.field == first.field
    with pytest.raises(MissionOptionsError, match="errors"):
        run_missions(jobs, errors="ignore")


def test_every_shipped_vehicle_file_loads():
    files = sorted(DEFAULT_VEHICLE.parent.glob("*.toml"))
    assert DEFAULT_VEHICLE in files and len(files) >= 2
    names = {load_vehicle(f).name for f in files}
    assert len(names) == len(files)
