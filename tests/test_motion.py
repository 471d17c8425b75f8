"""Ground-truth obstacle motion: constructors, agreement with the numpy reference, jit/vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from jaxavoid.errors import PerceptionError
from jaxavoid.perception import motion as mo
from jaxavoid.world.scenario import MotionChange, ObstacleSpec, paper_scenarios

T = np.linspace(-3.0, 10.0, 131)
_position = jax.jit(mo.position)
_velocity = jax.jit(mo.velocity)


def test_basic_motions():
    p0, v0, a = np.array([1.0, 2.0, 3.0]), np.array([0.5, -1.0, 0.0]), np.array([0.0, 0.3, 0.0])
    t = jnp.asarray(T)
    np.testing.assert_allclose(_position(mo.static(p0), t), np.broadcast_to(p0, (len(T), 3)))
    np.testing.assert_allclose(_position(mo.constant_velocity(p0, v0), t), p0 + v0 * T[:, None])
    ca = mo.constant_acceleration(p0, v0, a)
    np.testing.assert_allclose(_position(ca, t), p0 + v0 * T[:, None] + 0.5 * a * T[:, None] ** 2)
    np.testing.assert_allclose(_velocity(ca, t), v0 + a * T[:, None], atol=1e-12)
    cubic = mo.polynomial([[0, 0, 0, 1.0], [1, 0, 0, 0], [0, 1, 0, 0]])
    assert cubic.coeffs.shape == (1, 3, 4)
    np.testing.assert_allclose(_position(cubic, t)[:, 0], T**3)


def test_walk_stop_turn():
    """Walks east, stops at t = 1, turns north at t = 3: continuous position, set velocities."""
    m = mo.kinematic([0, 0, 1], [1, 0, 0], changes=[(1.0, (0, 0, 0), (0, 0, 0)),
                                                   (3.0, (0, 1, 0), (0, 0, 0))])
    p = np.asarray(_position(m, jnp.array([-1.0, 0.5, 1.0, 2.0, 3.0, 5.0])))
    np.testing.assert_allclose(p[:, :2], [[-1, 0], [0.5, 0], [1, 0], [1, 0], [1, 0], [1, 2]])
    v = np.asarray(_velocity(m, jnp.array([0.5, 2.0, 4.0])))
    np.testing.assert_allclose(v, [[1, 0, 0], [0, 0, 0], [0, 1, 0]])


def test_padding_scalar_time_vmap_and_float32():
    m = mo.kinematic([0, 0, 0], [1, 0, 0], changes=[(2.0, (0, 0, 0), (0, 0, 0))], max_segments=4)
    assert m.breaks.shape == (4,) and m.coeffs.shape == (4, 3, 3)
    assert float(mo.position(m, 5.0)[0]) == pytest.approx(2.0)  # padding never selected
    other = mo.constant_velocity([0, 1, 0], [0, 0, 1], max_segments=4)
    both = mo.stack_motions([m, other])
    out = jax.vmap(mo.position, in_axes=(0, None))(both, jnp.asarray(T))
    np.testing.assert_allclose(out[1], _position(other, jnp.asarray(T)))
    per_t = jax.vmap(lambda t: mo.position(m, t))(jnp.asarray(T))
    np.testing.assert_allclose(per_t, _position(m, jnp.asarray(T)))
    m32 = mo.kinematic([0, 0, 0], [1, 0, 0], changes=[(2.0, (0, 0, 0), (0, 0, 0))], dtype="float32")
    p32 = mo.position(m32, jnp.asarray(T, jnp.float32))
    assert p32.dtype == jnp.float32
    np.testing.assert_allclose(p32, _position(m, jnp.asarray(T))[:, :], atol=1e-5)


def test_bad_construction():
    with pytest.raises(PerceptionError, match="motion.breaks"):
        mo.piecewise([(0.0, np.zeros((3, 1))), (2.0, np.zeros((3, 1))), (1.0, np.zeros((3, 1)))])
    with pytest.raises(PerceptionError, match="motion.max_segments"):
        mo.kinematic([0, 0, 0], [0, 0, 0], changes=[(1.0, (0, 0, 0), (0, 0, 0))], max_segments=1)
    with pytest.raises(PerceptionError, match="motion.segments"):
        mo.piecewise([])


def test_paper_scenarios_agree_with_reference():
    for scenario in paper_scenarios():
        for spec in scenario.obstacles:
            m = mo.motion_from_spec(spec)
            np.testing.assert_allclose(_position(m, jnp.asarray(T)), spec.position(T), atol=1e-12)


vec = st.lists(st.floats(-3, 3, allow_nan=False), min_size=3, max_size=3)


@settings(max_examples=40, deadline=None)
@given(
    p=vec, v=vec, a=vec,
    changes=st.lists(st.tuples(st.floats(-2.5, 8.0), vec, vec), max_size=3),
)
def test_motion_from_spec_matches_numpy_reference(p, v, a, changes):
    changes = sorted(changes, key=lambda c: c[0])
    spec = ObstacleSpec(
        name="h",
        coeffs=tuple(zip(p, v, (0.5 * x for x in a))),
        changes=tuple(MotionChange(time=t, velocity=tuple(cv), acceleration=tuple(ca))
                      for t, cv, ca in changes),
    )
    m = mo.motion_from_spec(spec, max_segments=4)
    np.testing.assert_allclose(_position(m, jnp.asarray(T)), spec.position(T), rtol=1e-9, atol=1e-9)
