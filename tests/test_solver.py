"""The interior-point solver: analytic cases, the six paper cases, IPOPT, transformations."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxavoid import (
    Config,
    InvalidProblemError,
    SolveError,
    batch,
    make_leg,
    make_obstacles,
    make_problem,
    make_room,
    nlp,
    paper_scenarios,
)
from jaxavoid.nlp import seeds
from jaxavoid.solver import cache_size, solve
from jaxavoid.solver.solution import SolverOptions, Status

WEIGHTS = [(1.0, 0.0), (1.0, 1.0), (1.0, 10.0)]


def _free_problem(tf_sched, b=1.0):
    room = make_room(np.zeros((0, 3)), np.zeros((0, 3)), h_max=5.0)
    leg = make_leg([1.0, 2.0, 1.5], [9.0, 8.0, 1.5], tf_sched)  # 10 m long
    return make_problem(room, leg, v_max=2.0, a_max=1.0, a=1.0, b=b)


@pytest.mark.parametrize("tf_sched, tf_expected", [(8.0, 8.0), (3.0, 5.0)])
def test_free_leg_gives_analytic_answer(tf_sched, tf_expected):
    config = Config(nstep=12)
    sol = solve(_free_problem(tf_sched), config, throw=True)
    assert abs(float(sol.tf) - tf_expected) < 1e-5
    dev = nlp.horizontal_deviation(sol.positions, _free_problem(tf_sched).leg)
    assert float(jnp.max(dev)) < 1e-5
    if tf_sched < tf_expected:
        # Speed-limited: the only optimum is the straight line at v_max, equally spaced.
        steps = np.linalg.norm(np.diff(np.asarray(sol.positions), axis=0), axis=1)
        np.testing.assert_allclose(steps, 10.0 / 11, rtol=1e-5)
        assert abs(float(sol.objective) - (tf_expected - tf_sched) ** 2) < 1e-4


@pytest.mark.parametrize("nstep", [pytest.param(25, marks=pytest.mark.slow), 50])
def test_paper_cases_converge_and_verify(nstep):
    for scenario in paper_scenarios():
        for a, b in WEIGHTS:
            problem, config = scenario.problem(a=a, b=b), scenario.config(nstep)
            sol = solve(problem, config)
            assert Status(int(sol.status)) == Status.CONVERGED, (scenario.name, b)
            assert bool(sol.report.passed)
            assert float(sol.min_obstacle_clearance) >= -1e-5
            assert float(sol.min_prism_clearance) >= -1e-5
            assert float(sol.violation) < 1e-6


def test_objective_matches_ipopt_on_the_paper_nlp():
    reference = pytest.importorskip("jaxavoid.solver.reference")
    rows = []
    for scenario in paper_scenarios():
        for a, b in WEIGHTS:
            problem = scenario.problem(a=a, b=b)
            config = Config(nstep=50, horizontal_only=scenario.horizontal_only,
                            between_nodes=False)
            ours = solve(problem, config)
            ref = reference.solve_ipopt(problem, config)
            rows.append((scenario.name, b, float(ours.objective), float(ref.objective),
                         int(ours.status), bool(ref.success)))
    ok = [r for r in rows if r[2] <= r[3] * (1 + 1e-3) + 1e-9]
    assert len(ok) >= 16, rows
    # Node-only NLP: every node constraint holds for our answers too.
    assert all(r[4] in (Status.CONVERGED, Status.UNVERIFIED) for r in rows), rows


def _closed_door_problem():
    # A closed box 10 m x 10 m; a wall across it at x = 5 whose only door (y in +-0.6 m) is
    # blocked by a static obstacle.
    centers = [[5.0, -2.8, 1.3], [5.0, 2.8, 1.3], [5.0, -5.1, 1.3], [5.0, 5.1, 1.3],
               [-0.2, 0.0, 1.3], [10.2, 0.0, 1.3]]
    halves = [[0.1, 2.2, 1.3], [0.1, 2.2, 1.3], [5.4, 0.1, 1.3], [5.4, 0.1, 1.3],
              [0.1, 5.2, 1.3], [0.1, 5.2, 1.3]]
    room = make_room(centers, halves, clearance=0.1, h_max=2.5, pad_to=8)
    leg = make_leg([1.0, 0.0, 1.0], [9.0, 0.0, 1.0], 6.0)
    obstacles = make_obstacles([np.array([[5.0], [0.0], [1.2]])], [1.6])
    return make_problem(room, leg, v_max=2.0, a_max=1.0, a=1.0, b=1.0, obstacles=obstacles)


def test_closed_passage_is_locally_infeasible_not_a_collision():
    sol = solve(_closed_door_problem(), Config(nstep=25))
    assert Status(int(sol.status)) == Status.INFEASIBLE
    assert not bool(sol.report.passed)
    with pytest.raises(SolveError, match="INFEASIBLE"):
        solve(_closed_door_problem(), Config(nstep=25), throw=True)


def test_closed_passage_uses_every_restart_and_stays_infeasible():
    sol = solve(_closed_door_problem(), Config(nstep=25))
    assert int(sol.starts) == 1 + len(SolverOptions().restart_seeds)  # every kind but line


def test_a_batch_running_later_starts_beside_the_current_one_gives_the_sequential_result():
    """A lone member in a pool of 4 lanes: with speculation from its first step, three free
    lanes run its next starts beside the first one, and the host merges them. Every start of
    the closed passage fails, so every range counts: status, starts, iterations and the last
    iterate are those of the starts run one after the other in the same pool, in fewer calls."""
    problem, config = _closed_door_problem(), Config(nstep=25)
    problems = batch.stack([problem])
    runs = {after: batch.solve_batch(problems, config, policy=batch.IterationPolicy(
        slice_iters=10, speculate_after=after)) for after in (None, 0)}
    plain, ahead = runs[None], runs[0]
    single = solve(problem, config)
    for run in (plain, ahead):
        assert Status(int(run.solution.status[0])) == Status.INFEASIBLE
        assert int(run.solution.starts[0]) == int(single.starts)
        assert run.stats.pools == (4,)
    assert int(ahead.solution.iterations[0]) == int(plain.solution.iterations[0])
    # the starts ran in other lanes: the same iterates up to XLA's rounding there
    np.testing.assert_allclose(ahead.last_x, plain.last_x, atol=1e-4)
    assert ahead.stats.calls < plain.stats.calls


def _stalling_leg():
    """Two random rooms: member 1's straight start stalls against a box (it ends INFEASIBLE
    without restarts) and its left detour converges; member 0 converges from the line."""
    problems, config, _ = batch.random_problems(2, seed=11, nstep=25, min_boxes=3, max_boxes=15,
                                                blocked=0.3)
    return problems, config


@pytest.mark.slow
def test_a_stalled_start_restarts_exactly_as_a_solve_from_the_next_seed():
    problems, config = _stalling_leg()
    out = jax.jit(jax.vmap(lambda p: solve(p, config)))(problems)  # restarts under vmap
    assert np.all(np.asarray(out.status) == Status.CONVERGED)
    np.testing.assert_array_equal(out.starts, [1, 2])
    problem = batch.take(problems, 1)
    once = SolverOptions(restart_seeds=())
    detour = seeds.default_detour(problem)
    first, fresh = (solve(problem, config, once, init=seeds.seed(
        problem, config, kind, detour=detour, perturbation=once.perturbation))
        for kind in ("line", "left"))
    assert Status(int(first.status)) == Status.INFEASIBLE and int(first.starts) == 1
    assert Status(int(fresh.status)) == Status.CONVERGED
    assert int(out.iterations[1]) == int(first.iterations) + int(fresh.iterations)
    np.testing.assert_allclose(out.positions[1], fresh.positions, atol=1e-5)


def test_a_start_that_stops_making_progress_ends_without_spending_its_budget():
    """With tolerances no iterate can meet (``tol`` 1e-300: only an exactly feasible iterate
    with no KKT error would), a free leg converges in about 17 steps and then stops improving: the
    stagnation rule ends it long before the budget, as CONVERGED where its KKT error is below
    ``stagnation_tol`` (and the plan verifies like any other), else as an ITERATION_LIMIT on its
    one start. Without the rule (``stagnation_iters=0``) the whole budget is spent."""
    problem, config = _free_problem(8.0), Config(nstep=12)
    unreachable = SolverOptions(tol=1e-300, acceptable_tol=1e-300, max_iter=100,
                                stagnation_iters=20)
    settled = solve(problem, config, unreachable)
    assert Status(int(settled.status)) == Status.CONVERGED
    assert int(settled.iterations) < 60
    assert bool(settled.report.passed)
    assert float(settled.kkt_error) < unreachable.stagnation_tol
    stuck = solve(problem, config, dataclasses.replace(unreachable, stagnation_tol=1e-300))
    assert Status(int(stuck.status)) == Status.ITERATION_LIMIT
    assert int(stuck.iterations) == int(settled.iterations)
    assert int(stuck.starts) == 1
    spent = solve(problem, config, dataclasses.replace(unreachable, stagnation_iters=0))
    assert Status(int(spent.status)) == Status.ITERATION_LIMIT
    assert int(spent.iterations) == unreachable.max_iter


def test_unknown_restart_seed_is_a_typed_error():
    with pytest.raises(InvalidProblemError, match="restart_seeds"):
        solve(_closed_door_problem(), Config(nstep=25),
              SolverOptions(restart_seeds=("sideways",)))


def _mixed_batch():
    scenario = paper_scenarios()[1]  # hall_perpendicular
    problems = []
    rng = np.random.default_rng(3)
    for i in range(16):
        coeffs = np.asarray(scenario.obstacles[0].coeffs).copy()
        coeffs[0, 0] += rng.uniform(-0.5, 0.5)
        coeffs[1, 1] *= rng.uniform(0.8, 1.2)
        obstacles = make_obstacles([coeffs], [1.0])
        problems.append(scenario.problem_with(obstacles, a=1.0, b=[0.0, 1.0, 10.0, 3.0][i % 4]))
    return scenario, problems


def test_vmap_equals_python_loop_and_no_recompile():
    scenario, problems = _mixed_batch()
    config = scenario.config(25)
    options = SolverOptions()
    batched = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *problems)
    vsolve = jax.jit(jax.vmap(lambda p: solve(p, config, options)))
    out = vsolve(batched)
    for i, p in enumerate(problems):
        single = solve(p, config, options)
        assert int(out.status[i]) == int(single.status)
        assert int(out.iterations[i]) == int(single.iterations)
        # Summation order differs between the vmapped and the single program (XLA:CPU
        # vectorises them differently, and by CPU generation): converged to a KKT error of
        # 1e-7, positions agree to micrometres along the directions the cost leaves flat.
        np.testing.assert_allclose(out.positions[i], single.positions, atol=1e-5)
        np.testing.assert_allclose(float(out.objective[i]), float(single.objective), rtol=1e-6)
    assert np.all(np.asarray(out.status) == Status.CONVERGED)
    before = cache_size()
    solve(problems[3]._replace(weights=problems[3].weights._replace(b=jnp.float64(7.0))), config,
          options)
    assert cache_size() == before


def test_warm_start_from_previous_solution():
    scenario = paper_scenarios()[2]
    problem, config = scenario.problem(b=1.0), scenario.config(25)
    cold = solve(problem, config)
    warm = solve(problem, config, init=cold)
    assert Status(int(warm.status)) == Status.CONVERGED
    assert int(warm.iterations) < int(cold.iterations)
    assert abs(float(warm.objective) - float(cold.objective)) < 1e-6


# The two 3D (MTI) cases compile their own float32 programs: slow-only.
@pytest.mark.parametrize("index", [0, 1, 2, 3] + [pytest.param(i, marks=pytest.mark.slow)
                                                  for i in (4, 5)])
def test_float32_converges(index):
    scenario = paper_scenarios()[index]
    problem, config = scenario.problem(b=1.0, dtype="float32"), scenario.config(25)
    sol = solve(problem, config)
    assert sol.positions.dtype == jnp.float32
    assert Status(int(sol.status)) == Status.CONVERGED
    assert float(sol.violation) < 1e-3
    ref = solve(scenario.problem(b=1.0), config)
    assert abs(float(sol.objective) - float(ref.objective)) <= 1e-2 * abs(float(ref.objective))
