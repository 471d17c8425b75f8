"""Safety distances from fitted tracks, and the NLP's :class:`~jaxavoid.problem.Obstacles`.

Safety distance (the paper assigns it "as a function of the size and speed of the object" but
gives no formula). We use

    d = uav_radius + obstacle_radius + margin + speed * reaction_time    (metres)

with defaults ``uav_radius = 0.25 m``, ``margin = 0.15 m`` and ``reaction_time = 0.3 s``: the
two bodies must not touch, a fixed margin absorbs tracking error, and the obstacle may move for
one reaction time before the UAV responds. For the paper's person (radius 0.3 m, 1 m/s) this
gives the paper's 1 m. The prediction's uncertainty can be added as ``k * sigma_pred(t)`` through
:class:`jaxavoid.problem.Obstacles` (``cov`` and ``inflation``, see ``nlp.obstacle_safety``).

Everything here is pure ``jax.numpy`` and jittable.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from ..errors import PerceptionError
from ..problem import Obstacles
from .tracking import TrackFit, predict, track_velocity

FAR = 1.0e6  # metres: where padded obstacle slots sit, as in problem.make_obstacles


class SafetyParams(NamedTuple):
    """Parameters of the safety-distance formula (scalars).

    Attributes:
      uav_radius: UAV body radius, metres (default 0.25).
      margin: fixed extra clearance, metres (default 0.15).
      reaction_time: time the obstacle may keep moving before the UAV reacts, s (default 0.3).
    """

    uav_radius: float = 0.25
    margin: float = 0.15
    reaction_time: float = 0.3


def check_safety_params(params: SafetyParams) -> None:
    """Raises :class:`~jaxavoid.errors.PerceptionError` on a negative or non-finite parameter."""
    for name, value in params._asdict().items():
        v = float(value)
        if not (v >= 0.0 and v < float("inf")):
            raise PerceptionError(f"safety.{name}", value, "must be finite and >= 0")


def safety_distance(obstacle_radius: ArrayLike, speed: ArrayLike,
                    params: SafetyParams = SafetyParams()) -> ArrayLike:
    """``uav_radius + obstacle_radius + margin + speed * reaction_time`` (metres), broadcast."""
    return params.uav_radius + obstacle_radius + params.margin + speed * params.reaction_time


def _speeds(fits: TrackFit, t):
    """Predicted speeds ``(N, K)`` m/s of K stacked tracks at times ``t`` ``(N,)``."""
    return jax.vmap(lambda f: jnp.linalg.norm(track_velocity(f, t), axis=-1), out_axes=1)(fits)


def obstacles_from_tracks(
    fits: TrackFit,
    radius: ArrayLike,
    *,
    mask: ArrayLike | None = None,
    params: SafetyParams = SafetyParams(),
    inflation: ArrayLike = 2.0,
    horizon: ArrayLike = 0.0,
    num_speed_samples: int = 16,
) -> Obstacles:
    """:class:`~jaxavoid.problem.Obstacles` from K stacked track fits (jittable).

    Args:
      fits: :class:`TrackFit` with a leading axis K.
      radius: ``(K,)`` obstacle radii, metres.
      mask: ``(K,)`` bool, True for real obstacles (default all).
      params: safety-distance parameters.
      inflation: ``()`` or ``(K,)`` multiplier k of the prediction's standard deviation; the NLP
        then keeps ``d_safety + k sigma_pred(t)`` (0 disables it; default 2).
      horizon: seconds; ``d_safety`` uses the largest predicted speed over ``[0, horizon]``
        (``num_speed_samples`` points; 0: the speed at t = 0).

    Padded slots (``mask`` False) sit at ``FAR`` with zero covariance, as in ``make_obstacles``.
    """
    coeffs = fits.coeffs
    k, _, d = coeffs.shape
    dtype = coeffs.dtype
    mask = jnp.ones((k,), bool) if mask is None else jnp.asarray(mask, bool)
    grid = jnp.linspace(0.0, 1.0, num_speed_samples, dtype=dtype) * jnp.asarray(horizon, dtype)
    speed = jnp.max(_speeds(fits, grid), axis=0)
    d_safety = safety_distance(jnp.asarray(radius, dtype), speed, params)
    far = jnp.zeros((3, d), dtype).at[:, 0].set(FAR)
    return Obstacles(
        coeffs=jnp.where(mask[:, None, None], coeffs, far[None]),
        d_safety=jnp.where(mask, d_safety, 1.0).astype(dtype),
        cov=jnp.where(mask[:, None, None, None], fits.cov, 0.0),
        inflation=jnp.where(mask, jnp.broadcast_to(jnp.asarray(inflation, dtype), (k,)), 0.0),
        mask=mask,
    )


def safety_profile(fits: TrackFit, radius: ArrayLike, t: ArrayLike, *,
                   params: SafetyParams = SafetyParams(), inflation: float = 2.0) -> jax.Array:
    """Per-step safety distance ``(N, K)`` metres of K stacked tracks at times ``t`` ``(N,)``.

    ``d_k(t) = uav_radius + r_k + margin + |v_k(t)| reaction_time + inflation * sigma_k(t)``:
    the formula with the predicted speed at each time instead of its maximum.
    """
    t = jnp.asarray(t, fits.coeffs.dtype)
    speed = _speeds(fits, t)
    sigma = jax.vmap(lambda f: predict(f, t)[1], out_axes=1)(fits)
    return safety_distance(jnp.asarray(radius)[None], speed, params) + inflation * sigma
