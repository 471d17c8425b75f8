"""NLP functions: signs, smoothing, between-point constraints, jit and vmap."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings, strategies as st

from jaxavoid import Config, make_leg, make_obstacles, make_problem, make_room, nlp, paper_scenarios
from jaxavoid.nlp.verifier import segment_box_signed_distance

point = st.lists(st.floats(-4.0, 4.0, allow_nan=False), min_size=3, max_size=3)


def _room():
    return make_room([[0.0, 0.0, 1.0], [2.5, 1.0, 0.5]], [[1.0, 0.5, 1.0], [0.3, 0.3, 0.5]],
                     clearance=0.2, h_max=3.0)


@settings(max_examples=50, deadline=None)
@given(point, st.floats(1e-4, 0.3))
def test_smoothed_prism_margin_is_a_lower_bound_that_converges(p, s):
    room = _room()
    pts = jnp.asarray([p])
    exact = nlp.prism_margin(pts, room)
    smooth = nlp.smooth_prism_margin(pts, room, s)
    assert np.all(np.asarray(smooth) <= np.asarray(exact) + 1e-12)
    assert np.all(np.asarray(exact - smooth) <= s * (1.0 + np.log(3.0)) + 1e-12)
    tight = nlp.smooth_prism_margin(pts, room, 1e-9)
    np.testing.assert_allclose(tight, exact, atol=1e-7)


@settings(max_examples=50, deadline=None)
@given(point)
def test_prism_margin_sign_matches_paper_ratio(p):
    room = _room()
    pts = jnp.asarray([p])
    margin = np.asarray(nlp.prism_margin(pts, room))
    ratio = np.asarray(nlp.prism_ratio(pts, room))
    np.testing.assert_array_equal(margin >= 0, ratio >= 1)


@settings(max_examples=60, deadline=None)
@given(point, point)
def test_segment_prism_margin_is_an_exact_separation_test(pa, pb):
    room = _room()
    pa, pb = jnp.asarray(pa), jnp.asarray(pb)
    margin = np.asarray(nlp.segment_prism_margin(pa, pb, room))
    inflated = room.halves + room.clearance
    for j in range(2):
        sd = float(segment_box_signed_distance(pa, pb, room.centers[j], inflated[j]))
        if sd > 1e-9:
            assert margin[j] > -1e-9
        if sd < -1e-9:
            assert margin[j] < 1e-9
        # The separation gap never exceeds the true distance.
        assert margin[j] <= max(sd, 0.0) + 1e-9


def test_segment_obstacle_margin_matches_closest_approach():
    obstacles = make_obstacles([np.array([[5.0, -1.0], [0.5, 0.0], [1.0, 0.0]])], [1.0])
    pa, pb = jnp.array([0.0, 0.0, 1.0]), jnp.array([8.0, 0.0, 1.0])
    margin = float(nlp.segment_obstacle_margin(pa, pb, 0.0, 4.0, obstacles)[0])
    t = np.linspace(0.0, 4.0, 40001)
    uav = np.asarray(pa) + (t / 4.0)[:, None] * np.asarray(pb - pa)
    obs = np.stack([5.0 - t, 0.5 + 0 * t, 1.0 + 0 * t], axis=1)
    brute = np.min(np.linalg.norm(uav - obs, axis=1)) - 1.0
    assert abs(margin - brute) < 1e-6


def test_constraints_signs_on_the_straight_line():
    for scenario in paper_scenarios():
        problem, config = scenario.problem(), scenario.config(25)
        cons = nlp.constraints(nlp.initial_guess(problem, config), problem, config)
        # The straight line passes within d_safety of the obstacle: violated somewhere.
        assert float(jnp.min(cons.obstacle)) < 0
        assert float(jnp.min(cons.speed)) >= -1e-9


def test_functions_under_jit_and_vmap():
    scenario = paper_scenarios()[4]
    problem, config = scenario.problem(), scenario.config(20)
    x = nlp.initial_guess(problem, config)
    xs = jnp.stack([x, x.at[3].add(0.2), x.at[-1].add(1.0)])
    for fn in (nlp.objective, lambda x, p, c: nlp.constraints(x, p, c).obstacle):
        plain = [fn(xi, problem, config) for xi in xs]
        jitted = jax.jit(fn, static_argnums=2)
        batched = jax.vmap(fn, in_axes=(0, None, None))(xs, problem, config)
        for i, xi in enumerate(xs):
            np.testing.assert_allclose(jitted(xi, problem, config), plain[i], rtol=1e-12)
            np.testing.assert_allclose(batched[i], plain[i], rtol=1e-12)


def test_horizontal_only_ignores_z_and_low_prisms():
    room = make_room([[5.0, 0.0, 0.3], [5.0, 3.0, 1.5]], [[1.0, 1.0, 0.3], [1.0, 1.0, 1.5]],
                     clearance=0.1, h_max=2.5)
    leg = make_leg([0.0, 0.0, 1.2], [10.0, 0.0, 1.2], 6.0)
    problem = make_problem(room, leg, v_max=2.0, a_max=1.0)
    config = Config(nstep=11, horizontal_only=True)
    x = nlp.initial_guess(problem, config)
    pos, _ = nlp.unpack(x.at[2].set(50.0), problem, config)
    assert float(pos[1, 2]) == 1.2
    ratio = np.asarray(nlp.prism_ratio(pos[1:-1], room, horizontal_only=True))
    # The low bench (top 0.7 m with clearance) does not count at 1.2 m; the tall column does.
    assert np.all(np.isinf(ratio[:, 0]))
    assert np.all(np.isfinite(ratio[:, 1]))
    margin = np.asarray(nlp.prism_margin(pos[1:-1], room, horizontal_only=True))
    assert np.all(margin[:, 0] == nlp.INACTIVE)
