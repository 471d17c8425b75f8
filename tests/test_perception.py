"""Perception: sensor model, track fit (order rule, coverage, outliers), safety, conflicts.

Monte Carlo checks run 1,000 seeded noise draws per case in one vmapped call. Motions follow the
paper: static, 1 m/s constant velocity, constant acceleration (0.3 m/s^2 in y, 0.5 m/s in x);
sigma = 0.05 m, 10 Hz over 2 s (21 samples ending at t = 0).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from jaxavoid import nlp
from jaxavoid.errors import PerceptionError
from jaxavoid.perception import (
    conflict as co,
    motion as mo,
    pipeline as pe,
    safety as sa,
    sensor as se,
    tracking as tr,
)
from jaxavoid.problem import make_leg, make_obstacles
from jaxavoid.world.scenario import paper_scenarios

SIGMA = 0.05
DRAWS = 1000
TRUTH = {  # monomial coefficients (3, 3) in maneuver time and the true order per axis
    "static": (np.array([[10.0, 0, 0], [6.0, 0, 0], [1.2, 0, 0]]), (0, 0, 0)),
    "cv": (np.array([[10.5, 0, 0], [2.25, 1.0, 0], [1.2, 0, 0]]), (0, 1, 0)),
    "ca": (np.array([[18.25, -0.5, 0], [13.0, 0.0, 0.15], [1.5, 0, 0]]), (1, 2, 0)),
}
CASES = [(name, outliers) for outliers in (0.0, 0.05) for name in TRUTH]


def _monte_carlo(rate_hz, cases, rules, robust=True):
    """Orders/fits of ``DRAWS`` draws per (motion, outlier rate) case and rule, in one call."""
    times = se.sample_times(rate_hz, 2.0)
    motions = mo.stack_motions([mo.polynomial(TRUTH[name][0]) for name, _ in cases])
    sensors = jax.tree_util.tree_map(
        lambda *x: jnp.stack(x),
        *[se.make_sensor(SIGMA, outlier_prob=p, outlier_magnitude=1.0) for _, p in cases],
    )
    keys = jax.random.split(jax.random.PRNGKey(2024), DRAWS)

    @jax.jit
    def run(motions, sensors, keys):
        def one(motion, sensor, key):
            s = se.sense(key, motion, times, sensor, jnp.zeros(3))
            return tuple(tr.fit_track(s.times, s.positions, s.valid, SIGMA, rule=r, robust=robust)
                         for r in rules)

        per_case = jax.vmap(one, in_axes=(None, None, 0))
        return jax.vmap(per_case, in_axes=(0, 0, None))(motions, sensors, keys)

    out = run(motions, sensors, keys)
    return {rule: fits for rule, fits in zip(rules, out)}


@pytest.fixture(scope="module")
def mc10():
    return _monte_carlo(10.0, CASES, ("lrt",))["lrt"]


def _case(fits, i):
    return jax.tree_util.tree_map(lambda x: np.asarray(x[i]), fits)


@pytest.mark.parametrize("i", range(3))
def test_default_rule_picks_true_order(mc10, i):
    name, _ = CASES[i]
    fit = _case(mc10, i)
    true_order = TRUTH[name][1]
    overall = fit.order.max(axis=1)
    assert np.mean(overall == max(true_order)) >= 0.95
    assert np.mean(np.all(fit.order == np.array(true_order), axis=1)) >= 0.93
    assert fit.ok.all() and (fit.n_used == 21).mean() > 0.99  # ~0.2 % lose one clean sample


@pytest.mark.parametrize("i", range(3))
def test_coefficients_within_three_standard_errors(mc10, i):
    name, _ = CASES[i]
    fit = _case(mc10, i)
    coeffs, true_order = TRUTH[name]
    right = np.all(fit.order == np.array(true_order), axis=1)
    inside = []
    for axis, order in enumerate(true_order):
        for k in range(order + 1):
            se_k = np.sqrt(fit.cov[right, axis, k, k])
            err = np.abs(fit.coeffs[right, axis, k] - coeffs[axis, k])
            inside.append(err <= 3.0 * se_k)
            assert np.all(fit.coeffs[right, axis, order + 1:] == 0.0)
    rate = np.mean(np.concatenate(inside))
    assert 0.99 <= rate <= 1.0  # nominal 0.9973


@pytest.mark.parametrize("i", range(3))
def test_outliers_do_not_change_the_order(mc10, i):
    clean, dirty = _case(mc10, i), _case(mc10, i + 3)
    name = CASES[i][0]
    assert np.mean(np.all(clean.order == dirty.order, axis=1)) >= 0.95
    assert np.mean(dirty.order.max(axis=1) == max(TRUTH[name][1])) >= 0.93
    # about 5 % of 21 samples rejected (outliers of 1 m = 20 sigma are all found)
    assert 0.03 <= 1.0 - dirty.n_used.mean() / 21 <= 0.07
    assert clean.n_used.mean() > 20.98


def test_paper_rule_overfits_at_high_rate():
    """At 100 Hz (201 samples) the 3-sigma rule fires by chance in 1 - 0.9973^201 = 42 % of
    windows per order test; the default test's false-raise rate does not grow with n."""
    global DRAWS
    saved, DRAWS = DRAWS, 300
    try:
        out = _monte_carlo(100.0, [("static", 0.0), ("cv", 0.0)], ("lrt", "paper", "sidak"),
                           robust=False)
    finally:
        DRAWS = saved
    for i, true in enumerate((0, 1)):
        over = {r: np.mean(np.asarray(f.order).max(axis=-1)[i] > true) for r, f in out.items()}
        assert over["paper"] > 0.3
        assert over["lrt"] < 0.06 and over["sidak"] < 0.06  # ~3 %: 1 % per axis
        assert over["paper"] > 5 * over["lrt"]


# ----------------------------------------------------------------------------- sensor

KEYS = 200
# One compiled sensor program for every batch of KEYS draws below (sensors are dynamic).
_sense_many = jax.jit(jax.vmap(se.sense, in_axes=(0, None, None, None, None)))


def _draws(seed, motion, sensor, rate=10.0):
    keys = jax.random.split(jax.random.PRNGKey(seed), KEYS)
    return _sense_many(keys, motion, se.sample_times(rate, 2.0), sensor, jnp.zeros(3))



def test_sensor_shapes_window_dropouts_range():
    m = mo.constant_velocity([10.0, 2.25, 1.2], [0.0, 1.0, 0.0])
    t = se.sample_times(10.0, 2.0)
    assert t.shape == (21,) and float(t[0]) == pytest.approx(-2.0) and float(t[-1]) == 0.0
    t2 = se.sample_times(10.0, 1.0, end_time=3.0)
    assert t2.shape == (11,) and float(t2[-1]) == pytest.approx(3.0)
    s = se.simulate(jax.random.PRNGKey(0), m)
    assert s.times.shape == (21,) and s.positions.shape == (21, 3) and s.valid.dtype == bool
    assert s.valid.all()
    true = np.stack([np.full(21, 10.0), 2.25 + np.asarray(t), np.full(21, 1.2)], axis=1)
    resid = np.asarray(s.positions) - true
    assert 0.03 < resid.std() < 0.07
    # dropouts: about 30 % missing over 4,200 samples, NaN positions where missing
    batch = _draws(1, m, se.make_sensor(SIGMA, dropout_prob=0.3))
    assert 0.27 < 1.0 - float(batch.valid.mean()) < 0.33
    assert np.all(np.isnan(np.asarray(batch.positions)[~np.asarray(batch.valid)]))
    # range: the person walks from y = 0.25 to 2.25; a UAV at y = 4 with 2.5 m range sees the end
    near = se.simulate(jax.random.PRNGKey(2), m, sensor=se.make_sensor(SIGMA, range_m=2.5),
                       uav_position=[10.0, 4.0, 1.2])
    true_y = 2.25 + np.asarray(t)
    np.testing.assert_array_equal(np.asarray(near.valid), 4.0 - true_y <= 2.5)


def test_sensor_outliers_keep_gaussian_noise():
    m = mo.static([1.0, 2.0, 3.0])
    clean = _draws(3, m, se.make_sensor(SIGMA))
    dirty = _draws(3, m, se.make_sensor(SIGMA, outlier_prob=0.1, outlier_magnitude=2.0))
    jump = np.linalg.norm(np.asarray(dirty.positions - clean.positions), axis=-1)
    moved = jump > 1e-9
    assert 0.07 < moved.mean() < 0.13
    np.testing.assert_allclose(jump[moved], 2.0, rtol=1e-9)


def test_bad_sensor_settings():
    with pytest.raises(PerceptionError, match="sensor.sigma") as e:
        se.make_sensor(0.0)
    assert e.value.field == "sensor.sigma" and e.value.value == 0.0
    with pytest.raises(PerceptionError, match="sensor.sigma"):
        se.make_sensor(-0.1)
    with pytest.raises(PerceptionError, match="sensor.dropout_prob"):
        se.make_sensor(0.05, dropout_prob=1.0)
    with pytest.raises(PerceptionError, match=r"sensing.window_s = 0.0: .*empty window"):
        se.sample_times(10.0, 0.0)
    with pytest.raises(PerceptionError, match="sensing.rate_hz"):
        se.sample_times(-1.0, 2.0)


# ----------------------------------------------------------------------------- fit


def _samples(motion, key=0, rate=10.0, window=2.0, end=0.0, **sensor):
    sensor = se.make_sensor(SIGMA, **sensor)
    return se.simulate(jax.random.PRNGKey(key), motion, rate_hz=rate, window_s=window,
                       end_time=end, sensor=sensor)


CA = mo.polynomial(TRUTH["ca"][0])


@pytest.fixture(scope="module")
def ca_batch():
    """Three 21-sample windows of the accelerating obstacle with 10 % outliers."""
    draws = _draws(5, CA, se.make_sensor(SIGMA, outlier_prob=0.1))
    return jax.tree_util.tree_map(lambda x: x[:3], draws)


@pytest.fixture(scope="module")
def ca_fits(ca_batch):
    return tr.fit_samples(ca_batch, SIGMA)


def test_fit_same_under_plain_jit_and_vmap(ca_batch, ca_fits):
    s = jax.tree_util.tree_map(lambda x: x[1], ca_batch)
    plain = tr.fit_track(s.times, s.positions, s.valid, SIGMA)  # op by op, no jit
    jitted = jax.jit(lambda t, p, v: tr.fit_track(t, p, v, SIGMA))(s.times, s.positions, s.valid)
    vmapped = jax.tree_util.tree_map(lambda x: x[1], ca_fits)
    for a, b, c in zip(plain, jitted, vmapped):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-9, atol=1e-12)


def test_float32_fit_matches_float64(ca_batch, ca_fits):
    f32 = tr.fit_samples(jax.tree_util.tree_map(
        lambda x: x.astype(jnp.float32) if x.dtype == jnp.float64 else x, ca_batch), SIGMA)
    assert f32.coeffs.dtype == jnp.float32 and f32.cov.dtype == jnp.float32
    np.testing.assert_array_equal(f32.order, ca_fits.order)
    np.testing.assert_array_equal(f32.inliers, ca_fits.inliers)
    np.testing.assert_allclose(f32.coeffs, ca_fits.coeffs, atol=2e-4)
    np.testing.assert_allclose(f32.cov, ca_fits.cov, rtol=1e-3, atol=1e-9)


def test_nan_samples_are_masked(ca_batch):
    s = jax.tree_util.tree_map(lambda x: np.asarray(x[0]).copy(), ca_batch)
    pos, valid = s.positions.copy(), s.valid.copy()
    pos[[2, 9, 15], 1] = np.nan
    valid[[2, 9, 15]] = False
    batch = se.Samples(np.stack([s.times] * 3), np.stack([pos, s.positions, s.positions]),
                       np.stack([s.valid, valid, s.valid]))
    fits = tr.fit_samples(batch, SIGMA)  # batch of 3: same compiled program as ca_fits
    with_nan, masked = _case(fits, 0), _case(fits, 1)
    assert np.all(np.isfinite(with_nan.coeffs)) and np.all(np.isfinite(with_nan.cov))
    assert with_nan.n_used == masked.n_used <= 18
    np.testing.assert_allclose(with_nan.coeffs, masked.coeffs, rtol=1e-12)
    assert not with_nan.inliers[[2, 9, 15]].any()


def test_bad_fit_input():
    s = _samples(CA, key=8)
    few = se.Samples(s.times, s.positions, jnp.arange(21) < 3)
    with pytest.raises(PerceptionError, match=r"samples.valid = 3: too few usable samples") as e:
        tr.fit_samples(few, SIGMA)
    assert e.value.field == "samples.valid" and e.value.value == 3
    with pytest.raises(PerceptionError, match=r"sigma = 0.0"):
        tr.fit_samples(s, 0.0)
    with pytest.raises(PerceptionError, match=r"sigma = -0.05"):
        tr.fit_samples(s, -0.05)
    all_nan = se.Samples(s.times, jnp.full((21, 3), jnp.nan), s.valid)
    with pytest.raises(PerceptionError, match="too few usable samples"):
        tr.fit_samples(all_nan, SIGMA)
    empty = se.Samples(jnp.zeros((0,)), jnp.zeros((0, 3)), jnp.zeros((0,), bool))
    with pytest.raises(PerceptionError, match=r"samples.times = \(0,\): empty window"):
        tr.fit_samples(empty, SIGMA)
    batch = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), s, few)
    with pytest.raises(PerceptionError, match=r"samples.valid\[batch \(1,\)\]"):
        tr.fit_samples(batch, SIGMA)
    with pytest.raises(PerceptionError, match="fit.rule"):
        tr.fit_samples(s, SIGMA, rule="aic")


def test_order_limited_by_sample_count(ca_batch):
    """Six samples support order 2 (6 >= 3 + min_dof); four support only order 0."""
    s = jax.tree_util.tree_map(lambda x: x[:1], _draws(9, CA, se.make_sensor(SIGMA)))
    keep6 = np.isin(np.arange(21), [0, 5, 10, 15, 18, 20])
    keep4 = np.isin(np.arange(21), [0, 7, 14, 20])
    batch = se.Samples(np.repeat(s.times, 3, 0), np.repeat(s.positions, 3, 0),
                       np.stack([keep6, keep4, np.ones(21, bool)]))
    fits = tr.fit_samples(batch, SIGMA)
    assert np.asarray(fits.order[0]).max() <= 2
    np.testing.assert_array_equal(fits.order[1], [0, 0, 0])
    np.testing.assert_array_equal(fits.n_used, [6, 4, 21])


@settings(max_examples=25, deadline=None)
@given(
    coeffs=st.lists(st.floats(-2.0, 2.0), min_size=9, max_size=9),
    order=st.integers(0, 2),
    end=st.floats(-1.0, 3.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_prediction_within_its_uncertainty(coeffs, order, end, seed):
    """Any window end: the fit predicts ahead within 5 of its own standard deviations."""
    c = np.reshape(coeffs, (3, 3)).copy()
    c[:, order + 1:] = 0.0
    c[:, order] = np.where(np.abs(c[:, order]) < 0.5, 0.5, c[:, order]) if order else c[:, 0]
    t = se.sample_times(10.0, 2.0, end_time=end)
    y = np.polynomial.polynomial.polyval(np.asarray(t), c.T).T
    rng = np.random.default_rng(seed)
    noisy = y + SIGMA * rng.standard_normal(y.shape)
    s = se.Samples(np.stack([t] * 3), np.stack([noisy] * 3), np.ones((3, 21), bool))
    fit = _case(tr.fit_samples(s, SIGMA), 0)  # batch of 3: reuses the compiled program
    assert np.all(np.asarray(fit.order) >= order)
    ahead = jnp.linspace(end, end + 3.0, 7)
    mean, sd = tr.predict(fit, ahead)
    truth = np.polynomial.polynomial.polyval(np.asarray(ahead), c.T).T
    err = np.linalg.norm(np.asarray(mean) - truth, axis=-1)
    assert np.all(err <= 5.0 * np.asarray(sd) + 1e-9)


def test_ambiguity_covers_an_acceleration_the_window_does_not_show():
    """A walker speeding up at 0.2 m/s^2 (sigma 0.1 m, 2 s at 10 Hz) mostly passes the order
    test at order 1; 3 s ahead the truth is 0.9 m off the line. With ``ambiguity`` the
    predicted sigma covers it; without it (the default), most order-1 predictions miss by more
    than 3 sigma."""
    sigma, draws = 0.1, 400
    c = np.array([[0.0, 1.0, 0.1], [0.0, 0.0, 0.0], [1.2, 0.0, 0.0]])  # x = t + 0.1 t^2
    t = np.asarray(se.sample_times(10.0, 2.0))
    rng = np.random.default_rng(11)
    truth_window = np.polynomial.polynomial.polyval(t, c.T).T
    noisy = truth_window[None] + sigma * rng.standard_normal((draws,) + truth_window.shape)
    s = se.Samples(np.broadcast_to(t, (draws, t.size)), noisy, np.ones((draws, t.size), bool))
    ahead = np.array([3.0])
    truth = np.polynomial.polynomial.polyval(ahead, c.T).T
    z = {}
    for on in (True, False):
        fits = tr.fit_samples(s, sigma, ambiguity=on)
        mean, sd = jax.vmap(lambda f: tr.predict(f, ahead))(fits)
        z[on] = np.linalg.norm(np.asarray(mean) - truth, axis=-1)[:, 0] / np.asarray(sd)[:, 0]
        first_order = np.asarray(fits.order)[:, 0] == 1
    assert first_order.mean() > 0.5  # the window mostly does not show the acceleration
    assert np.mean(z[False][first_order] > 3.0) > 0.5
    assert np.mean(z[True][first_order] > 3.0) < 0.05
    # An axis at max_order has no next order: its covariance is unchanged.
    fits_on, fits_off = tr.fit_samples(s, sigma, ambiguity=True), tr.fit_samples(s, sigma)
    top = np.asarray(fits_on.order) == 2
    np.testing.assert_array_equal(np.asarray(fits_on.cov)[top], np.asarray(fits_off.cov)[top])
    np.testing.assert_array_equal(np.asarray(fits_on.coeffs), np.asarray(fits_off.coeffs))


# ----------------------------------------------------------------------------- safety


def test_safety_distance_formula_and_obstacles(ca_fits):
    assert sa.safety_distance(0.3, 1.0) == pytest.approx(1.0)  # the paper's 1 m for a person
    radius = jnp.array([0.3, 0.3, 0.3])
    mask = jnp.array([True, True, False])
    build = jax.jit(lambda f: sa.obstacles_from_tracks(f, radius, mask=mask, horizon=4.0,
                                                       inflation=2.0))
    obs = build(ca_fits)
    assert obs.coeffs.shape == (3, 3, 3) and obs.cov.shape == (3, 3, 3, 3)
    np.testing.assert_array_equal(obs.mask, [True, True, False])
    assert float(obs.coeffs[2, 0, 0]) == sa.FAR and float(obs.inflation[2]) == 0.0
    assert float(obs.inflation[0]) == 2.0
    first = jax.tree_util.tree_map(lambda x: x[0], ca_fits)
    speed = np.linalg.norm(np.asarray(tr.track_velocity(first, jnp.array([4.0]))))
    assert speed > 1.0  # 0.5 m/s in x, 1.2 m/s in y at t = 4 s
    assert float(obs.d_safety[0]) == pytest.approx(0.25 + 0.3 + 0.15 + 0.3 * speed, rel=1e-6)
    t = jnp.array([0.0, 2.0, 4.0])
    d = np.asarray(jax.jit(nlp.obstacle_safety)(obs, t))[:, 0]
    assert d[0] > float(obs.d_safety[0]) and np.all(np.diff(d) > 0)  # grows with the horizon
    prof = np.asarray(jax.jit(lambda f: sa.safety_profile(f, radius, t))(ca_fits))
    assert prof.shape == (3, 3)
    assert prof[2, 0] == pytest.approx(d[2], rel=1e-6)  # speed at t = 4 is the maximum
    assert prof[0, 0] < d[0]  # the per-step distance uses the smaller speed at t = 0


# ----------------------------------------------------------------------------- conflicts

_margins = jax.jit(co.leg_margins)


def test_paper_scenarios_conflict_true_and_perceived():
    key = jax.random.PRNGKey(11)
    for scenario in paper_scenarios():
        problem = scenario.problem()
        true = co.find_conflict(problem.leg, problem.obstacles)
        assert bool(true.conflict), scenario.name
        assert float(true.distance) < float(true.safety)
        assert 0.0 <= float(true.entry_time) <= float(true.time) <= scenario.tf_sched
        key, sub = jax.random.split(key)
        seen = pe.scenario_perception(sub, scenario)
        found = co.find_conflict(problem.leg, seen.obstacles)
        assert bool(found.conflict), scenario.name
        assert abs(float(found.time) - float(true.time)) < 0.5, scenario.name


def test_far_obstacle_and_dip_between_samples():
    leg = make_leg([5.0, 6.0, 1.2], [17.0, 6.0, 1.2], 6.0)
    far = make_obstacles([np.array([[30.0, 0], [30.0, 0], [1.2, 0]])], [1.0])
    none = co.find_conflict(leg, far)
    assert not bool(none.conflict) and np.isnan(float(none.entry_time))
    assert float(none.margin) > 10.0
    # A fast obstacle crossing the leg at t = 1.875 s, midway between two of 9 samples (0.75 s
    # apart): every sample is clear, the dip between them is not.
    tc = 1.875
    fast = make_obstacles([np.array([[5.0 + 2 * tc, 0], [6.0 - 10 * tc, 10.0], [1.2, 0]])], [1.0])
    t9 = np.linspace(0, 6, 9)
    assert np.all(np.asarray(_margins(leg, fast, jnp.asarray(t9))) > 0)
    hit = co.find_conflict(leg, fast, num_samples=9)
    assert bool(hit.conflict) and float(hit.time) == pytest.approx(tc, abs=1e-6)
    assert float(hit.distance) == pytest.approx(0.0, abs=1e-5)
    np.testing.assert_allclose(hit.uav_position, [5.0 + 2 * tc, 6.0, 1.2], atol=1e-5)
    np.testing.assert_allclose(hit.obstacle_position, hit.uav_position, atol=1e-5)
    assert int(hit.obstacle) == 0 and float(hit.entry_time) < tc


@settings(max_examples=20, deadline=None)
@given(p=st.lists(st.floats(-10, 30), min_size=2, max_size=2),
       v=st.lists(st.floats(-3, 3), min_size=2, max_size=2))
def test_closest_approach_matches_brute_force(p, v):
    leg = make_leg([5.0, 6.0, 1.2], [17.0, 6.0, 1.2], 6.0)
    obs = make_obstacles([np.array([[p[0], v[0]], [p[1], v[1]], [1.2, 0.0]])], [1.0])
    out = co.find_conflict(leg, obs)
    brute = np.asarray(_margins(leg, obs, jnp.linspace(0.0, 6.0, 60001)))[:, 0].min()
    assert float(out.margin) <= brute + 1e-9
    assert float(out.margin) == pytest.approx(brute, abs=1e-6)
    assert bool(out.conflict) == (brute < 0) or abs(brute) < 1e-6


def test_obstacle_out_of_range_is_a_clear_error():
    motions = mo.stack_motions([mo.static([11.0, 6.0, 1.2])])
    with pytest.raises(PerceptionError, match=r"samples.valid\[batch \(0,\)\] = 0: too few"):
        pe.perceive(jax.random.PRNGKey(0), motions, [0.3], uav_position=[30.0, 6.0, 1.2],
                    sensor=se.make_sensor(SIGMA, range_m=5.0))
    with pytest.raises(PerceptionError, match="radius"):
        pe.perceive(jax.random.PRNGKey(0), motions, [0.3, 0.3])


def test_bad_conflict_input():
    leg = make_leg([5.0, 6.0, 1.2], [17.0, 6.0, 1.2], 0.0)
    with pytest.raises(PerceptionError, match="leg.tf_sched"):
        co.find_conflict(leg, make_obstacles())


def test_a_lowest_order_gives_the_few_samples_after_a_turn_a_velocity():
    """Four samples of a walker at 1 m/s (sigma 0.05 m): the order test cannot take order 1
    (it needs 1 + 1 + min_dof = 5), so the default fit predicts the walker standing still.
    With ``min_order=1`` (under ``jit`` and ``vmap``) the velocity is fitted, within three of
    its standard errors over many draws, and the prediction 1 s ahead holds within five of
    its own standard deviations. A floor above what the samples allow (one spare degree of
    freedom) is lowered, and ``min_order=0`` changes nothing."""
    draws = 500
    t = np.array([-0.3, -0.2, -0.1, 0.0])
    c = np.array([[5.0, -1.0, 0.0], [2.0, 0.2, 0.0], [1.2, 0.0, 0.0]])
    truth = np.polynomial.polynomial.polyval(t, c.T).T
    rng = np.random.default_rng(5)
    noisy = truth[None] + SIGMA * rng.standard_normal((draws,) + truth.shape)
    valid = np.ones((draws, t.size), bool)

    @jax.jit
    def fits(positions, valid, floor):
        return jax.vmap(lambda p, v: tr.fit_track(jnp.asarray(t), p, v, SIGMA,
                                                  min_order=floor))(positions, valid)

    plain = fits(noisy, valid, jnp.zeros(3, jnp.int32))
    np.testing.assert_array_equal(np.asarray(plain.order), 0)
    default = jax.vmap(lambda p, v: tr.fit_track(jnp.asarray(t), p, v, SIGMA))(noisy, valid)
    np.testing.assert_array_equal(np.asarray(plain.coeffs), np.asarray(default.coeffs))
    floored = fits(noisy, valid, jnp.array([1, 1, 0], jnp.int32))
    np.testing.assert_array_equal(np.asarray(floored.order)[:, :2], 1)
    velocity = np.asarray(floored.coeffs)[:, :2, 1]
    sd = np.sqrt(np.asarray(floored.cov)[:, :2, 1, 1])
    assert np.mean(np.abs(velocity - c[:2, 1]) <= 3.0 * sd) > 0.98
    mean, spread = jax.vmap(lambda f: tr.predict(f, jnp.array([1.0])))(floored)
    ahead = np.polynomial.polynomial.polyval(np.array([1.0]), c.T).T[0]
    err = np.linalg.norm(np.asarray(mean)[:, 0] - ahead, axis=-1)
    assert np.all(err <= 5.0 * np.asarray(spread)[:, 0])
    two = np.isin(np.arange(t.size), [0, 3])[None].repeat(draws, 0)
    np.testing.assert_array_equal(np.asarray(fits(noisy, two, jnp.ones(3, jnp.int32)).order), 0)
