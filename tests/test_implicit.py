"""Derivatives of ``jaxavoid.solve`` by the implicit function theorem, against central finite
differences of re-solves: reverse mode under ``vmap`` with NaN where a solve did not converge
(default run); forward mode, the six paper cases and forward against reverse (``-m slow``)."""

from __future__ import annotations

import functools
import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxavoid as ja
from jaxavoid.world.scenario import PAPER_CASES

NSTEP = 25
# Tight enough that a finite difference of re-solves resolves 1e-4 relative: KKT error 1e-9
# (mti_vertical stalls just above 1e-9, so a short acceptable-level exit at 3e-9).
OPTIONS = ja.SolverOptions(tol=1e-9, acceptable_tol=3e-9, acceptable_iter=3)
STEP = 1e-4  # 1e-5 is within the re-solves' own noise on mti_vertical (KKT error 2e-9)
# (field path, index): weights, limits, leg, obstacle track and safety, prisms and height band.
FIELDS = [
    ("weights.a", ()), ("weights.b", ()), ("limits.v_max", ()), ("limits.a_max", ()),
    ("leg.tf_sched", ()), ("leg.end", (0,)), ("leg.start", (1,)),
    ("obstacles.d_safety", (0,)), ("obstacles.coeffs", (0, 0, 0)),
    ("obstacles.coeffs", (0, 1, 1)), ("room.clearance", ()), ("room.h_max", ()),
    ("room.centers", (0, 1)), ("room.halves", (0, 0)),
]


def _outputs(problem, config, options=OPTIONS):
    sol = ja.solve(problem, config, options)
    return {"tf": sol.tf, "objective": sol.objective, "positions": sol.positions}


def _path(keypath) -> str:
    return jax.tree_util.keystr(keypath, simple=True, separator=".")


def _direction(problem, field, index):
    """A tangent of ``problem``: 1 at ``field[index]``, 0 elsewhere (float0 for bool fields)."""

    def leaf(keypath, value):
        value = jnp.asarray(value)
        if not jnp.issubdtype(value.dtype, jnp.floating):
            return np.zeros(value.shape, jax.dtypes.float0)
        zero = jnp.zeros_like(value)
        return zero.at[index].set(1.0) if _path(keypath) == field else zero

    return jax.tree_util.tree_map_with_path(leaf, problem)


def _shifted(problem, direction, h):
    return jax.tree_util.tree_map(
        lambda v, d: v + h * d if d.dtype != jax.dtypes.float0 else v, problem, direction)


@functools.cache
def _jvp_program(config, options=OPTIONS):
    return jax.jit(lambda p, d: jax.jvp(lambda q: _outputs(q, config, options), (p,), (d,)))


def _case(name, b=1.0):
    scenario = ja.load_scenario(name)
    return scenario.problem(a=1.0, b=b), scenario.config(NSTEP)


# Relative tolerance per output: the scalars to 1e-4; the points, whose differences carry the
# re-solves' own error in every coordinate, to 1e-3 in norm. On the MTI cases the points'
# differences disagree by up to 7e-3: their spacing along the path is left free by the cost
# (only the proximal term of the solver picks it), so only tf and the objective are compared.
RTOL = {"tf": 1e-4, "objective": 1e-4, "positions": 1e-3}
SCALARS = ("tf", "objective")
# Absolute floor, output units per input unit: a difference of re-solves that stop at a KKT error
# of 1e-9 is noisy at this level (mti_vertical's d tf / d tf_sched: 1.3e-7 against -1.4e-6).
NOISE = 1e-5


def _check_against_differences(problem, config, keys=tuple(RTOL)):
    assert int(ja.solve(problem, config, OPTIONS).status) == ja.Status.CONVERGED
    for field, index in FIELDS:
        direction = _direction(problem, field, index)
        _, tangent = _jvp_program(config)(problem, direction)
        plus = _outputs(_shifted(problem, direction, STEP), config)
        minus = _outputs(_shifted(problem, direction, -STEP), config)
        for key in keys:
            rtol = RTOL[key]
            fd = (np.asarray(plus[key]) - np.asarray(minus[key])) / (2 * STEP)
            got = np.asarray(tangent[key])
            err = np.linalg.norm(got - fd)
            assert err <= rtol * np.linalg.norm(fd) + NOISE, (field, index, key, got, fd)


def _blocked(problem):
    """A safety sphere that covers the whole hall: no plan exists (INFEASIBLE)."""
    return problem._replace(obstacles=problem.obstacles._replace(
        d_safety=problem.obstacles.d_safety + 100.0))


def _stack(*problems):
    return jax.tree_util.tree_map(lambda *v: jnp.stack(v), *problems)


def test_reverse_mode_under_vmap_matches_differences_and_is_nan_unless_converged(caplog):
    problem, config = _case("hall_perpendicular")
    paths = [_path(k) for k, _ in jax.tree_util.tree_leaves_with_path(problem)]
    leaves, treedef = jax.tree_util.tree_flatten(problem)
    floating = [jnp.issubdtype(v.dtype, jnp.floating) for v in leaves]

    def scalars(p):
        out = _outputs(p, config)
        return jnp.stack([out["tf"], out["objective"]])

    def of_floats(floats, fixed):
        # jacrev with allow_int under vmap fails inside JAX (float0 with a batch axis), so the
        # bool leaves are held apart
        floats, fixed = iter(floats), iter(fixed)
        return scalars(treedef.unflatten([next(floats) if f else next(fixed) for f in floating]))

    program = jax.jit(jax.vmap(jax.jacrev(of_floats)))

    def jacobian(*members):
        batch = jax.tree_util.tree_leaves(_stack(*members))
        out = iter(program([v for v, f in zip(batch, floating) if f],
                           [v for v, f in zip(batch, floating) if not f]))
        return {name: next(out) for name, f in zip(paths, floating) if f}

    jac = jacobian(problem, _blocked(problem))
    assert int(ja.solve(problem, config, OPTIONS).status) == ja.Status.CONVERGED
    for field, index in FIELDS:
        direction = _direction(problem, field, index)
        fd = (np.asarray(scalars(_shifted(problem, direction, STEP)))
              - np.asarray(scalars(_shifted(problem, direction, -STEP)))) / (2 * STEP)
        got = np.asarray(jac[field])[(0, slice(None)) + index]
        np.testing.assert_allclose(got, fd, rtol=1e-4, atol=NOISE, err_msg=f"{field}{index}")
    assert int(ja.solve(_blocked(problem), config, OPTIONS).status) == ja.Status.INFEASIBLE
    for name, leaf in jac.items():
        assert np.all(np.isnan(np.asarray(leaf[1]))), name
    # new values reuse the compiled derivative program
    caplog.set_level(logging.WARNING, logger="jax")
    moved = _shifted(problem, _direction(problem, "weights.b", ()), 0.5)
    with jax.log_compiles():
        jacobian(moved, _blocked(moved))
    assert not [r for r in caplog.records if "Compiling" in r.getMessage()]


@pytest.mark.slow
def test_forward_mode_matches_finite_differences_of_resolves():
    _check_against_differences(*_case("hall_perpendicular"))


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_CASES)
def test_derivatives_match_finite_differences_on_the_paper_cases(name):
    _check_against_differences(*_case(name), keys=SCALARS)


@pytest.mark.slow
def test_reverse_mode_under_vmap_equals_forward_mode():
    problems = [_case("hall_perpendicular", b)[0] for b in (1.0, 2.0)]
    config = _case("hall_perpendicular")[1]
    batch = _stack(*problems)

    def tf_of(p):
        return _outputs(p, config)["tf"]

    grads = jax.jit(jax.vmap(jax.grad(tf_of, allow_int=True)))(batch)
    for member, problem in enumerate(problems):
        for field, index in FIELDS:
            _, tangent = _jvp_program(config)(problem, _direction(problem, field, index))
            leaf = functools.reduce(getattr, field.split("."), grads)
            np.testing.assert_allclose(np.asarray(leaf[member])[index], tangent["tf"],
                                       rtol=1e-5, atol=1e-10, err_msg=f"{field}{index}")
