"""Other UAVs' plans as constraints (issue 16): the ``uav`` rows against autodiff of the model,
the exact verifier against the host's separation check, and solves that keep the separation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from jaxavoid import Config, make_leg, make_paths, make_problem, make_room, solve, verify
from jaxavoid.batch import IterationPolicy, solve_batch, stack
from jaxavoid.errors import InvalidProblemError
from jaxavoid.fleet import TimedPath, closest_approach
from jaxavoid.nlp import model, stencil
from jaxavoid.nlp.verifier import uav_clearance

NSTEP = 12


def _random_case(seed: int, between_nodes: bool = True):
    """A leg with two other UAVs whose nodes fall inside the leg's steps, and a perturbed
    iterate (positions, tf)."""
    rng = np.random.default_rng(seed)
    room = make_room([[5.0, 5.0, 1.0]], [[0.5, 0.5, 1.0]], h_max=3.0)
    leg = make_leg([0.0, 0.0, 1.0], [10.0, 0.0, 1.0], 10.0)
    plans = []
    for count in (7, 4):
        times = np.sort(rng.uniform(-1.0, 12.0, count))
        plans.append((times, rng.uniform(0.0, 6.0, (count, 3))))
    paths = make_paths(plans, [0.8, 1.1], pad_to=3, nodes_to=9)
    problem = make_problem(room, leg, v_max=2.0, a_max=2.0, b=1.0, paths=paths)
    config = Config(nstep=NSTEP, between_nodes=between_nodes)
    x = model.initial_guess(problem, config) + jnp.asarray(
        rng.normal(0.0, 0.3, model.num_variables(NSTEP)))
    return problem, config, x.at[-1].set(rng.uniform(6.0, 14.0)), plans


def _dense_jacobian(group: stencil.Group, kind: stencil.Kind) -> np.ndarray:
    """The stencil Jacobian of one kind as a dense ``(m, R, nvar)`` array."""
    m, rows = kind.size, kind.rows
    out = np.zeros((m, rows, model.num_variables(NSTEP)))
    for u, off in enumerate(kind.offsets):
        for r in range(rows):
            p = off + r
            if 1 <= p <= NSTEP - 2:
                out[:, r, 3 * (p - 1):3 * p] += np.asarray(group.jac[u][:, :, r]).T
    out[:, :, -1] = np.asarray(group.jac_tf)
    return out


def _model_segments(x, problem, config):
    positions, tf = model.unpack(x, problem, config)
    t = model.times(tf, NSTEP)
    return jax.vmap(model.segment_path_margin, in_axes=(0, 0, 0, 0, None), out_axes=1)(
        positions[:-1], positions[1:], t[:-1], t[1:], problem.paths)


@jax.jit
def _segment_case(x, problem):
    config = Config(nstep=NSTEP)
    return (stencil.linearize(x, problem, config, None), _model_segments(x, problem, config),
            jax.jacfwd(_model_segments)(x, problem, config),
            model.constraints(x, problem, config).uav_end,
            jax.jacfwd(lambda v: model.constraints(v, problem, config).uav_end)(x))


_verify = jax.jit(verify)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_segment_rows_and_their_jacobian_match_autodiff_of_the_model(seed):
    problem, config, x, _ = _random_case(seed)
    lin, values, want, hover, hover_jac = _segment_case(x, problem)
    spec = stencil.problem_kinds(problem, config)
    np.testing.assert_allclose(lin["uav"].c, values, atol=1e-12)
    np.testing.assert_allclose(_dense_jacobian(lin["uav"], spec["uav"]), want, atol=1e-9)
    np.testing.assert_allclose(lin["uav_end"].c[:, 0], hover, atol=1e-12)
    np.testing.assert_allclose(lin["uav_end"].jac_tf[:, 0], hover_jac[:, -1], atol=1e-9)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_point_rows_match_autodiff_of_the_model(seed):
    problem, config, x, _ = _random_case(seed, between_nodes=False)
    lin = stencil.linearize(x, problem, config, 0.01)
    spec = stencil.problem_kinds(problem, config)

    def rows_of(v):
        return model.constraints(v, problem, config).uav.T

    np.testing.assert_allclose(lin["uav"].c, rows_of(x), atol=1e-12)
    np.testing.assert_allclose(_dense_jacobian(lin["uav"], spec["uav"]),
                               jax.jacfwd(rows_of)(x), atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_verifier_is_exact_and_the_rows_never_promise_more(seed):
    problem, config, x, plans = _random_case(seed)
    positions, tf = model.unpack(x, problem, config)
    report = _verify(problem, positions, tf)
    # From the leg's start on (the past does not count), the UAV hovering at its end after tf.
    own = TimedPath(np.asarray(model.times(tf, NSTEP)), np.asarray(positions)).held(0.0, 99.0)
    exact = [closest_approach(own, TimedPath(t, q).held(0.0, 99.0)).distance - sep
             for (t, q), sep in zip(plans, (0.8, 1.1), strict=True)]
    assert float(report.min_uav_clearance) == pytest.approx(min(exact), abs=1e-9)
    assert float(report.uav_intrusion) == pytest.approx(max(-min(exact), 0.0), abs=1e-9)
    rows = jax.jit(stencil.values, static_argnums=(2, 3))(x, problem, config, None)
    assert float(jnp.min(rows["uav"][:2])) <= min(exact) + 1e-9
    # the hover row holds exactly when the hover after tf keeps the separation
    hover = np.asarray(uav_clearance(problem, positions, tf))[-1, :2]
    for u in range(2):
        assert (float(rows["uav_end"][u, 0]) >= 0.0) == (hover[u] >= -1e-9) or abs(
            hover[u]) < 1e-6


def test_single_uav_problems_carry_no_uav_rows():
    problem, config, x, _ = _random_case(0)
    alone = problem._replace(paths=None)
    assert "uav" not in stencil.values(x, alone, config, None)
    report = verify(alone, *model.unpack(x, alone, config))
    assert float(report.min_uav_clearance) == np.inf and float(report.uav_intrusion) == 0.0


def _corridor(separation: float = 1.0):
    """Head-on in a 3 m corridor: the other UAV flies the leg backwards over the same 10 s."""
    room = make_room([[5.0, 2.0, 1.5], [5.0, -2.0, 1.5]], [[6.0, 0.5, 1.5], [6.0, 0.5, 1.5]],
                     h_max=3.0)
    leg = make_leg([0.0, 0.0, 1.5], [10.0, 0.0, 1.5], 10.0, v_start=[0, 0, 0], v_end=[0, 0, 0])
    times = np.linspace(0.0, 10.0, 50)
    nodes = np.c_[np.linspace(10.0, 0.0, 50), np.zeros(50), np.full(50, 1.5)]
    paths = make_paths([(times, nodes)], [separation])
    return make_problem(room, leg, v_max=2.0, a_max=2.0, b=1.0, paths=paths), (times, nodes)


def test_head_on_in_a_corridor_keeps_the_separation_exactly():
    problem, (times, nodes) = _corridor()
    sol = solve(problem, Config(nstep=40), throw=False)
    assert int(sol.status) == 0 and bool(sol.report.passed)
    own = TimedPath(np.asarray(sol.times), np.asarray(sol.positions))
    gap = closest_approach(own, TimedPath(times, nodes), hold=True).distance
    assert gap >= 1.0 - 1e-6
    assert float(sol.report.min_uav_clearance) == pytest.approx(gap - 1.0, abs=1e-9)
    assert np.max(np.abs(np.asarray(sol.positions)[:, 1])) > 0.9  # it moved aside


@pytest.mark.slow  # the fleet tests solve batches with paths in the default run
def test_a_batch_of_separations_solves_under_vmap_and_each_is_kept():
    members = [_corridor(separation=s)[0] for s in (0.6, 1.0, 1.3)]
    res = solve_batch(stack(members), Config(nstep=40),
                      policy=IterationPolicy(chunk_size=4, compact_below=0.0))
    assert np.all(res.converged)
    assert np.all(np.asarray(res.solution.report.min_uav_clearance) >= -1e-6)
    swerve = np.max(np.abs(np.asarray(res.solution.positions)[:, :, 1]), axis=1)
    assert swerve[0] < swerve[1] < swerve[2]  # a larger separation, a wider berth


def test_an_end_point_where_the_other_uav_hovers_is_refused():
    problem, _ = _corridor()
    paths = make_paths([([0.0, 5.0], [[10.0, 3.0, 1.5], [10.0, 0.5, 1.5]])], [1.0])
    with pytest.raises(InvalidProblemError, match="leg.end"):
        solve(problem._replace(paths=paths), Config(nstep=40))


@pytest.mark.parametrize("plans, separation, field", [
    ([([0.0, 1.0], [[0.0, 0.0, 0.0]])], 1.0, r"paths\[0\].nodes"),
    ([([1.0, 0.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])], 1.0, r"paths\[0\].times"),
    ([([0.0, 1.0], [[0.0, 0.0, np.nan], [1.0, 0.0, 0.0]])], 1.0, r"paths\[0\]"),
    ([([0.0, 1.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])], 0.0, r"paths\[0\].separation"),
])
def test_bad_paths_are_refused_by_name(plans, separation, field):
    with pytest.raises(InvalidProblemError, match=field):
        make_paths(plans, separation)


def test_paths_in_float32_give_finite_rows():
    problem, config, x, plans = _random_case(3)
    paths = make_paths(plans, [0.8, 1.1], pad_to=3, dtype="float32")
    p32 = jax.tree_util.tree_map(
        lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a,
        problem._replace(paths=paths))
    lin = jax.jit(stencil.linearize, static_argnums=(2,))(x.astype(jnp.float32), p32, config,
                                                           0.01)
    assert lin["uav"].c.dtype == jnp.float32
    assert all(bool(jnp.all(jnp.isfinite(a))) for a in jax.tree_util.tree_leaves(lin["uav"]))
