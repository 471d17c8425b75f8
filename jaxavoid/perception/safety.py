"""Safety distances from fitted tracks, and conflict detection on the scheduled leg.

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

from ..nlp.model import obstacle_positions, obstacle_safety
from ..problem import Leg, Obstacles
from .motion import perception_error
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
            raise perception_error(f"safety.{name}", value, "must be finite and >= 0")


def safety_distance(obstacle_radius, speed, params: SafetyParams = SafetyParams()):
    """``uav_radius + obstacle_radius + margin + speed * reaction_time`` (metres), broadcast."""
    return params.uav_radius + obstacle_radius + params.margin + speed * params.reaction_time


def _speeds(fits: TrackFit, t):
    """Predicted speeds ``(N, K)`` m/s of K stacked tracks at times ``t`` ``(N,)``."""
    return jax.vmap(lambda f: jnp.linalg.norm(track_velocity(f, t), axis=-1), out_axes=1)(fits)


def obstacles_from_tracks(
    fits: TrackFit,
    radius,
    *,
    mask=None,
    params: SafetyParams = SafetyParams(),
    inflation=2.0,
    horizon=0.0,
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


def safety_profile(fits: TrackFit, radius, t, *, params: SafetyParams = SafetyParams(),
                   inflation=2.0):
    """Per-step safety distance ``(N, K)`` metres of K stacked tracks at times ``t`` ``(N,)``.

    ``d_k(t) = uav_radius + r_k + margin + |v_k(t)| reaction_time + inflation * sigma_k(t)``:
    the formula with the predicted speed at each time instead of its maximum.
    """
    t = jnp.asarray(t, fits.coeffs.dtype)
    speed = _speeds(fits, t)
    sigma = jax.vmap(lambda f: predict(f, t)[1], out_axes=1)(fits)
    return safety_distance(jnp.asarray(radius)[None], speed, params) + inflation * sigma


# ----------------------------------------------------------------------------- conflicts


class Conflict(NamedTuple):
    """Closest predicted approach of the scheduled leg to K obstacles.

    Attributes:
      conflict: ``()`` bool, True when some margin is negative (a maneuver is needed).
      obstacle: ``()`` int32 index of the obstacle with the smallest margin (-1: none active).
      time: ``()`` seconds, when that smallest margin occurs.
      uav_position, obstacle_position: ``(3,)`` metres, at that time.
      distance: ``()`` centre distance there, metres.
      safety: ``()`` safety distance there (``d_safety + inflation sigma``), metres.
      margin: ``()`` ``distance - safety``, metres (inf when no obstacle is active).
      entry_time: ``()`` first time the margin of any obstacle drops below 0, s (NaN if never).
      margins: ``(K,)`` smallest margin per obstacle, metres (inf for masked slots).
      times: ``(K,)`` time of each obstacle's smallest margin, seconds.
    """

    conflict: jnp.ndarray
    obstacle: jnp.ndarray
    time: jnp.ndarray
    uav_position: jnp.ndarray
    obstacle_position: jnp.ndarray
    distance: jnp.ndarray
    safety: jnp.ndarray
    margin: jnp.ndarray
    entry_time: jnp.ndarray
    margins: jnp.ndarray
    times: jnp.ndarray


def scheduled_position(leg: Leg, t):
    """UAV on the scheduled leg (straight, constant speed) at times ``t (N,)``: ``(N, 3)`` metres."""
    s = jnp.clip(t / leg.tf_sched, 0.0, 1.0)[:, None]
    return leg.start[None] + s * (leg.end - leg.start)[None]


def _margins(leg: Leg, obstacles: Obstacles, t):
    """``|p(t) - o_k(t)| - d_k(t)``, ``(N, K)`` metres; inf for masked obstacles."""
    gap = scheduled_position(leg, t)[:, None, :] - obstacle_positions(obstacles, t)
    m = jnp.linalg.norm(gap, axis=-1) - obstacle_safety(obstacles, t)
    return jnp.where(obstacles.mask[None], m, jnp.inf)


_GOLDEN = 0.6180339887498949


def _golden_min(f, a, b, steps):
    """Minimiser of a scalar ``f`` on ``[a, b]`` by golden-section search (fixed ``steps``)."""

    def body(_, ab):
        a, b = ab
        c = b - _GOLDEN * (b - a)
        d = a + _GOLDEN * (b - a)
        left = f(c) <= f(d)
        return jnp.where(left, a, c), jnp.where(left, d, b)

    a, b = jax.lax.fori_loop(0, steps, body, (a, b))
    return 0.5 * (a + b)


def _bisect_root(f, a, b, steps):
    """Point where ``f`` turns negative in ``[a, b]`` (``f(a) >= 0 > f(b)``), by bisection."""

    def body(_, ab):
        a, b = ab
        mid = 0.5 * (a + b)
        neg = f(mid) < 0
        return jnp.where(neg, a, mid), jnp.where(neg, mid, b)

    _, b = jax.lax.fori_loop(0, steps, body, (a, b))
    return b


def detect_conflict(leg: Leg, obstacles: Obstacles, *, num_samples: int = 257,
                    refine_steps: int = 40, horizon=None) -> Conflict:
    """Does the scheduled leg come closer than the safety distance to a predicted obstacle?

    The margin ``|p(t) - o_k(t)| - d_k(t)`` (``d_k`` with the uncertainty inflation of
    ``obstacles``) is sampled at ``num_samples`` times over ``[0, horizon]`` (default
    ``leg.tf_sched``), and each obstacle's smallest sample is refined by golden-section search
    on the two neighbouring intervals, so a dip between samples is found to ~1e-8 of the
    interval. The entry time is refined by bisection. Jittable; ``num_samples`` and
    ``refine_steps`` are static.
    """
    dtype = leg.start.dtype
    horizon = leg.tf_sched if horizon is None else jnp.asarray(horizon, dtype)
    t = jnp.linspace(0.0, 1.0, num_samples, dtype=dtype) * horizon
    m = _margins(leg, obstacles, t)  # (N, K)
    k = m.shape[1]
    idx = jnp.argmin(m, axis=0)
    lo = t[jnp.maximum(idx - 1, 0)]
    hi = t[jnp.minimum(idx + 1, num_samples - 1)]

    def refine(j, a, b, i):
        f = lambda s: _margins(leg, obstacles, jnp.reshape(s, (1,)))[0, j]  # noqa: E731
        s = _golden_min(f, a, b, refine_steps)
        return jnp.where(f(s) < m[i, j], s, t[i])

    times = jax.vmap(refine)(jnp.arange(k), lo, hi, idx)
    margins = jax.vmap(lambda j, s: _margins(leg, obstacles, s[None])[0, j])(jnp.arange(k), times)
    margins = jnp.where(obstacles.mask, margins, jnp.inf)
    worst = jnp.argmin(margins).astype(jnp.int32)
    t_star = times[worst]
    p = scheduled_position(leg, t_star[None])[0]
    o = obstacle_positions(obstacles, t_star[None])[0, worst]
    safety = obstacle_safety(obstacles, t_star[None])[0, worst]
    conflict = margins[worst] < 0

    g = lambda s: jnp.min(_margins(leg, obstacles, jnp.reshape(s, (1,)))[0])  # noqa: E731
    neg = jnp.min(m, axis=1) < 0
    found = jnp.any(neg)
    first = jnp.argmax(neg)
    a = jnp.where(found, t[jnp.maximum(first - 1, 0)], lo[worst])
    b = jnp.where(found, t[first], t_star)
    entry = jnp.where(found & (first == 0), t[0], _bisect_root(g, a, b, refine_steps))
    active = jnp.any(obstacles.mask)
    return Conflict(
        conflict=conflict & active,
        obstacle=jnp.where(active, worst, -1).astype(jnp.int32),
        time=t_star,
        uav_position=p,
        obstacle_position=o,
        distance=jnp.linalg.norm(p - o),
        safety=safety,
        margin=margins[worst],
        entry_time=jnp.where(conflict & active, entry, jnp.nan),
        margins=margins,
        times=times,
    )
