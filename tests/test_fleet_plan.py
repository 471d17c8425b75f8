"""Deconflicted fleet plans (issue 16): both schemes on crossing fleets, checked by code that
shares nothing with the planner (dense sampling of the plans, the verifier per member)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxavoid import Config, make_leg, make_problem, make_room
from jaxavoid.errors import FleetError
from jaxavoid.fleet import SCHEMES, FixedPlan, FleetMember, TimedPath, plan_fleet, random_fleet

CONFIG = Config(nstep=30)
CAPACITY = 8  # one compiled program for every fleet in this module


def _dense_min_gap(plan) -> float:
    """Smallest ``distance - required`` over all pairs, by sampling every 5 ms from the
    earliest start to the latest end (the UAVs wait at their starts and hover at their ends)."""
    t0 = min(p.times[0] for p in plan.paths)
    t1 = max(p.times[-1] for p in plan.paths)
    t = np.linspace(t0, t1, int((t1 - t0) / 0.005) + 2)
    pos = [np.stack([np.interp(t, p.times, p.nodes[:, a]) for a in range(3)], 1)
           for p in plan.paths]
    gap = np.inf
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            d = np.linalg.norm(pos[i] - pos[j], axis=1) - plan.required[i, j]
            gap = min(gap, float(d.min()))
    return gap


def _check_honest(plan) -> None:
    dense = _dense_min_gap(plan)
    if plan.deconflicted:
        assert dense >= -1e-6, f"{plan.scheme} claims a deconflicted fleet but {dense} m"
        assert plan.min_clearance() >= -1e-9
    else:
        assert plan.min_clearance() < 0
    for k, sol in enumerate(plan.solutions):  # the members; fixed plans come after them
        if not plan.aborted[k]:
            assert int(sol.status) == 0 and bool(sol.report.passed)
            np.testing.assert_allclose(plan.paths[k].nodes, sol.positions)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_four_uavs_crossing_at_the_centre_are_deconflicted(scheme):
    members = _crossing(4)
    plan = plan_fleet(members, CONFIG, scheme=scheme, capacity=CAPACITY)
    assert plan.status == "deconflicted" and plan.success
    _check_honest(plan)
    assert plan.rounds[0].replanned == (0, 1, 2, 3)
    assert plan.rounds[0].conflicts > 0  # alone, every leg goes through the centre
    assert len(plan.rounds) >= 2 and plan.rounds[-1].conflicts == 0
    if scheme == "priority":  # the first member never re-plans: it sees nobody
        assert all(0 not in r.replanned for r in plan.rounds[1:])
        assert len(plan.rounds) <= 1 + len(members)


def _crossing(count: int) -> list[FleetMember]:
    """``count`` UAVs from a circle of 6 m through the centre of an empty hall, all at once."""
    room = make_room(np.zeros((0, 3)), np.zeros((0, 3)), h_max=4.0)
    out = []
    for k in range(count):
        a = 2.0 * np.pi * k / count
        start = np.array([6.0 * np.cos(a), 6.0 * np.sin(a), 1.5 + 0.01 * k])
        end = np.r_[-start[:2], start[2]]
        leg = make_leg(start, end, 10.0, v_start=np.zeros(3), v_end=np.zeros(3))
        out.append(FleetMember(make_problem(room, leg, v_max=2.5, a_max=2.0, b=1.0),
                               radius=0.3, name=f"u{k}"))
    return out


def test_a_uav_waiting_where_another_ends_is_a_conflict_no_plan_can_hide():
    members = _crossing(2)  # 0 ends where 1 waits for its start, 20 s later
    late = FleetMember(members[1].problem, start_time=20.0, radius=0.3, name="late")
    plan = plan_fleet([members[0], late], CONFIG, scheme="jacobi", capacity=CAPACITY)
    assert plan.status == "conflict" and not plan.success
    assert 1 in plan.refused and "leg.start" in plan.refused[1]
    _check_honest(plan)


def test_legs_that_never_meet_need_one_round():
    members = _crossing(4)  # 0 crosses the hall along x, 1 along y, 20 s later
    late = FleetMember(members[1].problem, start_time=20.0, radius=0.3, name="late")
    plan = plan_fleet([members[0], late], CONFIG, scheme="jacobi", capacity=CAPACITY)
    assert plan.success and len(plan.rounds) == 1
    _check_honest(plan)


@pytest.mark.parametrize("seed", range(6))
def test_random_crossing_fleets_are_never_falsely_deconflicted(seed):
    rng = np.random.default_rng(seed)
    members = random_fleet(seed, int(rng.integers(2, 7)))
    for scheme in SCHEMES:
        _check_honest(plan_fleet(members, CONFIG, scheme=scheme, capacity=CAPACITY))


@pytest.mark.slow
def test_two_hundred_random_fleets_are_never_falsely_deconflicted():
    rng = np.random.default_rng(2026)
    reached = {s: 0 for s in SCHEMES}
    for seed in range(200):
        members = random_fleet(seed, int(rng.integers(2, 7)))
        for scheme in SCHEMES:
            plan = plan_fleet(members, CONFIG, scheme=scheme, capacity=CAPACITY)
            _check_honest(plan)
            reached[scheme] += plan.deconflicted
    assert min(reached.values()) >= 180, reached


def test_goals_closer_than_the_separation_are_refused():
    members = _crossing(2)
    room = members[0].problem.room
    leg = make_leg([0.0, -6.0, 1.5], members[0].problem.leg.end + np.array([0.0, 0.5, 0.0]),
                   10.0)
    near = FleetMember(make_problem(room, leg, v_max=2.5, a_max=2.0), radius=0.3)
    with pytest.raises(FleetError, match=r"members\[1\].problem.leg.end"):
        plan_fleet([members[0], near], CONFIG)


@pytest.mark.parametrize("kwargs, field", [
    (dict(scheme="gossip"), "scheme"),
    (dict(margin=-0.1), "margin"),
    (dict(capacity=1), "capacity"),
    (dict(max_rounds=-1), "max_rounds"),
])
def test_bad_fleet_options_are_refused_by_name(kwargs, field):
    with pytest.raises(FleetError, match=field):
        plan_fleet(_crossing(2), CONFIG, **kwargs)


def test_bad_members_are_refused_by_name():
    problem = _crossing(2)[0].problem
    with pytest.raises(FleetError, match="member.radius"):
        FleetMember(problem, radius=0.0)
    with pytest.raises(FleetError, match="member.start_time"):
        FleetMember(problem, start_time=float("nan"))
    with pytest.raises(FleetError, match="members"):
        plan_fleet([FleetMember(problem)], CONFIG)
    assert isinstance(FleetMember(problem).hover(), TimedPath)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_members_keep_clear_of_fixed_plans_that_never_change(scheme):
    members = _crossing(4)
    committed = TimedPath([0.0, 10.0], [[0.0, 6.0, 1.52], [0.0, -6.0, 1.52]])  # member 1's leg
    plan = plan_fleet([members[0], members[2]], CONFIG, scheme=scheme, capacity=CAPACITY,
                      fixed=[FixedPlan(committed, radius=0.3, name="in flight")])
    assert plan.deconflicted and len(plan.paths) == 3
    assert plan.paths[2] is committed
    assert plan.rounds[0].conflicts > 0 and plan.distances[2, 2] == np.inf
    _check_honest(plan)


def test_a_member_whose_start_is_taken_is_refused_and_waits_there():
    member = _crossing(2)[0]  # starts at (6, 0, 1.5)
    through = TimedPath([-1.0, 1.0], [[6.0, -1.0, 1.5], [6.0, 1.0, 1.5]])  # there at t = 0
    plan = plan_fleet([member], CONFIG, capacity=CAPACITY, fixed=[FixedPlan(through)])
    assert 0 in plan.refused and "leg.start" in plan.refused[0]
    assert plan.aborted[0] and plan.solutions[0] is None and not plan.success
    assert plan.status == "conflict" and plan.rounds[0].replanned == ()
