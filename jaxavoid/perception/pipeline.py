"""Perception pipeline (paper section 2.2.2): sense obstacles, fit tracks, build ``Obstacles``.

The pieces live in small modules, re-exported here:

* :mod:`jaxavoid.motion`: ground-truth obstacle motion (piecewise polynomials);
* :mod:`jaxavoid.sensor`: noisy, gappy, range-limited samples over a window before t = 0;
* :mod:`jaxavoid.tracking`: polynomial track fit with order test and outlier rejection;
* :mod:`jaxavoid.safety`: safety distance, ``Obstacles`` from tracks, conflict detection.

The functions below are the checked host-side entry points: they validate concrete input,
raising :class:`~jaxavoid.errors.PerceptionError` naming the field and value, then call the
pure jitted cores (which can also be used directly under ``jit``/``vmap``).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..problem import Leg, Obstacles
from .motion import Motion, motion_from_spec, perception_error, stack_motions
from .safety import (
    Conflict,
    SafetyParams,
    check_safety_params,
    detect_conflict,
    obstacles_from_tracks,
    safety_distance,
    safety_profile,
    scheduled_position,
)
from .sensor import Samples, SensorModel, make_sensor, sample_times, sense, simulate
from .tracking import RULES, TrackFit, check_fit_input, fit_samples, fit_track, predict

__all__ = [
    "Conflict", "Motion", "Perception", "RULES", "SafetyParams", "Samples", "SensorModel",
    "TrackFit", "detect_conflict", "find_conflict", "fit_samples", "fit_track", "make_sensor",
    "motion_from_spec", "obstacles_from_tracks", "perceive", "predict", "safety_distance",
    "safety_profile", "sample_times", "scenario_perception", "scheduled_position", "sense",
    "simulate", "stack_motions",
]


class Perception(NamedTuple):
    """Result of :func:`perceive`: the NLP's obstacles, the K track fits and the K sample sets."""

    obstacles: Obstacles
    fits: TrackFit
    samples: Samples


_detect_jit = jax.jit(detect_conflict, static_argnames=("num_samples", "refine_steps"))


def find_conflict(leg: Leg, obstacles: Obstacles, *, num_samples: int = 257, horizon=None
                  ) -> Conflict:
    """Checked, jitted :func:`~jaxavoid.safety.detect_conflict` (host)."""
    tf = float(np.asarray(leg.tf_sched))
    if not tf > 0 or not np.isfinite(tf):
        raise perception_error("leg.tf_sched", tf, "must be finite and > 0 (seconds)")
    if not isinstance(num_samples, int) or num_samples < 3:
        raise perception_error("conflict.num_samples", num_samples, "must be an integer >= 3")
    if horizon is not None and not float(horizon) > 0:
        raise perception_error("conflict.horizon", horizon, "must be > 0 (seconds)")
    coeffs = np.asarray(obstacles.coeffs)[np.asarray(obstacles.mask)]
    if not np.all(np.isfinite(coeffs)):
        raise perception_error("obstacles.coeffs", "non-finite", "must be finite")
    return _detect_jit(leg, obstacles, num_samples=num_samples, horizon=horizon)


@jax.jit
def _sense_batch(keys, motions, times, sensor, uav):
    return jax.vmap(lambda k, m: sense(k, m, times, sensor, uav))(keys, motions)


@partial(jax.jit, static_argnames=("fit_options",))
def _fit_and_build(samples, sigma, radius, params, inflation, horizon, fit_options):
    opts = dict(fit_options)
    alpha, reject = opts.pop("alpha"), opts.pop("reject")
    fits = jax.vmap(
        lambda s: fit_track(s.times, s.positions, s.valid, sigma, alpha=alpha, reject=reject,
                            **opts)
    )(samples)
    obstacles = obstacles_from_tracks(fits, radius, params=params, inflation=inflation,
                                      horizon=horizon)
    return obstacles, fits


def perceive(
    key,
    motions: Motion,
    radius,
    *,
    rate_hz=10.0,
    window_s=2.0,
    end_time=0.0,
    sensor: SensorModel | None = None,
    uav_position=None,
    params: SafetyParams = SafetyParams(),
    inflation=2.0,
    horizon=0.0,
    d_safety=None,
    **fit_options,
) -> Perception:
    """Senses K obstacles, fits their tracks and builds :class:`Obstacles` (checked, jitted).

    Args:
      key: PRNG key (split into one key per obstacle).
      motions: K stacked true motions (see :func:`stack_motions`).
      radius: ``(K,)`` obstacle radii, metres.
      rate_hz, window_s, end_time: sampling rate (Hz), window length and end (seconds).
      sensor: sensor model (default ``make_sensor()``: sigma 0.05 m); the fit uses its sigma.
      uav_position: ``(3,)`` or ``(M, 3)`` UAV position during the window (range origin), or
        None for unlimited range.
      params, inflation, horizon: safety distance (see ``obstacles_from_tracks``).
      d_safety: optional ``(K,)`` safety distances replacing the formula's, metres.
      fit_options: ``max_order``, ``rule``, ``alpha``, ``robust``, ``reject``, ``min_dof``,
        ``lookahead`` of :func:`fit_track`.

    Raises:
      PerceptionError: bad settings, or a track with too few usable samples.
    """
    dtype = motions.coeffs.dtype
    if motions.coeffs.ndim != 4:
        raise perception_error("motions", motions.coeffs.shape,
                               "must be stacked: coeffs (K, S, 3, D)")
    k = motions.coeffs.shape[0]
    times = sample_times(rate_hz, window_s, end_time, dtype=dtype)
    sensor = make_sensor(dtype=dtype) if sensor is None else sensor
    uav = np.zeros(3) if uav_position is None else np.asarray(uav_position, dtype=float)
    if uav_position is None:
        sensor = sensor._replace(range_m=jnp.asarray(jnp.inf, dtype))
    if uav.shape not in ((3,), (times.shape[0], 3)) or not np.all(np.isfinite(uav)):
        raise perception_error("uav_position", uav_position,
                               f"must be finite with shape (3,) or ({times.shape[0]}, 3)")
    radius = np.asarray(radius, dtype=float).reshape(-1)
    if radius.shape != (k,) or not np.all(np.isfinite(radius) & (radius >= 0)):
        raise perception_error("radius", radius.tolist(), f"needs {k} finite values >= 0 (metres)")
    check_safety_params(SafetyParams(*params))
    options = dict(max_order=2, rule="lrt", alpha=0.01, robust=True, reject=5.0, min_dof=3,
                   lookahead=2)
    unknown = set(fit_options) - set(options)
    if unknown:
        raise perception_error("fit_options", sorted(unknown),
                               f"unknown; expected {sorted(options)}")
    options.update(fit_options)
    sigma = np.asarray(sensor.sigma)
    checks = {n: v for n, v in options.items() if n != "robust"}
    blank = Samples(times, jnp.zeros(times.shape + (3,), dtype), jnp.ones(times.shape, bool))
    check_fit_input(blank, sigma, **checks)  # settings, before anything is traced
    uav = jnp.asarray(uav, dtype)
    samples = _sense_batch(jax.random.split(key, k), motions, times, sensor, uav)
    check_fit_input(samples, sigma, **checks)  # enough usable samples in every track
    obstacles, fits = _fit_and_build(
        samples, jnp.asarray(sigma, dtype), jnp.asarray(radius, dtype),
        SafetyParams(*(jnp.asarray(p, dtype) for p in params)), jnp.asarray(inflation, dtype),
        jnp.asarray(horizon, dtype), tuple(sorted(options.items())),
    )
    out = Perception(obstacles, fits, samples)
    if d_safety is not None:
        d = jnp.asarray(np.asarray(d_safety, dtype=float).reshape(k), dtype)
        out = out._replace(obstacles=out.obstacles._replace(d_safety=d))
    return out


def scenario_perception(key, scenario, *, inflation=2.0, params: SafetyParams = SafetyParams(),
                        use_spec_d_safety=False, dtype="float64", **fit_options) -> Perception:
    """:func:`perceive` on a :class:`~jaxavoid.scenario.Scenario`'s obstacles and sensing settings.

    The UAV flies ``leg.start + v_start * t`` during the window (hovers when ``v_start`` is
    unset); the horizon of the safety distance's speed is ``tf_sched``. With
    ``use_spec_d_safety`` each obstacle keeps its file's ``d_safety`` instead of the formula's.
    """
    specs = scenario.obstacles
    if not specs:
        raise perception_error("scenario.obstacles", [], "the scenario has no obstacle to sense")
    size = max(1 + len(o.changes) for o in specs)
    motions = stack_motions([motion_from_spec(o, max_segments=size, dtype=dtype) for o in specs])
    sens = scenario.sensing
    times = np.asarray(sample_times(sens.rate_hz, sens.window_s))
    v0 = np.zeros(3) if scenario.v_start is None else np.asarray(scenario.v_start, dtype=float)
    uav = np.asarray(scenario.start, dtype=float)[None] + times[:, None] * v0[None]
    return perceive(
        key, motions, [o.radius for o in specs], rate_hz=sens.rate_hz, window_s=sens.window_s,
        sensor=make_sensor(sens.sigma, range_m=sens.range_m, dtype=dtype), uav_position=uav,
        params=params, inflation=inflation, horizon=scenario.tf_sched,
        d_safety=[o.d_safety for o in specs] if use_spec_d_safety else None, **fit_options,
    )
