"""The NLP's optional smoothness term (``Config.smoothness``): off by default, in the objective,
its Hessian in the band, the same in the IPOPT reference, and in the mission's records."""

from __future__ import annotations

import importlib.util

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxavoid.errors import InvalidProblemError
from jaxavoid.mission import MissionOptions, run_mission
from jaxavoid.nlp import model, stencil
from jaxavoid.problem import Config
from jaxavoid.solver import Status, banded, reference, solve
from jaxavoid.world.scenario import load_scenario

needs_casadi = pytest.mark.skipif(
    importlib.util.find_spec("casadi") is None, reason="casadi (jaxavoid[reference]) missing")


def _bending(positions) -> float:
    p = np.asarray(positions)
    d = p[2:] - 2.0 * p[1:-1] + p[:-2]
    return float(np.sum(d * d))


@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf"), "soft", True])
def test_config_rejects_a_bad_smoothness(value):
    with pytest.raises(InvalidProblemError, match="config.smoothness"):
        Config(nstep=20, smoothness=value)


def test_smoothness_hessian_band_is_the_terms_hessian():
    scenario = load_scenario("mti_curved")  # 3D: every axis free
    problem = scenario.problem()
    plain, smooth = scenario.config(12), scenario.config(12, smoothness=3.0)
    x = model.initial_guess(problem, plain) + 0.01 * jnp.sin(jnp.arange(3 * 10 + 1.0))
    hessian = jax.hessian(lambda v: model.objective(v, problem, smooth)
                          - model.objective(v, problem, plain))(x)
    zero = stencil.Band(jnp.zeros((10, 3, 3)), jnp.zeros((10, 3, 3)), jnp.zeros((10, 3, 3)),
                        jnp.zeros((10, 3)), jnp.zeros(()))
    band = stencil.smoothness_hessian_band(zero, x, smooth)
    np.testing.assert_allclose(banded.dense(*band), hessian, atol=1e-12)


def test_the_term_is_off_by_default_and_in_the_objective_when_on():
    scenario = load_scenario("hall_perpendicular")
    problem = scenario.problem(a=1.0, b=1.0)
    plain = solve(problem, scenario.config(25))
    smooth_config = scenario.config(25, smoothness=20.0)
    smooth = solve(problem, smooth_config)
    assert int(plain.status) == int(smooth.status) == int(Status.CONVERGED)
    pos = jnp.asarray(smooth.positions)
    expected = (model.cost(pos, smooth.tf, problem)
                + model.smoothness_cost(pos, smooth_config.smoothness))
    np.testing.assert_allclose(float(smooth.objective), float(expected), rtol=1e-9)
    np.testing.assert_allclose(float(plain.objective),
                               float(model.cost(jnp.asarray(plain.positions), plain.tf,
                                                problem)), rtol=1e-9)
    assert _bending(smooth.positions) < 0.95 * _bending(plain.positions)


@needs_casadi
def test_ipopt_reference_has_the_same_term():
    scenario = load_scenario("hall_perpendicular")
    problem = scenario.problem(a=1.0, b=1.0)
    config = scenario.config(25, smoothness=20.0)
    ours = solve(problem, config)
    ipopt = reference.solve_ipopt(problem, config)
    assert ipopt.success
    assert float(ours.objective) == pytest.approx(float(ipopt.objective), rel=1e-3)


def test_mission_reports_the_term():
    result = run_mission(load_scenario("hall_perpendicular"),
                         MissionOptions(nstep=40, smoothness=5.0))
    assert result.completed and result.safe
    record = result.solves[0]
    chosen = [a for a in record["attempts"] if a["start"] == record["chosen_start"]][0]
    assert 0.0 < chosen["smoothness_term"] < chosen["objective"]
    assert result.report()["options"]["smoothness"] == 5.0
