"""The exact verifier against brute-force dense sampling, and on hand-made trajectories."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings, strategies as st

from jaxavoid import make_leg, make_obstacles, make_problem, make_room, verify
from jaxavoid.nlp.verifier import (
    obstacle_clearance,
    segment_box_signed_distance,
    segment_enters_box,
)

coord = st.floats(-3.0, 3.0, allow_nan=False)
size = st.floats(0.05, 2.0, allow_nan=False)


def _brute_signed(p0, p1, c, h, n=4001):
    s = np.linspace(0.0, 1.0, n)[:, None]
    pts = p0 + s * (p1 - p0)
    q = np.abs(pts - c) - h
    outside = np.sqrt(np.sum(np.maximum(q, 0.0) ** 2, axis=1))
    inside = np.minimum(q.max(axis=1), 0.0)
    return (outside + inside).min()


@settings(max_examples=60, deadline=None)
@given(
    st.lists(coord, min_size=3, max_size=3),
    st.lists(coord, min_size=3, max_size=3),
    st.lists(coord, min_size=3, max_size=3),
    st.lists(size, min_size=3, max_size=3),
)
def test_segment_box_matches_dense_sampling(p0, p1, c, h):
    p0, p1, c, h = (np.asarray(v) for v in (p0, p1, c, h))
    exact = float(segment_box_signed_distance(p0, p1, c, h))
    brute = _brute_signed(p0, p1, c, h)
    step = np.linalg.norm(p1 - p0) / 4000
    # The exact minimum is never above the sampled one, and at most one step below it.
    assert exact <= brute + 1e-9
    assert exact >= brute - step - 1e-9
    hit = bool(segment_enters_box(p0, p1, c, h))
    if brute < -1e-6:
        assert hit
    if exact > 1e-9:
        assert not hit


@settings(max_examples=60, deadline=None)
@given(
    st.lists(coord, min_size=3, max_size=3),
    st.lists(coord, min_size=3, max_size=3),
    st.lists(st.booleans(), min_size=3, max_size=3),
    st.lists(coord, min_size=3, max_size=3),
    st.lists(size, min_size=3, max_size=3),
)
def test_segment_box_closed_form_on_axis_parallel_and_point_segments(p0, p1, frozen, c, h):
    """Segments that do not move along some axes (the closed form's divisions by zero), down to
    a single point, under ``jit`` and ``vmap`` and in float32."""
    p0, p1, c, h = (np.asarray(v) for v in (p0, p1, c, h))
    p1 = np.where(frozen, p0, p1)
    brute = _brute_signed(p0, p1, c, h)
    step = np.linalg.norm(p1 - p0) / 4000
    batched = jax.jit(jax.vmap(segment_box_signed_distance))(
        *(np.stack([v, v]) for v in (p0, p1, c, h)))
    assert brute - step - 1e-9 <= float(batched[0]) <= brute + 1e-9
    single = segment_box_signed_distance(*(jnp.asarray(v, jnp.float32) for v in (p0, p1, c, h)))
    assert single.dtype == jnp.float32
    assert abs(float(single) - float(batched[1])) <= 1e-5


def _room_one_box():
    return make_room([[5.0, 0.0, 1.0]], [[1.0, 1.0, 1.0]], clearance=0.0, h_max=3.0)


def test_corner_cut_between_feasible_nodes_is_caught():
    room = _room_one_box()
    leg = make_leg([3.0, -1.5, 1.0], [7.0, 1.5, 1.0], 10.0)
    problem = make_problem(room, leg, v_max=2.0, a_max=1.0)
    # Both nodes of the middle segment lie outside the box; the segment cuts its corner.
    positions = jnp.array([[3.0, -1.5, 1.0], [3.9, -1.2, 1.0], [6.2, 1.1, 1.0], [7.0, 1.5, 1.0]])
    report = verify(problem, positions, 10.0)
    assert not bool(report.passed)
    assert int(report.segment_hits) >= 1
    assert float(report.prism_penetration) > 0.05


def _leg_with_obstacle():
    room = make_room(np.zeros((0, 3)), np.zeros((0, 3)), h_max=5.0)
    leg = make_leg([0.0, 0.0, 1.5], [10.0, 0.0, 1.5], 8.0)
    obstacles = make_obstacles([np.array([[5.0], [0.0], [1.5]])], [1.0])
    return make_problem(room, leg, v_max=2.0, a_max=1.0, obstacles=obstacles)


def test_straight_line_through_obstacle_fails_and_detour_passes():
    problem = _leg_with_obstacle()
    n = 41
    s = np.linspace(0.0, 1.0, n)
    straight = np.stack([10 * s, 0 * s, 1.5 + 0 * s], axis=1)
    report = verify(problem, straight, 8.0)
    assert not bool(report.passed)
    assert float(report.obstacle_intrusion) > 0.99
    detour = straight.copy()
    detour[:, 1] = 1.6 * np.sin(np.pi * s) ** 2
    report = verify(problem, detour, 8.0)
    assert bool(report.passed), report
    assert float(report.min_obstacle_clearance) > 0.0


def test_obstacle_clearance_matches_dense_sampling():
    room = make_room(np.zeros((0, 3)), np.zeros((0, 3)), h_max=5.0)
    leg = make_leg([0.0, 0.0, 1.5], [10.0, 0.0, 1.5], 8.0)
    coeffs = np.array([[6.0, -0.5, 0.02], [-2.0, 0.6, 0.05], [1.4, 0.0, 0.0]])
    problem = make_problem(
        room, leg, v_max=2.0, a_max=1.0, obstacles=make_obstacles([coeffs], [1.0])
    )
    rng = np.random.default_rng(0)
    positions = np.linspace([0.0, 0.0, 1.5], [10.0, 0.0, 1.5], 21) + rng.normal(0, 0.2, (21, 3))
    positions[0], positions[-1] = [0.0, 0.0, 1.5], [10.0, 0.0, 1.5]
    tf = 8.0
    gaps = np.asarray(obstacle_clearance(problem, jnp.asarray(positions), tf))[:, 0]
    t = np.linspace(0, tf, 21)
    for i in range(20):
        tt = np.linspace(t[i], t[i + 1], 2001)
        s = (tt - t[i]) / (t[i + 1] - t[i])
        uav = positions[i] + s[:, None] * (positions[i + 1] - positions[i])
        obs = np.polynomial.polynomial.polyval(tt, coeffs.T).T
        brute = np.min(np.linalg.norm(uav - obs, axis=1) - 1.0)
        assert gaps[i] <= brute + 1e-9
        assert gaps[i] >= brute - 1e-5


def test_verify_under_jit_and_vmap():
    problem = _leg_with_obstacle()
    s = np.linspace(0.0, 1.0, 21)
    base = np.stack([10 * s, 0 * s, 1.5 + 0 * s], axis=1)
    batch = np.stack([base, base + np.array([0.0, 0.0, 0.0]) * 0])
    batch[1, :, 1] = 1.6 * np.sin(np.pi * s) ** 2
    single = [verify(problem, b, 8.0) for b in batch]
    jitted = jax.jit(verify)(problem, batch[1], 8.0)
    vmapped = jax.vmap(verify, in_axes=(None, 0, None))(problem, batch, 8.0)
    assert [bool(r.passed) for r in single] == [False, True]
    assert bool(jitted.passed)
    np.testing.assert_array_equal(np.asarray(vmapped.passed), [False, True])
    np.testing.assert_allclose(
        np.asarray(vmapped.min_obstacle_clearance),
        [float(r.min_obstacle_clearance) for r in single],
        rtol=1e-12,
    )


def test_nonfinite_trajectory_fails():
    problem = _leg_with_obstacle()
    positions = np.zeros((5, 3))
    positions[2, 1] = np.nan
    report = verify(problem, positions, 8.0)
    assert not bool(report.passed) and not bool(report.finite)
