"""Derivatives of ``jaxavoid.solve`` by the implicit function theorem, against central finite
differences of re-solves: forward mode, reverse mode under ``vmap``, and NaN where a solve did
not converge."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxavoid as ja
from jaxavoid.world.scenario import PAPER_CASES

NSTEP = 25
# Tight enough that a finite difference of re-solves resolves 1e-4 relative: no acceptable-level
# exit, KKT error 1e-10.
OPTIONS = ja.SolverOptions(tol=1e-10, acceptable_tol=1e-10)
STEP = 1e-5
# (field path, index): weights, limits, leg, obstacle track and safety, prisms and height band.
FIELDS = [
    ("weights.a", ()), ("weights.b", ()), ("limits.v_max", ()), ("limits.a_max", ()),
    ("leg.tf_sched", ()), ("leg.end", (0,)), ("leg.start", (1,)),
    ("obstacles.d_safety", (0,)), ("obstacles.coeffs", (0, 0, 0)),
    ("obstacles.coeffs", (0, 1, 1)), ("room.clearance", ()), ("room.h_max", ()),
    ("room.centers", (0, 1)), ("room.halves", (0, 0)),
]


def _outputs(problem, options=OPTIONS):
    sol = ja.solve(problem, ja.Config(nstep=NSTEP), options)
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
def _jvp_program(options=OPTIONS):
    return jax.jit(lambda p, d: jax.jvp(lambda q: _outputs(q, options), (p,), (d,)))


def _problem(name, b=1.0):
    return ja.load_scenario(name).problem(a=1.0, b=b)


def _check_against_differences(problem):
    base = _outputs(problem)
    assert int(ja.solve(problem, ja.Config(nstep=NSTEP), OPTIONS).status) == ja.Status.CONVERGED
    for field, index in FIELDS:
        direction = _direction(problem, field, index)
        _, tangent = _jvp_program()(problem, direction)
        plus = _outputs(_shifted(problem, direction, STEP))
        minus = _outputs(_shifted(problem, direction, -STEP))
        for key in base:
            fd = (np.asarray(plus[key]) - np.asarray(minus[key])) / (2 * STEP)
            got = np.asarray(tangent[key])
            err = np.linalg.norm(got - fd)
            assert err <= 1e-4 * np.linalg.norm(fd) + 1e-6, (field, index, key, got, fd)


def test_derivatives_match_finite_differences_of_resolves():
    _check_against_differences(_problem("hall_perpendicular"))


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER_CASES)
def test_derivatives_match_finite_differences_on_the_paper_cases(name):
    _check_against_differences(_problem(name))


def test_reverse_mode_under_vmap_equals_forward_mode_and_is_nan_unless_converged():
    problems = [_problem("hall_perpendicular", b) for b in (1.0, 2.0)]
    # A safety sphere that covers the whole hall: no plan exists (INFEASIBLE).
    blocked = problems[0]._replace(obstacles=problems[0].obstacles._replace(
        d_safety=problems[0].obstacles.d_safety + 100.0))
    batch = jax.tree_util.tree_map(lambda *v: jnp.stack(v), *problems, blocked)

    def tf_of(p):
        return _outputs(p)["tf"]

    grads = jax.jit(jax.vmap(jax.grad(tf_of, allow_int=True)))(batch)
    for member, problem in enumerate(problems):
        for field, index in FIELDS:
            _, tangent = _jvp_program()(problem, _direction(problem, field, index))
            leaf = functools.reduce(getattr, field.split("."), grads)
            np.testing.assert_allclose(np.asarray(leaf[member])[index], tangent["tf"],
                                       rtol=1e-6, atol=1e-10, err_msg=f"{field}{index}")
    status = jax.vmap(lambda p: ja.solve(p, ja.Config(nstep=NSTEP), OPTIONS).status)(batch)
    assert int(status[-1]) == ja.Status.INFEASIBLE
    for keypath, leaf in jax.tree_util.tree_leaves_with_path(grads):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert np.all(np.isnan(np.asarray(leaf[-1]))), _path(keypath)
