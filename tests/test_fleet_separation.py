"""The exact pairwise separation of piecewise-linear plans (issue 16, the check every
deconfliction scheme is held to)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from jaxavoid.errors import FleetError
from jaxavoid.fleet import TimedPath, closest_approach, conflicts, pairwise_approaches


def _dense(a: TimedPath, b: TimedPath, samples: int = 20001) -> float:
    t0, t1 = max(a.times[0], b.times[0]), min(a.times[-1], b.times[-1])
    t = np.linspace(t0, t1, samples)
    return float(np.linalg.norm(a.position(t) - b.position(t), axis=1).min())


def test_head_on_in_a_corridor_meets_at_the_middle():
    a = TimedPath([0.0, 10.0], [[0.0, 0.0, 1.5], [10.0, 0.0, 1.5]])
    b = TimedPath([0.0, 10.0], [[10.0, 0.4, 1.5], [0.0, 0.4, 1.5]])
    ap = closest_approach(a, b)
    assert ap.distance == pytest.approx(0.4) and ap.time == pytest.approx(5.0)
    np.testing.assert_allclose(ap.point_a, [5.0, 0.0, 1.5])
    np.testing.assert_allclose(ap.point_b, [5.0, 0.4, 1.5])


def test_a_crossing_at_different_times_is_not_a_meeting():
    a = TimedPath([0.0, 4.0], [[-2.0, 0.0, 1.0], [2.0, 0.0, 1.0]])  # through (0, 0) at t = 2
    b = TimedPath([0.0, 4.0], [[0.0, -4.0, 1.0], [0.0, 0.0, 1.0]])  # reaches (0, 0) at t = 4
    ap = closest_approach(a, b)
    # relative position (t - 2, 4 - t): closest at t = 3, distance sqrt(2)
    assert ap.distance == pytest.approx(np.sqrt(2.0)) and ap.time == pytest.approx(3.0)


def test_breaks_of_either_plan_inside_the_other_segment_count():
    a = TimedPath([0.0, 10.0], [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    b = TimedPath([0.0, 4.0, 6.0, 10.0], [[0.0, 3.0, 0.0], [4.0, 3.0, 0.0], [6.0, 0.2, 0.0],
                                          [10.0, 3.0, 0.0]])  # dips to 0.2 m at t = 6
    assert closest_approach(a, b).distance == pytest.approx(0.2)
    assert closest_approach(a, b).time == pytest.approx(6.0)


def test_only_the_shared_time_counts_unless_held():
    a = TimedPath([0.0, 2.0], [[0.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    b = TimedPath([3.0, 5.0], [[2.0, 0.0, 1.0], [2.0, 5.0, 1.0]])  # starts where a ends
    assert closest_approach(a, b).distance == np.inf
    held = closest_approach(a, b, hold=True)
    assert held.distance == pytest.approx(0.0) and 2.0 <= held.time <= 3.0


def test_a_hover_is_a_one_node_path():
    hover = TimedPath([0.0], [[1.0, 1.0, 1.0]])
    fly = TimedPath([0.0, 1.0], [[0.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    assert closest_approach(hover, fly).distance == pytest.approx(np.sqrt(2.0))  # at t = 0
    assert closest_approach(hover, fly, hold=True).distance == pytest.approx(1.0)


paths = st.integers(2, 7).flatmap(lambda m: st.tuples(
    st.lists(st.floats(0.05, 3.0), min_size=m - 1, max_size=m - 1),
    st.lists(st.tuples(*[st.floats(-5.0, 5.0)] * 3), min_size=m, max_size=m),
    st.floats(-2.0, 2.0)))


def _path(spec):
    steps, nodes, start = spec
    return TimedPath(start + np.r_[0.0, np.cumsum(steps)], nodes)


@settings(max_examples=60, deadline=None)
@given(paths, paths)
def test_the_exact_minimum_is_attained_and_no_sample_goes_below_it(sa, sb):
    a, b = _path(sa), _path(sb)
    ap = closest_approach(a, b)
    if not np.isfinite(ap.distance):
        assert min(a.times[-1], b.times[-1]) < max(a.times[0], b.times[0])
        return
    assert ap.distance <= _dense(a, b) + 1e-9
    # attained: the two positions at the reported time are that far apart
    at = [ap.time]
    np.testing.assert_allclose(np.linalg.norm(a.position(at) - b.position(at)), ap.distance,
                               atol=1e-9)
    np.testing.assert_allclose(ap.point_a, a.position(at)[0], atol=1e-12)


def test_pairwise_table_and_conflicts():
    row = [TimedPath([0.0, 10.0], [[0.0, y, 1.5], [10.0, y, 1.5]]) for y in (0.0, 0.5, 3.0)]
    dist, when = pairwise_approaches(row)
    assert dist[0, 1] == pytest.approx(0.5) and dist[1, 2] == pytest.approx(2.5)
    assert np.isinf(dist[0, 0]) and np.isnan(when[1, 1])
    assert [c[:2] for c in conflicts(row, 1.0)] == [(0, 1)]
    need = np.full((3, 3), 3.5)
    assert [c[:2] for c in conflicts(row, need)] == [(0, 1), (0, 2), (1, 2)]


def test_bad_paths_and_separations_name_the_field():
    with pytest.raises(FleetError, match="path.times"):
        TimedPath([0.0, 0.0], [[0, 0, 0], [1, 0, 0]])
    with pytest.raises(FleetError, match="path.nodes"):
        TimedPath([0.0, 1.0], [[0, 0, 0]])
    with pytest.raises(FleetError, match="non-finite"):
        TimedPath([0.0, np.nan], [[0, 0, 0], [1, 0, 0]])
    row = [TimedPath([0.0], [[0.0, 0.0, 0.0]])] * 2
    with pytest.raises(FleetError, match="separation"):
        conflicts(row, -1.0)
    err = pickle.loads(pickle.dumps(FleetError("separation", -1.0, "must be >= 0")))
    assert err.field == "separation"
