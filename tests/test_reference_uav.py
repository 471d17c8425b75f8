"""The CasADi/IPOPT reference (jaxavoid.reference) with other UAVs' plans (``problem.paths``):
its uav rows against jaxavoid.nlp, and IPOPT on a head-on encounter in a corridor."""

from __future__ import annotations

import importlib.util

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxavoid
from jaxavoid import nlp, reference
from jaxavoid.nlp import model, seeds
from jaxavoid.problem import (
    Config,
    make_leg,
    make_obstacles,
    make_paths,
    make_problem,
    make_room,
)

needs_casadi = pytest.mark.skipif(
    importlib.util.find_spec("casadi") is None, reason="casadi (jaxavoid[reference]) missing"
)

VALUE_TOL = 1e-9  # same formulas in both codes: values agree to rounding


# ------------------------------------------------------------------------------------------
# (a) the uav rows are jaxavoid.nlp's, value for value, at random decision vectors
# ------------------------------------------------------------------------------------------


def _fleet_problem():
    """Two real paths and a padding slot: a 50-node head-on plan over the leg's 10 s, and a
    3-node crossing plan from 2 s to 7 s (held before and after), plus a wall and an
    obstacle, boundary velocities fixed."""
    room = make_room([[5.0, 2.0, 1.5], [5.0, -2.0, 1.5]], [[6.0, 0.5, 1.5], [6.0, 0.5, 1.5]],
                     h_max=3.0)
    leg = make_leg([0.0, 0.0, 1.5], [10.0, 0.0, 1.0], 10.0, v_start=[0.0, 0.0, 0.0],
                   v_end=[0.3, 0.0, 0.0])
    t = np.linspace(0.0, 10.0, 50)
    head_on = np.array([10.0, 0.2, 1.4]) + (t / 10.0)[:, None] * np.array([-10.0, -0.4, 0.2])
    crossing = np.array([[4.0, -1.2, 1.0], [5.0, 0.3, 1.8], [6.5, 1.2, 1.2]])
    paths = make_paths([(t + 3.0, head_on), (np.array([5.0, 7.5, 10.0]), crossing)],
                       [1.0, 0.6], start_time=3.0, pad_to=3)
    obstacles = make_obstacles([np.array([[7.0, -0.2, 0.0], [0.5, 0.0, 0.0], [1.2, 0.0, 0.0]])],
                               [0.4])
    return make_problem(room, leg, v_max=2.0, a_max=2.0, a=1.0, b=1.0, obstacles=obstacles,
                        paths=paths)


def _random_points(problem, config, rng, count):
    """Decision vectors (nlp layout) near the straight line and spread over the corridor, with
    tf from 0.4 to 2 times tf_sched (so a step holds none, one or several path nodes)."""
    n = config.nstep
    start, end = np.asarray(problem.leg.start), np.asarray(problem.leg.end)
    line = start + np.linspace(0.0, 1.0, n)[:, None] * (end - start)
    out = []
    for i in range(count):
        scale = (0.05, 0.6, 1.5)[i % 3]
        pts = line + rng.normal(scale=scale, size=line.shape)
        tf = float(problem.leg.tf_sched) * rng.uniform(0.4, 2.0)
        out.append(np.concatenate([pts[1:-1].reshape(-1), [tf]]))
    return out


_segment_uav = jax.jit(jax.vmap(model.segment_path_margin, in_axes=(0, 0, 0, 0, None)))


def _jax_uav_rows(problem, config, x):
    """jaxavoid.nlp's uav margins at ``x``: per segment (between nodes) or per interior point."""
    if not config.between_nodes:
        return np.asarray(nlp.constraints(jnp.asarray(x), problem, config).uav)
    positions, tf = nlp.unpack(jnp.asarray(x), problem, config)
    t = nlp.times(tf, config.nstep)
    return np.asarray(_segment_uav(positions[:-1], positions[1:], t[:-1], t[1:],
                                   problem.paths))


@needs_casadi
@pytest.mark.parametrize("horizontal_only", [False, True], ids=["3d", "horizontal"])
@pytest.mark.parametrize("between", [True, False], ids=["segments", "nodes"])
def test_uav_rows_match_nlp_at_random_points(between, horizontal_only):
    problem = _fleet_problem()
    config = Config(nstep=20, horizontal_only=horizontal_only, between_nodes=between)
    ref, _ = reference.reference_for(problem, config)
    rows = config.nstep - 1 if between else config.nstep - 2
    assert ref.sizes["uav"] == rows * 3
    rng = np.random.default_rng(11 + 2 * between + horizontal_only)
    seen = set()
    for x in _random_points(problem, config, rng, 9):
        ours = ref.evaluate(problem, x)["uav"]
        theirs = _jax_uav_rows(problem, config, x)
        assert ours.shape == theirs.shape == (rows, 3)
        np.testing.assert_allclose(ours, theirs, atol=VALUE_TOL, rtol=0)
        np.testing.assert_array_equal(ours[:, 2], 1.0)  # the padding slot is inactive
        seen.update(np.unique(ours[:, :2] >= 0).tolist())
        cc = reference.check_against_nlp(problem, config, x, jacobians=between)
        assert "uav" in cc.comparable_groups
        assert cc.value_errors()["uav"] <= VALUE_TOL
        assert cc.mismatches() == dict.fromkeys(reference.GROUPS, 0)
        assert cc.objective_rel_error <= 1e-10
        if between:  # random points: off the clip kinks and the bow's ties
            assert cc.jacobian_errors()["uav"] <= VALUE_TOL
            assert np.any(cc.jacobian_reference["uav"] != 0.0)
    assert seen == {False, True}  # the samples hit both signs of the uav rows


@needs_casadi
def test_without_paths_nothing_changes():
    """A problem without paths: no uav rows, the parameter layout of P, K, D alone, and the
    inactive constant on both sides of the cross-check."""
    problem = _fleet_problem()._replace(paths=None)
    for between in (True, False):
        config = Config(nstep=12, between_nodes=between)
        ref, _ = reference.reference_for(problem, config)
        assert ref.sizes["uav"] == 0 and reference.path_shape(problem) == (0, 0)
        assert ref.params.size == reference.ParameterLayout(2, 1, 3).size
        x = np.asarray(nlp.initial_guess(problem, config))
        cc = reference.check_against_nlp(problem, config, x)
        rows = config.nstep - 1 if between else config.nstep - 2
        np.testing.assert_array_equal(cc.reference["uav"], np.ones((rows, 1)))
        np.testing.assert_array_equal(cc.nlp["uav"], np.full((rows, 1), nlp.INACTIVE))
        assert cc.mismatches() == dict.fromkeys(reference.GROUPS, 0)
    with pytest.raises(ValueError, match="paths"):
        ref.solve(_fleet_problem())


# ------------------------------------------------------------------------------------------
# (b) IPOPT on a head-on encounter in a corridor
# ------------------------------------------------------------------------------------------


def _head_on():
    """Own leg (0, 0, 1.5) -> (10, 0, 1.5) in 10 s from and to a hover, between two walls; the
    other UAV flies the same line the other way over 0..10 s (50 nodes), separation 1 m."""
    room = make_room([[5.0, 2.0, 1.5], [5.0, -2.0, 1.5]], [[6.0, 0.5, 1.5], [6.0, 0.5, 1.5]],
                     h_max=3.0)
    leg = make_leg([0.0, 0.0, 1.5], [10.0, 0.0, 1.5], 10.0, v_start=[0.0, 0.0, 0.0],
                   v_end=[0.0, 0.0, 0.0])
    t = np.linspace(0.0, 10.0, 50)
    nodes = np.array([10.0, 0.0, 1.5]) + (t / 10.0)[:, None] * np.array([-10.0, 0.0, 0.0])
    paths = make_paths([(t, nodes)], 1.0)
    return make_problem(room, leg, v_max=2.0, a_max=2.0, b=1.0, paths=paths)


def _check_passes(problem, positions, tf):
    rep = jaxavoid.verify(problem, jnp.asarray(positions), jnp.asarray(tf))
    assert float(rep.uav_intrusion) <= 1e-6, float(rep.uav_intrusion)
    assert bool(rep.passed), rep
    return rep


@needs_casadi
@pytest.mark.parametrize("horizontal_only", [False, True], ids=["3d", "horizontal"])
def test_head_on_ipopt_passes_verify(horizontal_only):
    problem = _head_on()
    config = Config(nstep=40, horizontal_only=horizontal_only)
    sol = reference.solve_ipopt(problem, config)
    assert sol.success, (sol.status, sol.iterations)
    _check_passes(problem, sol.positions, sol.tf)
    cc = reference.check_against_nlp(problem, config, sol.x)
    assert np.min(cc.nlp["uav"]) >= -1e-6
    assert cc.value_errors()["uav"] <= VALUE_TOL
    np.testing.assert_allclose(cc.objective_nlp, sol.objective, rtol=1e-9, atol=1e-12)
    if horizontal_only:  # a lateral detour: the plan leaves the line towards a wall and back
        assert np.max(np.abs(sol.positions[:, 1])) > 0.5
        np.testing.assert_allclose(sol.positions[:, 2], 1.5)


@needs_casadi
@pytest.mark.slow
def test_head_on_horizontal_matches_jax_solver():
    """Horizontal-only: both solvers detour sideways (left or right, mirror images of one
    another), at the same cost."""
    problem = _head_on()
    config = Config(nstep=40, horizontal_only=True)
    sol = reference.solve_ipopt(problem, config)
    ours = jaxavoid.solve(problem, config)
    assert sol.success and int(ours.status) == 0, (sol.status, int(ours.status))
    _check_passes(problem, ours.positions, ours.tf)
    np.testing.assert_allclose(sol.objective, float(ours.objective), rtol=1e-5)
    lateral = np.abs(np.asarray(ours.positions)[:, 1])
    np.testing.assert_allclose(np.abs(sol.positions[:, 1]), lateral, atol=1e-3)


@needs_casadi
@pytest.mark.slow
def test_head_on_3d_ipopt_no_worse_than_jax_solver():
    """3D: Eq. (5) has no vertical term, so flying over or under the other UAV costs nothing
    and IPOPT finds such a plan (objective ~0). jaxavoid.solve converges (status 0) to the
    sideways detour in the plane z = 1.5: with every datum at z = 1.5 the z gradient is exactly
    0 there, a first-order point but not a minimum (IPOPT started from it descends further).
    So the reference is compared as a bound: no worse than the JAX solver, from either start."""
    problem = _head_on()
    config = Config(nstep=40)
    ours = jaxavoid.solve(problem, config)
    assert int(ours.status) == 0, int(ours.status)
    _check_passes(problem, ours.positions, ours.tf)
    cold = reference.solve_ipopt(problem, config)
    warm = reference.solve_ipopt(problem, config, init=np.asarray(ours.x))
    cc = reference.check_against_nlp(problem, config, np.asarray(ours.x))
    np.testing.assert_allclose(cc.objective_reference, float(ours.objective), rtol=1e-10)
    assert np.min(cc.reference["uav"]) >= -1e-6  # the JAX answer is feasible for IPOPT's rows
    for sol in (cold, warm):
        assert sol.success, (sol.status, sol.iterations)
        _check_passes(problem, sol.positions, sol.tf)
        assert sol.objective <= float(ours.objective) + 1e-6


@needs_casadi
def test_ipopt_keeps_the_hover_at_the_end_clear_of_a_uav_passing_later():
    """The other UAV crosses our end point at t = 12 s, after the scheduled arrival at 10 s:
    hovering there from tf on would meet it, so the plan must arrive after it has left the
    separation (t = 13 s). From the slowed-down seed (from the straight line both solvers stall
    with the crossing UAV in the way) IPOPT arrives after it. jaxavoid's solver stalls here
    near the solution (issue 16's note): it must then not claim success, and a converged plan
    must arrive after the crossing too."""
    room = make_room(np.zeros((0, 3)), np.zeros((0, 3)), h_max=3.0)
    leg = make_leg([0.0, 0.0, 1.5], [10.0, 0.0, 1.5], 10.0, v_start=[0, 0, 0], v_end=[0, 0, 0])
    paths = make_paths([([7.0, 17.0], [[10.0, -5.0, 1.5], [10.0, 5.0, 1.5]])], [1.0])
    problem = make_problem(room, leg, v_max=2.0, a_max=2.0, b=1.0, paths=paths)
    config = Config(nstep=30)
    assert float(nlp.end_clear_time(leg.end, paths)[0]) == pytest.approx(13.0)
    start = seeds.seed(problem, config, "slow", slow=1.4)
    sol = reference.solve_ipopt(problem, config, init=start)
    assert sol.success and float(sol.tf) >= 13.0 - 1e-6
    assert bool(jaxavoid.verify(problem, sol.positions, sol.tf).passed)
    ours = jaxavoid.solve(problem, config, init=start, throw=False)
    converged = int(ours.status) == 0
    assert not converged or (float(ours.tf) >= 13.0 - 1e-6 and bool(ours.report.passed))
    assert converged or float(ours.report.uav_intrusion) > 0 or float(ours.tf) < 13.0
