"""The perception pipeline (paper section 2.2.2): sense K obstacles, fit tracks, build Obstacles.

One chain, in two stages that callers may run apart, for every user in the project:

* :func:`sense_all`: the sensor model (:func:`~jaxavoid.perception.sensor.sense`) over K stacked
  motions, one key each;
* :func:`fit_all`: a track fit (:func:`~jaxavoid.perception.tracking.fit_track`) per obstacle,
  then :func:`~jaxavoid.perception.safety.obstacles_from_tracks` (safety distance, inflation);
* :func:`sense_and_fit`: both (the batch Monte Carlo runs it inside its lanes).

The mission senses on its own clock in flight and fits at its decisions, so it uses the stages
apart. :func:`perceive` and :func:`scenario_perception` are the checked host-side entry points:
they validate concrete input, raising :class:`~jaxavoid.errors.PerceptionError` naming the
field and value, then run the jitted stages. :func:`scenario_motions` and
:func:`sensing_window` turn a scenario into the pipeline's inputs.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from ..errors import PerceptionError
from ..problem import Obstacles
from ..world.scenario import Scenario
from .motion import Motion, motion_from_spec, stack_motions
from .safety import SafetyParams, check_safety_params, obstacles_from_tracks
from .sensor import Samples, SensorModel, make_sensor, sample_times, sense
from .tracking import TrackFit, check_fit_input, fit_track


class Perception(NamedTuple):
    """Result of the pipeline: the NLP's obstacles, the K track fits and the K sample sets."""

    obstacles: Obstacles
    fits: TrackFit
    samples: Samples


def sense_all(keys: jax.Array, motions: Motion, times: jax.Array, sensor: SensorModel,
              uav_position: ArrayLike) -> Samples:
    """Samples of K stacked obstacles over one window (pure, jittable).

    Args:
      keys: ``(K, 2)`` PRNG keys, one per obstacle.
      motions: K stacked true motions (:func:`~jaxavoid.perception.motion.stack_motions`).
      times: ``(M,)`` sample times, s.
      sensor: the sensor model, shared by the K obstacles.
      uav_position: ``(3,)`` or ``(M, 3)`` UAV position at the sample times, m (range origin).

    Returns:
      :class:`Samples` with a leading axis K.
    """
    return jax.vmap(lambda k, m: sense(k, m, times, sensor, uav_position))(keys, motions)


def fit_all(samples: Samples, sigma: ArrayLike, radius: ArrayLike, *, mask: ArrayLike = None,
            fitted_only: bool = False, params: SafetyParams = SafetyParams(),
            inflation: ArrayLike = 2.0, horizon: ArrayLike = 0.0, min_order: ArrayLike = 0,
            **fit_options: Any) -> tuple[Obstacles, TrackFit]:
    """Track fits of K sample sets and the :class:`Obstacles` built from them (pure, jittable).

    Args:
      samples: K sample sets (leading axis K).
      sigma: ``()`` or ``(3,)`` noise standard deviation the fit assumes, m.
      radius: ``(K,)`` obstacle radii, m.
      mask: ``(K,)`` bool, real obstacles (default all).
      fitted_only: also mask the tracks whose fit had too few usable samples (``TrackFit.ok``).
      params, inflation, horizon: the safety distance (see ``obstacles_from_tracks``).
      min_order: ``()``, ``(K,)`` or ``(K, 3)`` int, each track's lowest order per axis (see
        :func:`~jaxavoid.perception.tracking.fit_track`).
      fit_options: other keyword settings of :func:`~jaxavoid.perception.tracking.fit_track`.
    """
    k = samples.times.shape[0]
    floors = jnp.asarray(min_order, jnp.int32)
    floors = jnp.broadcast_to(floors[:, None] if floors.ndim == 1 else floors, (k, 3))
    fits = jax.vmap(
        lambda s, f: fit_track(s.times, s.positions, s.valid, sigma, min_order=f,
                               **fit_options)
    )(samples, floors)
    if fitted_only:
        mask = fits.ok if mask is None else mask & fits.ok
    obstacles = obstacles_from_tracks(fits, radius, mask=mask, params=params,
                                      inflation=inflation, horizon=horizon)
    return obstacles, fits


def sense_and_fit(keys: jax.Array, motions: Motion, times: jax.Array, sensor: SensorModel,
                  uav_position: ArrayLike, radius: ArrayLike, *, fit_sigma: ArrayLike = None,
                  **fit_all_options: Any) -> Perception:
    """:func:`sense_all` then :func:`fit_all` (pure, jittable).

    ``fit_sigma`` is the noise level the fit assumes (default the sensor's); ``fit_all_options``
    are the keyword arguments of :func:`fit_all`.
    """
    samples = sense_all(keys, motions, times, sensor, uav_position)
    sigma = sensor.sigma if fit_sigma is None else fit_sigma
    obstacles, fits = fit_all(samples, sigma, radius, **fit_all_options)
    return Perception(obstacles, fits, samples)


def scenario_motions(scenario: Scenario, dtype: str = "float64") -> Motion:
    """The scenario's K obstacle motions, stacked with a common number of segments."""
    specs = scenario.obstacles
    size = max(1 + len(o.changes) for o in specs)
    return stack_motions([motion_from_spec(o, max_segments=size, dtype=dtype) for o in specs])


def sensing_window(scenario: Scenario, dtype: str = "float64") -> tuple[np.ndarray, np.ndarray]:
    """``(times (M,) s, uav (M, 3) m)``: the scenario's sensor window before its maneuver.

    The UAV flies ``start + v_start * t`` while sensing (it hovers when ``v_start`` is unset).
    """
    sens = scenario.sensing
    times = np.asarray(sample_times(sens.rate_hz, sens.window_s, dtype=dtype))
    v0 = np.zeros(3) if scenario.v_start is None else np.asarray(scenario.v_start, dtype=float)
    return times, np.asarray(scenario.start, dtype=float)[None] + times[:, None] * v0[None]


_sense_jit = jax.jit(sense_all)


@partial(jax.jit, static_argnames=("fit_options",))
def _fit_jit(samples, sigma, radius, params, inflation, horizon, fit_options):
    return fit_all(samples, sigma, radius, params=params, inflation=inflation, horizon=horizon,
                   **dict(fit_options))


FIT_DEFAULTS = dict(max_order=2, rule="lrt", alpha=0.01, robust=True, reject=5.0, min_dof=3,
                    lookahead=2, ambiguity=False)
"""The settings of :func:`~jaxavoid.perception.tracking.fit_track` and their defaults."""


def perceive(
    key: jax.Array,
    motions: Motion,
    radius: ArrayLike,
    *,
    rate_hz: float = 10.0,
    window_s: float = 2.0,
    end_time: float = 0.0,
    sensor: SensorModel | None = None,
    uav_position: ArrayLike | None = None,
    params: SafetyParams = SafetyParams(),
    inflation: float = 2.0,
    horizon: float = 0.0,
    d_safety: ArrayLike | None = None,
    **fit_options: Any,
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
        ``lookahead``, ``ambiguity`` of :func:`fit_track` (defaults :data:`FIT_DEFAULTS`).

    Raises:
      PerceptionError: bad settings, or a track with too few usable samples.
    """
    dtype = motions.coeffs.dtype
    if motions.coeffs.ndim != 4:
        raise PerceptionError("motions", motions.coeffs.shape,
                              "must be stacked: coeffs (K, S, 3, D)")
    k = motions.coeffs.shape[0]
    times = sample_times(rate_hz, window_s, end_time, dtype=dtype)
    sensor = make_sensor(dtype=dtype) if sensor is None else sensor
    if uav_position is None:
        sensor = sensor._replace(range_m=jnp.asarray(jnp.inf, dtype))
    uav = _checked_uav(uav_position, times.shape[0])
    radius = np.asarray(radius, dtype=float).reshape(-1)
    if radius.shape != (k,) or not np.all(np.isfinite(radius) & (radius >= 0)):
        raise PerceptionError("radius", radius.tolist(), f"needs {k} finite values >= 0 (metres)")
    check_safety_params(SafetyParams(*params))
    options = _checked_fit_options(fit_options, times, np.asarray(sensor.sigma), dtype)
    samples = _sense_jit(jax.random.split(key, k), motions, times, sensor, jnp.asarray(uav, dtype))
    check_fit_input(samples, sensor.sigma, **_checks(options))  # enough usable samples
    obstacles, fits = _fit_jit(
        samples, jnp.asarray(np.asarray(sensor.sigma), dtype), jnp.asarray(radius, dtype),
        SafetyParams(*(jnp.asarray(p, dtype) for p in params)), jnp.asarray(inflation, dtype),
        jnp.asarray(horizon, dtype), tuple(sorted(options.items())),
    )
    if d_safety is not None:
        d = jnp.asarray(np.asarray(d_safety, dtype=float).reshape(k), dtype)
        obstacles = obstacles._replace(d_safety=d)
    return Perception(obstacles, fits, samples)


def _checked_uav(uav_position, m: int) -> np.ndarray:
    uav = np.zeros(3) if uav_position is None else np.asarray(uav_position, dtype=float)
    if uav.shape not in ((3,), (m, 3)) or not np.all(np.isfinite(uav)):
        raise PerceptionError("uav_position", uav_position,
                              f"must be finite with shape (3,) or ({m}, 3)")
    return uav


def _checks(options: dict) -> dict:
    return {n: v for n, v in options.items() if n not in ("robust", "ambiguity")}


def _checked_fit_options(fit_options: dict, times, sigma, dtype) -> dict:
    """The fit settings with defaults, checked before anything is traced."""
    unknown = set(fit_options) - set(FIT_DEFAULTS)
    if unknown:
        raise PerceptionError("fit_options", sorted(unknown),
                              f"unknown; expected {sorted(FIT_DEFAULTS)}")
    options = {**FIT_DEFAULTS, **fit_options}
    blank = Samples(times, jnp.zeros(times.shape + (3,), dtype), jnp.ones(times.shape, bool))
    check_fit_input(blank, sigma, **_checks(options))
    return options


def scenario_perception(key: jax.Array, scenario: Scenario, *, inflation: float = 2.0,
                        params: SafetyParams = SafetyParams(), use_spec_d_safety: bool = False,
                        dtype: str = "float64", **fit_options: Any) -> Perception:
    """:func:`perceive` on a :class:`~jaxavoid.world.Scenario`'s obstacles and sensing settings.

    The UAV flies ``leg.start + v_start * t`` during the window (:func:`sensing_window`); the
    horizon of the safety distance's speed is ``tf_sched``. With ``use_spec_d_safety`` each
    obstacle keeps its file's ``d_safety`` instead of the formula's.
    """
    specs = scenario.obstacles
    if not specs:
        raise PerceptionError("scenario.obstacles", [], "the scenario has no obstacle to sense")
    sens = scenario.sensing
    _, uav = sensing_window(scenario)
    return perceive(
        key, scenario_motions(scenario, dtype), [o.radius for o in specs], rate_hz=sens.rate_hz,
        window_s=sens.window_s, sensor=make_sensor(sens.sigma, range_m=sens.range_m, dtype=dtype),
        uav_position=uav, params=params, inflation=inflation, horizon=scenario.tf_sched,
        d_safety=[o.d_safety for o in specs] if use_spec_d_safety else None, **fit_options,
    )
