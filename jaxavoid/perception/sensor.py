"""Simulated onboard sensor: noisy, gappy, range-limited samples of an obstacle's centre.

Samples are taken at ``rate_hz`` over a window of ``window_s`` seconds that ends at maneuver time
``end_time`` (0 by default: the window lies just before the maneuver). The window holds
``M = floor(window_s * rate_hz) + 1`` samples at ``end_time - (M - 1 - j) / rate_hz``, so it
includes both its ends when ``window_s * rate_hz`` is an integer (21 samples at 10 Hz for 2 s).

Each sample is the true centre plus Gaussian noise of standard deviation ``sigma`` per axis. A
sample is dropped with probability ``dropout_prob``, or lost when the true centre is farther
than ``range_m`` from the UAV. With probability ``outlier_prob`` a kept sample is displaced by
``outlier_magnitude`` metres in a uniformly random direction (a spurious detection). Dropped
samples have ``valid`` False and NaN positions. The noise, outlier direction, outlier and
dropout draws are separate columns of one ``(M, 8)`` standard-normal draw (uniforms as
``Phi(z)``), so switching outliers or dropouts on keeps the Gaussian noise unchanged.

:func:`sense` is the pure, jittable core (``vmap`` it over keys for Monte Carlo);
:func:`simulate` checks its input on the host first.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr
from jax.typing import ArrayLike

from ..errors import PerceptionError
from .motion import Motion, position


class Samples(NamedTuple):
    """Sensor samples of one obstacle (any leading batch axes allowed).

    Attributes:
      times: ``(M,)`` maneuver times, seconds.
      positions: ``(M, 3)`` measured centres, metres; NaN where ``valid`` is False.
      valid: ``(M,)`` bool, True for samples the sensor delivered.
    """

    times: jnp.ndarray
    positions: jnp.ndarray
    valid: jnp.ndarray


class SensorModel(NamedTuple):
    """Dynamic sensor parameters (arrays, so a batch of sensors can be vmapped).

    Attributes:
      sigma: ``(3,)`` noise standard deviation per axis, metres.
      dropout_prob: ``()`` probability that a sample is lost.
      outlier_prob: ``()`` probability that a kept sample is an outlier.
      outlier_magnitude: ``()`` displacement of an outlier, metres.
      range_m: ``()`` sensor range from the UAV, metres (``inf`` for unlimited).
    """

    sigma: jnp.ndarray
    dropout_prob: jnp.ndarray
    outlier_prob: jnp.ndarray
    outlier_magnitude: jnp.ndarray
    range_m: jnp.ndarray


def _finite(field, value):
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise PerceptionError(field, value, "must be finite")
    return arr


def make_sensor(
    sigma: ArrayLike = 0.05,
    *,
    dropout_prob: float = 0.0,
    outlier_prob: float = 0.0,
    outlier_magnitude: float = 1.0,
    range_m: float = math.inf,
    dtype: str = "float64",
) -> SensorModel:
    """Checked :class:`SensorModel`; ``sigma`` is a scalar or ``(3,)`` (metres, > 0)."""
    s = _finite("sensor.sigma", sigma)
    if s.size not in (1, 3) or np.any(s <= 0):
        raise PerceptionError("sensor.sigma", sigma, "must be > 0 (metres), a scalar or 3 values")
    for name, p in (("sensor.dropout_prob", dropout_prob), ("sensor.outlier_prob", outlier_prob)):
        if not 0.0 <= float(_finite(name, p)) < 1.0:
            raise PerceptionError(name, p, "must be a probability in [0, 1)")
    if float(_finite("sensor.outlier_magnitude", outlier_magnitude)) < 0:
        raise PerceptionError("sensor.outlier_magnitude", outlier_magnitude,
                               "must be >= 0 (metres)")
    if not float(range_m) > 0:
        raise PerceptionError("sensor.range_m", range_m, "must be > 0 (metres)")
    f = lambda x: jnp.asarray(x, dtype=dtype)  # noqa: E731
    return SensorModel(
        sigma=f(np.broadcast_to(s.reshape(-1), (3,))),
        dropout_prob=f(dropout_prob),
        outlier_prob=f(outlier_prob),
        outlier_magnitude=f(outlier_magnitude),
        range_m=f(range_m),
    )


def num_samples(rate_hz: float, window_s: float) -> int:
    """Samples in a window: ``floor(window_s * rate_hz) + 1`` (checked, host)."""
    rate = float(_finite("sensing.rate_hz", rate_hz))
    window = float(_finite("sensing.window_s", window_s))
    if rate <= 0:
        raise PerceptionError("sensing.rate_hz", rate_hz, "must be > 0 (Hz)")
    if window <= 0:
        raise PerceptionError("sensing.window_s", window_s, "must be > 0 seconds (empty window)")
    return int(math.floor(window * rate + 1e-9)) + 1


def sample_times(rate_hz: float = 10.0, window_s: float = 2.0, end_time: float = 0.0,
                 dtype: str = "float64") -> jax.Array:
    """Sample times ``(M,)``, seconds, of a window ending at ``end_time`` (see module docstring)."""
    m = num_samples(rate_hz, window_s)
    end = float(_finite("sensing.end_time", end_time))
    t = end - (m - 1 - np.arange(m)) / float(rate_hz)
    return jnp.asarray(t, dtype=dtype)


def sense(key: jax.Array, motion: Motion, times: jax.Array, sensor: SensorModel,
          uav_position: ArrayLike) -> Samples:
    """Pure, jittable sensor model.

    Args:
      key: JAX PRNG key.
      motion: true obstacle motion.
      times: ``(M,)`` sample times, seconds.
      sensor: noise, dropout, outlier and range parameters.
      uav_position: ``(3,)`` or ``(M, 3)`` UAV position at the sample times, metres (range origin).

    Returns:
      :class:`Samples` with fixed shapes ``(M,)``, ``(M, 3)``, ``(M,)``.
    """
    dtype = times.dtype
    m = times.shape[0]
    z = jax.random.normal(key, (m, 8), dtype)
    true = position(motion, times).astype(dtype)
    noise = z[:, :3] * sensor.sigma.astype(dtype)
    direction = z[:, 3:6] / jnp.maximum(jnp.linalg.norm(z[:, 3:6], axis=-1, keepdims=True), 1e-12)
    outlier = ndtr(z[:, 6]) < sensor.outlier_prob
    jump = jnp.where(outlier[:, None], sensor.outlier_magnitude * direction, 0.0)
    kept = ndtr(z[:, 7]) >= sensor.dropout_prob
    uav = jnp.broadcast_to(jnp.asarray(uav_position, dtype), (m, 3))
    in_range = jnp.linalg.norm(true - uav, axis=-1) <= sensor.range_m
    valid = kept & in_range & jnp.all(jnp.isfinite(true), axis=-1)
    measured = jnp.where(valid[:, None], true + noise + jump, jnp.nan)
    return Samples(times=times, positions=measured, valid=valid)


_sense_jit = jax.jit(sense)


def simulate(
    key: jax.Array,
    motion: Motion,
    *,
    rate_hz: float = 10.0,
    window_s: float = 2.0,
    end_time: float = 0.0,
    sensor: SensorModel | None = None,
    uav_position: ArrayLike | None = None,
) -> Samples:
    """Checked sensing of one obstacle over a window (see :func:`sense`).

    ``sensor`` defaults to ``make_sensor()`` (sigma 0.05 m, no dropouts or outliers, unlimited
    range); ``uav_position=None`` disables the range limit.
    """
    dtype = motion.coeffs.dtype
    times = sample_times(rate_hz, window_s, end_time, dtype=dtype)
    sensor = make_sensor(dtype=dtype) if sensor is None else sensor
    if uav_position is None:
        sensor = sensor._replace(range_m=jnp.asarray(jnp.inf, dtype))
        uav_position = np.zeros(3)
    uav = _finite("uav_position", uav_position)
    if uav.shape not in ((3,), (times.shape[0], 3)):
        raise PerceptionError("uav_position", uav.shape,
                               f"must have shape (3,) or ({times.shape[0]}, 3)")
    return _sense_jit(key, motion, times, sensor, jnp.asarray(uav, dtype))
