"""Batched solves: sweeps, Monte Carlo, multi-start, sharding, the iteration policy and the CLI.

Compilation dominates on a CPU, so the tests share a few static shapes: the hall scenario at
nstep 20 in lanes of 4 (one compiled program per batch function), reused through module-scoped
fixtures.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxavoid import batch, nlp, verify
from jaxavoid.batch import weight_sweep as batch_sweep
from jaxavoid.batch.lanes import IterationPolicy
from jaxavoid.errors import InvalidProblemError
from jaxavoid.nlp.verifier import obstacle_clearance
from jaxavoid.perception import motion
from jaxavoid.solver import solve
from jaxavoid.solver.solution import SolverOptions, Status
from jaxavoid.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
NSTEP = 20
SLICE = 20
POLICY = IterationPolicy(chunk_size=4, slice_iters=SLICE, compact_below=0.25, min_lanes=1)
FLAT = IterationPolicy(chunk_size=4, slice_iters=SLICE)  # one pool of 4 (as the CLI's)
A_VALUES = (1.0, 2.0)
B_VALUES = (0.0, 3.0, 10.0)


@pytest.fixture(scope="module")
def hall():
    return load_scenario("hall_perpendicular")


@pytest.fixture(scope="module")
def swept(hall):
    return batch.sweep(hall, A_VALUES, B_VALUES, nstep=NSTEP, policy=POLICY)


@pytest.fixture(scope="module")
def singles(hall):
    config = hall.config(NSTEP)
    return [solve(hall.problem(a=a, b=b), config) for a in A_VALUES for b in B_VALUES]


# ----------------------------------------------------------------------------- sweeps


def test_sweep_equals_loop_of_single_solves(swept, singles):
    table = swept.table
    assert len(table["a"]) == len(singles) == len(A_VALUES) * len(B_VALUES)
    np.testing.assert_array_equal(table["a"], np.repeat(A_VALUES, len(B_VALUES)))
    np.testing.assert_array_equal(table["b"], np.tile(B_VALUES, len(A_VALUES)))
    continued = 0
    for i, single in enumerate(singles):
        status = int(single.status)
        assert table["status"][i] == status, i
        if status != Status.CONVERGED:
            continue
        it = int(single.iterations)
        if it < SLICE:  # converged within the first slice: the very same iterates
            assert table["iterations"][i] == it, i
            atol = 1e-9
        else:  # continued warm-started: the same optimum
            continued += 1
            atol = 1e-5
        np.testing.assert_allclose(swept.positions[i], np.asarray(single.positions), atol=atol)
        np.testing.assert_allclose(table["tf"][i], float(single.tf), atol=atol)
        np.testing.assert_allclose(table["objective"][i], float(single.objective), rtol=1e-6,
                                   atol=atol)
        np.testing.assert_allclose(table["min_obstacle_clearance"][i],
                                   float(single.min_obstacle_clearance), atol=1e-5)
    assert continued > 0, "the grid should exercise the continuation of slow members"
    assert swept.batch.stats.calls > 1
    assert swept.batch.stats.useful_iterations <= swept.batch.stats.lane_iterations


def test_sweep_table_columns_and_files(swept, tmp_path):
    table = swept.table
    assert tuple(table) == batch_sweep.TABLE_COLUMNS
    ok = table["converged"]
    assert ok.all()
    dev = np.asarray(table["max_lateral_deviation"])
    # b penalises the summed squared deviation: along each a-row it does not grow with b.
    hall_leg = load_scenario("hall_perpendicular").problem().leg
    sq = np.array([float(jnp.sum(nlp.horizontal_deviation(jnp.asarray(p), hall_leg) ** 2))
                   for p in swept.positions]).reshape(len(A_VALUES), len(B_VALUES))
    assert np.all(np.diff(sq, axis=1) <= 1e-6)
    assert np.all(dev >= 0) and np.all(dev <= np.sqrt(sq.max()) + 1e-9)
    assert np.all(table["path_length"] >= 12.0 - 1e-9)  # the leg is 12 m long
    paths = batch.save_sweep(swept, tmp_path)
    back = batch_sweep.read_csv(paths["csv"])
    for name in table:
        if table[name].dtype.kind == "f":
            np.testing.assert_allclose(back[name], table[name])
        else:
            np.testing.assert_array_equal(back[name], table[name])
    npz = np.load(paths["npz"])
    np.testing.assert_array_equal(npz["positions"], swept.positions)
    figs = batch.save_sweep_figures(swept, tmp_path)
    assert all(p.stat().st_size > 1000 for p in figs.values())


def test_unconverged_members_are_never_results(hall, swept):
    # A budget below what some members need: those stop at the cap and must not carry a plan.
    its = np.unique(swept.table["iterations"])
    assert len(its) > 1, its  # the sweep's members need different numbers of iterations
    cap = int(its[len(its) // 2 - 1])  # some members need more, some not
    tight = IterationPolicy(chunk_size=4, slice_iters=SLICE, max_iter=cap, compact_below=0.25,
                            min_lanes=1)
    res = batch.sweep(hall, A_VALUES, B_VALUES, nstep=NSTEP, policy=tight)
    t = res.table
    slow = swept.table["iterations"] > cap
    assert slow.any() and (~slow).any()
    assert np.all(t["status"][slow] != Status.CONVERGED)
    assert np.all(t["status"][~slow] == Status.CONVERGED)
    for name in ("tf", "objective", "max_lateral_deviation", "path_length"):
        assert np.all(np.isnan(t[name][slow])), name
    assert np.all(np.isnan(res.positions[slow]))
    assert np.all(np.isfinite(res.batch.last_x[slow]))  # the raw iterate is kept apart


def test_parse_values_and_pairs():
    np.testing.assert_allclose(batch.parse_values("0:10:11"), np.arange(11.0))
    np.testing.assert_allclose(batch.parse_values("1,2.5"), [1.0, 2.5])
    np.testing.assert_allclose(batch.parse_values("3"), [3.0])
    with pytest.raises(InvalidProblemError):
        batch.parse_values("0:1")
    a, b = batch.weight_pairs([1, 2], [0, 5], grid=False)
    np.testing.assert_array_equal(a, [1, 2])
    np.testing.assert_array_equal(b, [0, 5])


def test_policy_ladder():
    assert IterationPolicy(chunk_size=64, compact_below=0.25).ladder() == (64, 16, 4)
    assert IterationPolicy(chunk_size=64).ladder() == (64, 32, 16, 8, 4)
    assert IterationPolicy(chunk_size=10, compact_below=0).ladder(4) == (12,)
    assert IterationPolicy(slice_iters=40).total_budget(SolverOptions()) == SolverOptions().max_iter
    assert IterationPolicy(max_iter=40).total_budget(SolverOptions()) == 40


# ----------------------------------------------------------------------------- Monte Carlo


@pytest.fixture(scope="module")
def carlo(hall):
    return batch.collision_curve(hall, [0.0, 0.1], [0.0, 3.0], 10, seed=3, nstep=NSTEP,
                                 policy=FLAT)


def test_montecarlo_sigma_zero_gives_the_exact_plan(carlo, singles):
    d = carlo.draws
    zero = d["sigma"] == 0.0
    assert np.all(d["converged"][zero])
    assert not d["violation"][zero].any() and not d["collision"][zero].any()
    plans = carlo.positions[zero & (d["inflation"] == 0.0)]
    assert np.max(np.abs(plans - plans[0])) == 0.0  # identical plans
    # ... and the plan of the true obstacle (singles[0] is a = 1, b = 0, the scenario's weights)
    np.testing.assert_allclose(plans[0], np.asarray(singles[0].positions), atol=1e-5)
    np.testing.assert_allclose(d["true_distance"][zero], 1.0, atol=1e-4)


def test_montecarlo_inflation_lowers_the_violation_probability(carlo):
    s = carlo.summary
    at = {(float(sg), float(k)): g for g, (sg, k) in enumerate(zip(s["sigma"], s["inflation"]))}
    off, on = at[(0.1, 0.0)], at[(0.1, 3.0)]
    assert s["n_violation"][off] > 0  # the noise matters without inflation
    assert s["p_violation"][on] <= s["p_violation"][off]
    assert s["p_collision"][on] <= s["p_collision"][off]
    for g in (off, on):
        assert s["p_violation_lo"][g] <= s["p_violation"][g] <= s["p_violation_hi"][g]
    # Common random numbers: the same draw has the same noise, so inflated plans keep more room.
    d = carlo.draws
    both = d["converged"] & (d["sigma"] == 0.1)
    m_off = d["safety_margin"][both & (d["inflation"] == 0.0)]
    m_on = d["safety_margin"][both & (d["inflation"] == 3.0)]
    assert np.nanmean(m_on) > np.nanmean(m_off)


def test_montecarlo_files_and_figure(carlo, tmp_path):
    paths = batch.save_montecarlo(carlo, tmp_path)
    summary = batch_sweep.read_csv(paths["summary"])
    np.testing.assert_allclose(summary["p_violation"], carlo.summary["p_violation"])
    fig = tmp_path / "p.png"
    batch.collision_plot(carlo.summary, fig)
    assert fig.stat().st_size > 1000


def test_true_distance_matches_the_verifier(hall):
    """Against jaxavoid.verify on a polynomial obstacle (d_safety 0 gives the centre distance)."""
    problem = hall.problem()
    config = hall.config(NSTEP)
    rng = np.random.default_rng(0)
    line = np.linspace(np.asarray(problem.leg.start), np.asarray(problem.leg.end), NSTEP)
    positions = jnp.asarray(line + rng.normal(0, 0.3, line.shape) * [1, 1, 0])
    tf = 6.5
    obstacles = problem.obstacles._replace(d_safety=jnp.zeros(1))
    expected = obstacle_clearance(problem._replace(obstacles=obstacles), positions, tf)
    m = motion.stack_motions([motion.polynomial(np.asarray(problem.obstacles.coeffs[0]))])
    got = jax.jit(batch.true_distance)(positions, tf, m)
    np.testing.assert_allclose(got[0], jnp.min(expected), atol=1e-7)
    del config


def test_warp_motion_is_a_time_warp():
    m = motion.kinematic([1.0, 2.0, 1.0], [0.5, -0.3, 0.0], [0.1, 0.2, 0.0],
                         changes=[(1.5, [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]),
                                  (3.0, [-1.0, 0.0, 0.0], [0.2, 0.0, 0.0])])
    f, delay = 1.3, 0.4
    w = batch.warp_motion(m, f, delay)
    t = jnp.linspace(-2.0, 6.0, 41)
    np.testing.assert_allclose(motion.position(w, t), motion.position(m, f * (t - delay)),
                               atol=1e-12)


def test_binomial_intervals():
    lo, hi = batch.binomial_ci(0, 16)
    assert lo == 0.0 and abs(hi - 3.8415 / (16 + 3.8415)) < 1e-3
    lo, hi = batch.binomial_ci(5, 20, method="clopper-pearson")
    assert lo < 0.25 < hi and abs(lo - 0.0866) < 1e-3 and abs(hi - 0.4910) < 1e-3
    lo, hi = batch.binomial_ci([3, 0], [10, 0])
    assert hi[1] == 1.0 and lo[1] == 0.0
    lo, hi = batch.binomial_ci([10, 0], [10, 10])  # all or none: the interval holds the estimate
    assert hi[0] == 1.0 and lo[1] == 0.0 and lo[0] < 1.0 < hi[0] + 1e-12


# ----------------------------------------------------------------------------- multi-start


def test_multistart_never_worse_than_the_straight_line_seed(hall, singles):
    problem = hall.problem(b=3.0)
    res = batch.multistart(problem, hall.config(NSTEP), policy=FLAT)
    assert res.seeds == ("line", "left", "right", "slow", "wide_left", "wide_right",
                         "slow_left", "slow_right")
    assert res.converged[0] and res.best_seed[0] < 4
    assert (res.status[0, 4:] == batch.NOT_TRIED).all() and res.fallback_batch is None
    line = res.line_objective[0]
    best = float(res.best.objective[0])
    assert np.isfinite(line) and best <= line + 1e-12
    np.testing.assert_allclose(line, float(singles[1].objective), rtol=1e-6)  # a = 1, b = 3
    assert res.status[0, res.best_seed[0]] == Status.CONVERGED
    ok = res.status[0] == Status.CONVERGED
    assert best == np.min(res.objective[0][ok])


def test_a_members_result_does_not_depend_on_its_lane_or_neighbours():
    """In one pool size (no compaction), a member's iterations, status and plan are bitwise
    the same whichever members share the pool and whichever lane it takes, also when it is
    refilled into a lane mid-run."""
    from jaxavoid.batch.trees import stack, take

    problems, config, _ = batch.random_problems(7, seed=11, nstep=NSTEP, horizontal_only=True)
    flat = IterationPolicy(chunk_size=4, slice_iters=SLICE, compact_below=0.0)
    first = batch.solve_batch(problems, config, policy=flat).solution
    pick = int(np.argmax(np.asarray(first.status) == Status.CONVERGED))
    member = take(problems, pick)
    others = [take(problems, i) for i in range(7) if i != pick]
    runs = []
    for lane, neighbours in ((0, others[:3]), (3, others[3:]), (2, others[1:4]),
                             (5, others[:5])):  # the last: refilled after a member finishes
        members = list(neighbours)
        members.insert(lane, member)
        res = batch.solve_batch(stack(members), config, policy=flat)
        sol = res.solution
        runs.append((int(sol.iterations[lane]), int(sol.status[lane]),
                     np.asarray(sol.x[lane])))
        assert res.stats.pools == (4,)
    iterations, status, x = runs[0]
    assert status == Status.CONVERGED and iterations == int(first.iterations[pick])
    for it, st, xs in runs[1:]:
        assert (it, st) == (iterations, status)
        assert np.array_equal(xs, x)


def test_tile_widths_divide_the_lanes_and_the_default_tiles_only_a_device_per_core():
    from jaxavoid.batch.policy import CPU_TILE_LANES
    from jaxavoid.batch.programs import tile_width

    for lanes in range(1, 70):
        for tile in (None, 1, 3, 8, 16, 100):
            w = tile_width(lanes, tile)
            assert lanes % w == 0 and 1 <= w <= lanes
            if tile is None or tile >= lanes:
                assert w == lanes
            else:
                assert w <= tile and not any(lanes % v == 0 for v in range(w + 1, tile + 1))
    assert tile_width(256, 16) == 16 and tile_width(24, 16) == 12 and tile_width(13, 4) == 1
    default = IterationPolicy()
    assert default.tile_for("cpu", devices=2, cores=2) == CPU_TILE_LANES
    assert default.tile_for("cpu", devices=1, cores=2) is None
    assert default.tile_for("gpu", devices=8, cores=2) is None
    assert IterationPolicy(tile_lanes=4).tile_for("gpu", devices=1, cores=2) == 4
    for bad in (0, 2.5, "16"):
        with pytest.raises(InvalidProblemError, match="policy.tile_lanes"):
            IterationPolicy(tile_lanes=bad)


def test_lanes_stepped_in_tiles_solve_as_the_whole_pool_at_once():
    """A pool stepped in tiles (each to its own slice end) gives every member the status,
    plan and, up to XLA's rounding at another vmapped width, the iterations of the pool stepped
    at once, and counts only the lane-iterations its tiles ran."""
    problems, config, _ = batch.random_problems(11, seed=11, nstep=NSTEP, horizontal_only=True)
    whole = batch.solve_batch(problems, config, policy=IterationPolicy(
        chunk_size=8, slice_iters=SLICE, compact_below=0.0, tile_lanes=8))
    tiled = batch.solve_batch(problems, config, policy=IterationPolicy(
        chunk_size=8, slice_iters=SLICE, compact_below=0.0, tile_lanes=2))
    a, b = whole.solution, tiled.solution
    np.testing.assert_array_equal(a.status, b.status)
    assert np.all(np.abs(np.asarray(a.iterations) - np.asarray(b.iterations)) <= 2)
    ok = np.asarray(a.status) == Status.CONVERGED
    assert ok.sum() >= 8
    np.testing.assert_allclose(b.x[ok], a.x[ok], atol=1e-6)
    np.testing.assert_allclose(b.objective[ok], a.objective[ok], rtol=1e-8)
    for stats in (whole.stats, tiled.stats):
        assert stats.useful_iterations <= stats.lane_iterations
        assert stats.lane_iterations <= 8 * SLICE * stats.calls
    # the tail's tiles stop with their own members: fewer idle lane-iterations
    assert tiled.stats.lane_iterations < whole.stats.lane_iterations
    # a batch smaller than the pool starts in the smallest pool size that holds it
    few = batch.solve_batch(batch.take(problems, np.arange(3)), config, policy=IterationPolicy(
        chunk_size=16, slice_iters=SLICE, compact_below=0.5))
    assert few.stats.pools[0] == 4
    np.testing.assert_array_equal(few.solution.status, a.status[:3])


def test_use_cpu_cores_makes_a_cpu_device_per_core_before_jax_starts():
    script = textwrap.dedent(
        """
        import warnings
        import jax
        from jaxavoid.batch import use_cpu_cores, usable_cores
        from jaxavoid.errors import InvalidProblemError
        assert use_cpu_cores(3) == 3 == len(jax.devices("cpu"))
        jax.numpy.ones(2).block_until_ready()
        assert use_cpu_cores(3) == 3
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert use_cpu_cores(2) == 3
        assert "after JAX started" in str(caught[0].message)
        try:
            use_cpu_cores(0)
        except InvalidProblemError as e:
            assert "count" in str(e)
        else:
            raise AssertionError("no error")
        print("cores", usable_cores())
        """
    )
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert int(out.stdout.split()[-1]) >= 1


def test_lane_states_reach_the_host_alike_gathered_on_the_device_or_indexed_there():
    """``lanes_to_host`` (how a pool retires and compacts lanes): the rows gathered by the
    device program (an accelerator's path, its index padded to a power of two) are the rows the
    host indexes, for any set of lanes."""
    from jaxavoid.batch.lanes import lanes_to_host
    from jaxavoid.solver import init, step

    problems, config, _ = batch.random_problems(6, seed=5, nstep=NSTEP, horizontal_only=True)
    states = jax.jit(jax.vmap(lambda p: step(init(p, config))))(problems)
    for lanes in (np.array([4]), np.array([0, 5, 2]), np.arange(6), np.array([3, 3, 1, 0, 2])):
        host = lanes_to_host(states, lanes, on_device=False)
        gathered = lanes_to_host(states, lanes, on_device=True)
        assert jax.tree_util.tree_structure(host) == jax.tree_util.tree_structure(gathered)
        for a, b in zip(jax.tree_util.tree_leaves(host), jax.tree_util.tree_leaves(gathered),
                        strict=True):
            assert isinstance(b, np.ndarray) and b.shape[0] == lanes.size
            np.testing.assert_array_equal(a, b)
    assert jax.tree_util.tree_leaves(lanes_to_host(states, np.array([1])))[0].shape[0] == 1


def test_multistart_fallback_round_solves_what_the_default_seeds_miss():
    """Random rooms (seed 2) whose members 51 and 62 no default seed solves; member 0 is
    solved in the first round and gets no fall-back solves."""
    from jaxavoid.batch.trees import take

    problems, config, _ = batch.random_problems(64, seed=2, nstep=NSTEP, horizontal_only=True)
    problems = take(problems, np.array([0, 51, 62]))
    res = batch.multistart(problems, config, policy=FLAT)
    first = len(batch.default_seeds(config))
    assert res.seeds[first:] == batch.fallback_seeds(config)
    solved_first = (res.status[:, :first] == Status.CONVERGED).any(axis=1)
    assert solved_first.tolist() == [True, False, False]
    assert (res.status[0, first:] == batch.NOT_TRIED).all()
    assert (res.status[1:, first:] != batch.NOT_TRIED).all()
    assert res.fallback_batch is not None and res.fallback_batch.stats.members == 2 * 4
    assert res.converged.all() and (res.best_seed[1:] >= first).all()
    for i in range(3):
        j = res.best_seed[i]
        assert res.status[i, j] == Status.CONVERGED and int(res.best.status[i]) == 0
        assert float(res.best.objective[i]) == res.objective[i, j]
        member = take(problems, i)
        assert verify(member, res.best.positions[i], res.best.tf[i]).passed
    # Without the second round (and without restarts, which would try its seeds) the first
    # round's statuses stand alone.
    none = batch.multistart(problems, config, SolverOptions(restart_seeds=()), policy=FLAT,
                            fallback=())
    assert none.seeds == batch.default_seeds(config) and none.fallback_batch is None
    assert none.converged.tolist() == [True, False, False]
    np.testing.assert_array_equal(none.status, res.status[:, :first])


def test_seed_guesses_shapes(hall):
    problem = hall.problem()
    config = hall.config(NSTEP)
    g = batch.seed_guesses(batch.broadcast(problem, 2), config)
    assert g.shape == (2, 4, 3 * (NSTEP - 2) + 1)
    with pytest.raises(InvalidProblemError):
        batch.seed_guesses(batch.broadcast(problem, 1), config, ("over",))
    with pytest.raises(InvalidProblemError, match="wide_over"):
        batch.seed_guesses(batch.broadcast(problem, 1), config, ("wide_over",))


def test_fallback_seeds_are_wider_and_slower_detours(hall):
    problem = batch.broadcast(hall.problem(), 1)
    config = hall.config(NSTEP)
    kinds = ("left", "right", "wide_left", "wide_right", "slow_left", "slow_right")
    g = batch.seed_guesses(problem, config, kinds, detour=0.7, slow=1.5)[0]
    straight = batch.seed_guesses(problem, config, ("left",), detour=0.0)[0, 0, :-1]
    bend = {k: (g[i, :-1] - straight).reshape(-1, 3) for i, k in enumerate(kinds)}
    lateral = {k: np.max(np.linalg.norm(b, axis=1)) for k, b in bend.items()}
    np.testing.assert_allclose([lateral["left"], lateral["wide_left"]], [0.7, 1.4], rtol=2e-2)
    np.testing.assert_allclose(bend["wide_right"], 2.0 * bend["right"], atol=1e-12)
    np.testing.assert_allclose(bend["slow_left"], bend["left"], atol=1e-12)
    tf = dict(zip(kinds, g[:, -1], strict=True))
    np.testing.assert_allclose(tf["slow_right"], 1.5 * tf["right"], rtol=1e-12)
    np.testing.assert_allclose(tf["wide_left"], tf["wide_right"], rtol=1e-12)


def test_random_problems_are_valid_and_seeded():
    p1, config, scenes = batch.random_problems(3, seed=7, nstep=25)
    p2, _, _ = batch.random_problems(3, seed=7, nstep=25)
    for x, y in zip(jax.tree_util.tree_leaves(p1), jax.tree_util.tree_leaves(p2), strict=True):
        np.testing.assert_array_equal(x, y)
    assert len(scenes) == 3 and np.shape(p1.room.centers) == (3, 9, 3)
    assert not config.horizontal_only


# ----------------------------------------------------------------------------- sharding


@pytest.mark.slow
def test_sharded_run_equals_single_device(swept, tmp_path):
    script = textwrap.dedent(
        f"""
        import jax
        jax.config.update("jax_enable_x64", True)
        import numpy as np
        from jaxavoid import batch
        from jaxavoid.batch.lanes import IterationPolicy
        assert len(jax.local_devices()) == 4, jax.local_devices()
        pol = IterationPolicy(chunk_size=4, slice_iters={SLICE}, compact_below=0.25, min_lanes=1)
        res = batch.sweep("hall_perpendicular", {A_VALUES!r}, {B_VALUES!r}, nstep={NSTEP},
                          policy=pol)
        np.savez({str(tmp_path / "sharded.npz")!r}, positions=res.positions,
                 **{{k: v for k, v in res.table.items() if k != "status_name"}})
        print("pools", res.batch.stats.pools)
        """
    )
    env = dict(os.environ)
    env["XLA_FLAGS"] = ("--xla_force_host_platform_device_count=4 "
                        "--xla_cpu_multi_thread_eigen=false")
    env["OPENBLAS_NUM_THREADS"] = "1"
    out = subprocess.run([sys.executable, "-c", script], env=env, cwd=ROOT, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    got = np.load(tmp_path / "sharded.npz")
    t = swept.table
    np.testing.assert_array_equal(got["status"], t["status"])
    # Members done within the first slice follow the same iterates on 1 or 4 devices; members
    # continued after it may differ by an iteration (the lanes are vmapped in groups of other
    # widths, which changes the rounding) but reach the same plan.
    first = t["iterations"] < SLICE
    np.testing.assert_array_equal(got["iterations"][first], t["iterations"][first])
    assert np.all(np.abs(got["iterations"] - t["iterations"]) <= 2)
    np.testing.assert_allclose(got["positions"], swept.positions, atol=1e-6)
    np.testing.assert_allclose(got["objective"], t["objective"], rtol=1e-8)


# ----------------------------------------------------------------------------- CLI


def test_cli_sweep_and_montecarlo(tmp_path, swept, carlo, capsys):
    from jaxavoid.cli import main

    rc = main(["sweep", "hall_perpendicular", "--a", "1:2:2", "--b", "0,3,10", "--nstep",
               str(NSTEP), "--chunk", "4", "--slice", str(SLICE), "--out", str(tmp_path / "s"),
               "--no-progress"])
    assert rc == 0
    for name in ("sweep.csv", "sweep.npz", "sweep_tf.png", "sweep_deviation.png"):
        assert (tmp_path / "s" / name).exists(), name
    back = batch_sweep.read_csv(tmp_path / "s" / "sweep.csv")
    np.testing.assert_allclose(back["tf"], swept.table["tf"])
    rc = main(["montecarlo", "hall_perpendicular", "--draws", "10", "--sigma", "0,0.1",
               "--inflation", "0,3", "--seed", "3", "--nstep", str(NSTEP), "--chunk", "4",
               "--slice", str(SLICE), "--out", str(tmp_path / "m"), "--no-progress"])
    assert rc == 0
    summary = batch_sweep.read_csv(tmp_path / "m" / "montecarlo_summary.csv")
    np.testing.assert_array_equal(summary["n_violation"], carlo.summary["n_violation"])
    assert (tmp_path / "m" / "collision_probability.png").exists()
    assert "P(violation)" in capsys.readouterr().out


def test_solve_batch_checks_problems(hall):
    problems = batch.with_weights(hall.problem(), np.array([1.0, 1.0]), np.array([0.0, -1.0]))
    with pytest.raises(InvalidProblemError, match=r"weights.b\[batch \(1,\)\]"):
        batch.solve_batch(problems, hall.config(NSTEP), policy=POLICY)
    with pytest.raises(InvalidProblemError, match="policy.slice_iters"):
        IterationPolicy(chunk_size=4, slice_iters=0)


# ----------------------------------------------------------------------------- a = 0, summaries


def test_a_zero_sweeps_converge(hall):
    """a = 0 is a legal weight (tf is free within its bounds): every cell must converge."""
    res = batch.sweep(hall, (0.0,), (0.0, 1.0, 3.0, 10.0), nstep=NSTEP, policy=POLICY)
    assert res.table["converged"].all(), batch_sweep.failed_cells(res)


def test_failed_cells_name_their_weights_and_statuses():
    status = np.array([Status.CONVERGED, Status.INFEASIBLE, Status.CONVERGED,
                       Status.ITERATION_LIMIT])
    table = {"a": np.array([0.0, 0.0, 1.0, 1.0]), "b": np.array([0.0, 1.0, 0.0, 1.0]),
             "status": status, "status_name": np.array([Status(int(s)).name for s in status]),
             "converged": status == Status.CONVERGED}
    res = batch_sweep.SweepResult(table, None, np.array([0.0, 1.0]), np.array([0.0, 1.0]), True,
                                  None, None)
    assert batch_sweep.failed_cells(res) == [
        {"index": 1, "a": 0.0, "b": 1.0, "status": "INFEASIBLE"},
        {"index": 3, "a": 1.0, "b": 1.0, "status": "ITERATION_LIMIT"}]


@pytest.mark.slow
def test_cli_sweep_names_the_failed_cells(tmp_path, capsys):
    from jaxavoid.cli import main

    rc = main(["sweep", "hall_perpendicular", "--a", "1:2:2", "--b", "0,3,10", "--nstep",
               str(NSTEP), "--chunk", "4", "--slice", str(SLICE), "--max-iter", str(SLICE),
               "--out", str(tmp_path), "--no-progress"])
    out = capsys.readouterr().out
    table = batch_sweep.read_csv(tmp_path / "sweep.csv")
    bad = np.flatnonzero(~table["converged"])
    assert rc == (1 if bad.size else 0) and bad.size, out
    for i in bad:
        assert f"(a={table['a'][i]:g}, b={table['b'][i]:g}) {table['status_name'][i]}" in out
