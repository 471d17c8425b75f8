"""Fleet scenario files: the shipped ones load and give valid, batchable member problems; the
people's polynomials are shifted exactly to each member's clock; bad documents raise typed
errors naming the field. No solver runs."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import tomllib

from jaxavoid.errors import FleetError, ScenarioFileError
from jaxavoid.validate import check_problem
from jaxavoid.world.fleet_scenario import (
    FLEET_DIR,
    fleet_scenario_names,
    is_fleet_scenario,
    load_fleet_scenario,
    obstacle_coeffs_at,
    parse_fleet_scenario,
    shift_polynomial,
)
from jaxavoid.world.route import inflated_boxes, segments_hit
from jaxavoid.world.scenario import SCENARIO_DIR

SHIPPED = ("corridor_head_on", "hall_crossing_four", "hall_people_four",
           "warehouse_aisles_eight")
DOC_PATH = FLEET_DIR / "in_memory.toml"  # resolves "../rooms/hall.toml"; never written


def polyval(coeffs, t):
    """``(len(t), 3)`` positions of ``(3, D)`` coefficients at times ``t``."""
    return np.polynomial.polynomial.polyval(np.asarray(t, float), np.asarray(coeffs).T).T


@pytest.fixture(scope="module")
def scenarios():
    return {name: load_fleet_scenario(name) for name in SHIPPED}


def test_the_shipped_fleet_scenarios_are_the_four():
    assert tuple(fleet_scenario_names()) == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_fleet_scenario_loads(scenarios, name):
    s = scenarios[name]
    assert s.name == name and s.description
    assert 2 <= len(s.uavs) <= 8
    assert len({u.name for u in s.uavs}) == len(s.uavs)
    assert load_fleet_scenario(FLEET_DIR / f"{name}.toml") == s  # a path works as a name
    with open(FLEET_DIR / f"{name}.toml", "rb") as f:
        assert is_fleet_scenario(tomllib.load(f))


def test_the_scenarios_have_the_sizes_asked_for(scenarios):
    sizes = {name: len(s.uavs) for name, s in scenarios.items()}
    assert sizes == {"corridor_head_on": 2, "hall_crossing_four": 4, "hall_people_four": 4,
                     "warehouse_aisles_eight": 8}
    assert len(scenarios["hall_people_four"].obstacles) == 2
    assert all(len(u.waypoints) in (2, 3) for u in scenarios["warehouse_aisles_eight"].uavs)
    assert any(u.start_delay > 0 for u in scenarios["warehouse_aisles_eight"].uavs)
    assert all(u.radius == 0.3 for u in scenarios["corridor_head_on"].uavs)


@pytest.mark.parametrize("name", SHIPPED)
def test_every_leg_is_feasible_alone(scenarios, name):
    """Straight legs clear of every inflated prism, at most 1/1.2 of v_max as scheduled."""
    s = scenarios[name]
    lo, hi = inflated_boxes(s.room)
    for u in s.uavs:
        w = np.asarray(u.waypoints)
        length = np.linalg.norm(np.diff(w, axis=0), axis=1)
        assert np.all(np.asarray(u.tf_sched) >= 1.2 * length / u.v_max), u.name
        assert not segments_hit(w[:-1], w[1:], lo, hi).any(), u.name


@pytest.mark.parametrize("name", SHIPPED)
def test_members_pass_check_problem_for_every_leg(scenarios, name):
    s = scenarios[name]
    config = s.config(50)
    assert config.nstep == 50 and config.horizontal_only == s.horizontal_only
    starts = s.leg_start_times()
    for leg in range(s.max_legs):
        members = s.members(leg, config=config)  # checks every problem too
        assert [m.name for m in members] == [u.name for u in s.uavs]
        shapes = None
        for uav, member, times in zip(s.uavs, members, starts, strict=True):
            check_problem(member.problem, config)
            k = min(leg, uav.legs - 1)
            assert member.start_time == pytest.approx(times[k])
            assert member.radius == uav.radius
            p = member.problem
            np.testing.assert_allclose(p.leg.start, uav.waypoints[k])
            np.testing.assert_allclose(p.leg.end, uav.waypoints[k + 1])
            assert float(p.leg.tf_sched) == uav.tf_sched[k]
            assert bool(p.leg.fix_v_start) == uav.at_rest(k)
            assert bool(p.leg.fix_v_end) == uav.at_rest(k + 1)
            assert float(p.limits.v_max) == uav.v_max and float(p.weights.a) == uav.a
            leaf_shapes = [np.shape(x) for x in (p.room.centers, p.obstacles.coeffs)]
            assert shapes in (None, leaf_shapes)  # one shape for the fleet: they batch
            shapes = leaf_shapes


def test_leg_start_times_add_the_schedules_and_nothing_for_hovers(scenarios):
    s = scenarios["warehouse_aisles_eight"]
    for uav, times in zip(s.uavs, s.leg_start_times(), strict=True):
        expected = uav.start_delay + np.concatenate([[0.0], np.cumsum(uav.tf_sched)[:-1]])
        np.testing.assert_allclose(times, expected)
    charlie = next(u for u in s.uavs if u.name == "charlie")
    assert charlie.hover_at == (1,) and charlie.leg_start_times() == (0.0, 9.0)


def test_a_uav_with_fewer_legs_gives_its_last_leg(scenarios):
    s = scenarios["warehouse_aisles_eight"]
    assert s.max_legs == 2
    members = s.members(1)
    for uav, member in zip(s.uavs, members, strict=True):
        np.testing.assert_allclose(member.problem.leg.end, uav.waypoints[-1])
    charlie = s.uavs[2]
    assert members[2].start_time == 9.0 and bool(members[2].problem.leg.fix_v_start)
    assert charlie.at_rest(1) and not s.uavs[0].at_rest(1)
    assert not bool(s.members(0)[0].problem.leg.fix_v_end)  # alpha passes its corner
    for bad in (-1, 2, 1.0, True):
        with pytest.raises(FleetError) as info:
            s.members(bad)
        assert info.value.field == "leg"


def test_the_shifted_people_give_the_fleet_clock_positions(scenarios):
    s = scenarios["hall_people_four"]
    for leg in range(s.max_legs):
        for member in s.members(leg):
            coeffs = np.asarray(member.problem.obstacles.coeffs)
            tau = np.linspace(0.0, 6.0, 25)  # all before the turn at t = 10 s
            for k, person in enumerate(s.obstacles):
                if person.changes:
                    assert member.start_time + tau[-1] < person.changes[0].time
                np.testing.assert_allclose(polyval(coeffs[k], tau),
                                           person.position(member.start_time + tau),
                                           rtol=0, atol=1e-12)
    assert {m.start_time for m in s.members(0)} == {0.0, 3.8, 1.5}


def test_shift_polynomial_is_exact():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(3, 5))
    t = np.linspace(-2.0, 3.0, 11)
    for t0 in (0.0, 1.7, -4.25, 30.0):
        q = shift_polynomial(c, t0)
        np.testing.assert_allclose(polyval(q, t), polyval(c, t + t0), rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(shift_polynomial(shift_polynomial(c, 1.5), 2.5),
                               shift_polynomial(c, 4.0), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(shift_polynomial(c, 0.0), c)
    np.testing.assert_allclose(shift_polynomial([1.0, 2.0, 3.0], 2.0), [17.0, 14.0, 3.0])


def test_a_leg_after_a_motion_change_sees_the_new_segment():
    doc = base_doc()
    doc["uav"][0].update(waypoints=[[2.0, 6.0, 1.2], [6.0, 6.0, 1.2], [11.0, 6.0, 1.2]],
                         tf_sched=[4.0, 5.0], start_delay=1.0)
    doc["obstacle"] = [{"name": "walker", "position": [11.0, 1.0, 1.2],
                        "velocity": [0.0, 0.5, 0.0], "acceleration": [0.0, 0.1, 0.0],
                        "change": [{"time": 3.0, "velocity": [-0.6, 0.2, 0.0],
                                    "acceleration": [0.02, 0.0, 0.0]}]}]
    s = parse_fleet_scenario(doc, DOC_PATH)
    person = s.obstacles[0]
    first, second = s.members(0)[0], s.members(1)[0]
    assert first.start_time == 1.0 and second.start_time == 5.0
    tau = np.linspace(0.0, 1.9, 9)  # the first leg's clock, before the change at t = 3 s
    np.testing.assert_allclose(polyval(first.problem.obstacles.coeffs[0], tau),
                               person.position(1.0 + tau), atol=1e-12)
    tau = np.linspace(0.0, 5.0, 11)  # the second leg starts after the change
    np.testing.assert_allclose(polyval(second.problem.obstacles.coeffs[0], tau),
                               person.position(5.0 + tau), atol=1e-12)
    np.testing.assert_allclose(obstacle_coeffs_at(person, 3.0)[:, 0], person.position(3.0)[0])


def base_doc() -> dict:
    """A valid two-UAV document in the hall."""
    return {
        "name": "doc",
        "room": "../rooms/hall.toml",
        "horizontal_only": True,
        "limits": {"v_max": 2.0, "a_max": 1.0},
        "uav": [
            {"name": "a", "waypoints": [[2.0, 6.0, 1.2], [11.0, 6.0, 1.2]], "tf_sched": [8.0]},
            {"name": "b", "waypoints": [[16.0, 6.0, 1.2], [6.5, 6.0, 1.2]], "tf_sched": [8.0],
             "radius": 0.25, "start_delay": 1.0},
        ],
    }


def test_the_base_document_is_valid():
    s = parse_fleet_scenario(base_doc(), DOC_PATH)
    assert [u.name for u in s.uavs] == ["a", "b"] and s.uavs[1].radius == 0.25
    assert s.margin == 0.2 and s.uavs[0].a == 1.0 and s.uavs[0].b == 0.0
    assert s.room.h_max == 2.5 and len(s.members()) == 2


def _set(path, value):
    def edit(doc):
        target = doc
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return edit


def _delete(path):
    def edit(doc):
        target = doc
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]
    return edit


def _more_uavs(count):
    def edit(doc):
        doc["uav"] = [{"name": f"u{k}", "waypoints": [[2.0 + k, 1.0, 1.2], [2.0 + k, 2.0, 1.2]],
                       "tf_sched": [2.0]} for k in range(count)]
    return edit


BAD_DOCUMENTS = {
    "one uav": (_more_uavs(1), "uav"),
    "nine uavs": (_more_uavs(9), "uav"),
    "same name": (_set(("uav", 1, "name"), "a"), "uav[1].name"),
    "negative radius": (_set(("uav", 1, "radius"), -0.3), "uav[1].radius"),
    "misspelt key": (_set(("uav", 0, "vmax"), 2.0), "uav[0].vmax"),
    "unknown top key": (_set(("margn",), 0.2), "margn"),
    "above the ceiling": (_set(("uav", 0, "waypoints", 1), [11.0, 6.0, 2.6]),
                          "uav[0].waypoints[1]"),
    "inside a column": (_set(("uav", 1, "waypoints", 0), [13.5, 3.1, 1.2]),
                        "uav[1].waypoints[0]"),
    "starts too close": (_set(("uav", 1, "waypoints", 0), [2.0, 6.7, 1.2]),
                         "uav[1].waypoints[0]"),
    "ends too close": (_set(("uav", 1, "waypoints", 1), [11.0, 5.3, 1.2]),
                       "uav[1].waypoints[1]"),
    "too fast": (_set(("uav", 0, "tf_sched"), [4.0]), "uav[0].tf_sched[0]"),
    "one duration too many": (_set(("uav", 0, "tf_sched"), [4.0, 4.0]), "uav[0].tf_sched"),
    "negative delay": (_set(("uav", 1, "start_delay"), -1.0), "uav[1].start_delay"),
    "hover out of range": (_set(("uav", 0, "hover_at"), [2]), "uav[0].hover_at"),
    "no speed limit": (_delete(("limits", "v_max")), "uav[0].v_max"),
    "no acceleration limit": (_delete(("limits", "a_max")), "uav[0].a_max"),
    "zero-length leg": (_set(("uav", 0, "waypoints", 1), [2.0, 6.0, 1.2]),
                        "uav[0].waypoints[1]"),
    "bad person": (_set(("obstacle",), [{"position": [1.0, 2.0, 1.2], "velocity": [1, 2]}]),
                   "obstacle[0].velocity"),
    "string margin": (_set(("margin",), "0.2"), "margin"),
    "uav not a table": (_set(("uav",), {"name": "a"}), "uav"),
    "missing room": (_set(("room",), "rooms/nowhere.toml"), "room"),
}


@pytest.mark.parametrize("case", BAD_DOCUMENTS, ids=str)
def test_a_bad_document_raises_a_typed_error_naming_the_field(case):
    edit, field = BAD_DOCUMENTS[case]
    doc = copy.deepcopy(base_doc())
    edit(doc)
    with pytest.raises(ScenarioFileError) as info:
        parse_fleet_scenario(doc, DOC_PATH)
    assert info.value.field == field, str(info.value)
    assert info.value.path == str(DOC_PATH)


def test_files_that_cannot_be_read_raise_typed_errors(tmp_path):
    with pytest.raises(ScenarioFileError, match="file not found"):
        load_fleet_scenario(tmp_path / "missing.toml")
    (tmp_path / "broken.toml").write_text("name = [")
    with pytest.raises(ScenarioFileError, match="not valid TOML"):
        load_fleet_scenario(tmp_path / "broken.toml")


def test_a_single_uav_scenario_is_not_a_fleet_scenario():
    with open(SCENARIO_DIR / "hall_perpendicular.toml", "rb") as f:
        assert not is_fleet_scenario(tomllib.load(f))
    assert is_fleet_scenario(base_doc())
