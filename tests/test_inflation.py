"""``jaxavoid.tune_inflation``: the smallest safety inflation k for a target violation
probability, from the derivatives of the Monte Carlo pipeline in k."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxavoid as ja
from jaxavoid import batch

NSTEP = 20
PERTURBATION = dict(speed_sd=0.1, delay_sd=0.1)


@pytest.mark.parametrize("field, value", [("target", 0.0), ("target", 1.5), ("sigma", -0.1),
                                          ("draws", 0), ("k_max", float("inf"))])
def test_bad_settings_are_typed_errors(field, value):
    with pytest.raises(ja.InvalidProblemError, match=field):
        ja.tune_inflation("hall_perpendicular", **{field: value})


@pytest.mark.slow
def test_the_true_margin_is_differentiable_in_k():
    """Forward mode through sensing, track fit, solve and the continuous-time true distance
    agrees with central differences of re-runs."""
    settings = batch.MonteCarloSettings(nstep=NSTEP).with_fields(**PERTURBATION)
    context, config, _ = batch.monte_carlo_context(ja.load_scenario("hall_perpendicular"),
                                                   settings)
    options = ja.SolverOptions(tol=1e-10, acceptable_tol=3e-10)

    def margin(k, index):
        problem, aux = batch.draw(context, dict(index=index, sigma=jnp.asarray(0.1),
                                                inflation=k))
        sol = ja.solve(problem, config, options)
        dist = batch.true_distance(sol.positions, sol.tf, aux["truth"])
        return jnp.min(dist - aux["d_true"]), sol.status

    @jax.jit
    def value_and_slope(k, index):
        value, slope, status = jax.jvp(lambda kk: margin(kk, index), (k,), (jnp.ones_like(k),),
                                       has_aux=True)
        return value, slope, status

    step = 1e-4
    for index in (0, 1, 2):
        k = jnp.asarray(1.5)
        _, slope, status = value_and_slope(k, jnp.int32(index))
        assert int(status) == ja.Status.CONVERGED
        up, _, _ = value_and_slope(k + step, jnp.int32(index))
        down, _, _ = value_and_slope(k - step, jnp.int32(index))
        assert float(slope) == pytest.approx(float(up - down) / (2 * step), rel=1e-3, abs=1e-5)


@pytest.mark.slow
def test_tuning_meets_the_target_on_its_draws_and_is_checked():
    tuning = ja.tune_inflation("hall_perpendicular", 0.1, sigma=0.1, draws=48, check_draws=96,
                               nstep=NSTEP, **PERTURBATION)
    h = tuning.history
    assert tuning.reachable and 0.0 < tuning.k < 6.0
    assert np.all(h["dp_dk"][np.isfinite(h["dp_dk"])] <= 0.0)  # more inflation, fewer violations
    chosen = int(np.flatnonzero(h["k"] == tuning.k)[0])
    assert h["p_surrogate"][chosen] <= 0.1 * 1.02
    assert np.all(h["p_surrogate"][h["k"] < tuning.k] > 0.1)  # nothing smaller was good enough
    check = tuning.check
    assert check["draws"] == 96 and check["p_violation_lo"] <= check["p_violation"]
    assert tuning.meets_target == (check["p_violation"] <= 0.1)
    fig = ja.derivatives.inflation_plot(tuning)
    assert fig.axes[0].get_xlabel().startswith("inflation k")
