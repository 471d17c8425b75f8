"""``jaxavoid.fit_weights``: the deviation weight recovered from demonstrated paths."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxavoid as ja
from jaxavoid.derivatives import resample_path

NSTEP = 25
CASES = ("hall_perpendicular", "hall_oblique")  # same hall: their problems stack


def _stack(problems):
    return jax.tree_util.tree_map(lambda *v: jnp.stack(v), *problems)


def test_resample_path_interpolates_in_time():
    times = np.array([0.0, 1.0, 3.0])
    points = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 2.0, 1.0]])
    out = resample_path(points, times, 4)
    np.testing.assert_allclose(out[:, 0], [0.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(out[:, 1], [0.0, 0.0, 1.0, 2.0])
    with pytest.raises(ja.InvalidProblemError, match="times"):
        resample_path(points, times[::-1], 4)


def test_paths_of_the_wrong_shape_are_a_typed_error():
    scenario = ja.load_scenario(CASES[0])
    problems = _stack([scenario.problem(a=1.0, b=1.0)] * 2)
    with pytest.raises(ja.InvalidProblemError, match="paths"):
        ja.fit_weights(problems, np.zeros((2, NSTEP - 1, 3)), scenario.config(NSTEP))


@pytest.mark.slow
def test_fit_recovers_the_weight_that_made_the_demonstrations():
    scenarios = [ja.load_scenario(name) for name in CASES]
    config = scenarios[0].config(NSTEP)
    demos = _stack([s.problem(a=1.0, b=4.0) for s in scenarios])
    paths = jax.vmap(lambda p: ja.solve(p, config).positions)(demos)
    start = _stack([s.problem(a=1.0, b=1.0) for s in scenarios])
    fit = ja.fit_weights(start, paths, config, steps=40, learning_rate=0.1)
    assert fit.skipped == 0
    assert abs(fit.b - 4.0) <= 0.05 * 4.0, fit.b
    assert fit.loss[-1] <= 1e-2 * fit.loss[0], fit.loss
    assert fit.margin == 0.0 and fit.positions.shape == (2, NSTEP, 3)
