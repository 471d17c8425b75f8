"""Derivatives of ``jaxavoid.solve`` by the implicit function theorem, against central finite
differences of re-solves: forward mode, reverse mode under ``vmap``, and NaN where a solve did
not converge."""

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


def test_derivatives_match_finite_differences_of_resolves(caplog):
    problem, config = _case("hall_perpendicular")
    _check_against_differences(problem, config)
    # new values and directions reuse the compiled derivative program and solve
    caplog.set_level(logging.WARNING, logger="jax")
    moved = _shifted(problem, _direction(problem, "weights.b", ()), 0.5)
    with jax.log_compiles():
        _jvp_program(config)(moved, _direction(moved, "limits.v_max", ()))
    assert not [r for r in caplog.records if "Compiling" in r.getMessage()]


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_CASES)
def test_derivatives_match_finite_differences_on_the_paper_cases(name):
    _check_against_differences(*_case(name), keys=SCALARS)


def test_reverse_mode_under_vmap_equals_forward_mode_and_is_nan_unless_converged():
    problems = [_case("hall_perpendicular", b)[0] for b in (1.0, 2.0)]
    config = _case("hall_perpendicular")[1]
    # A safety sphere that covers the whole hall: no plan exists (INFEASIBLE).
    blocked = problems[0]._replace(obstacles=problems[0].obstacles._replace(
        d_safety=problems[0].obstacles.d_safety + 100.0))
    batch = jax.tree_util.tree_map(lambda *v: jnp.stack(v), *problems, blocked)

    def tf_of(p):
        return _outputs(p, config)["tf"]

    grads = jax.jit(jax.vmap(jax.grad(tf_of, allow_int=True)))(batch)
    for member, problem in enumerate(problems):
        for field, index in FIELDS:
            _, tangent = _jvp_program(config)(problem, _direction(problem, field, index))
            leaf = functools.reduce(getattr, field.split("."), grads)
            np.testing.assert_allclose(np.asarray(leaf[member])[index], tangent["tf"],
                                       rtol=1e-5, atol=1e-10, err_msg=f"{field}{index}")
    status = jax.vmap(lambda p: ja.solve(p, config, OPTIONS).status)(batch)
    assert int(status[-1]) == ja.Status.INFEASIBLE
    for keypath, leaf in jax.tree_util.tree_leaves_with_path(grads):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert np.all(np.isnan(np.asarray(leaf[-1]))), _path(keypath)
