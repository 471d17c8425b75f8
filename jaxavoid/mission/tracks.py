"""Thin adapter between the mission runner and the perception module.

The mission runner samples the obstacles in flight at a fixed period and fits tracks at its
decision points. This module wraps, with fixed array shapes so that each jitted function
compiles once per mission shape:

* :func:`jaxavoid.sensor.sense` (the sensor model: Gaussian noise, dropouts, outliers), run for
  all obstacles over a long chunk of the sampling clock at once. The sensor's range limit is
  applied on the host per sample (same rule as ``sense``: true centre within ``range_m`` of the
  UAV), because the UAV's position at a future sample depends on decisions not yet taken; on the
  host we also apply occlusion by the room's prisms (a sample is lost when the segment from the
  UAV to the obstacle's centre crosses a prism), which the sensor module does not model;
* :func:`jaxavoid.tracking.fit_track` and :func:`jaxavoid.safety.obstacles_from_tracks`
  (polynomial track fit with order test, safety distance from size and speed), vmapped over K
  padded track slots with a padded sample window.

Association is by identity: the simulated sensor reports which obstacle a sample belongs to.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..perception import (
    motion as motion_mod,
    safety as safety_mod,
    sensor as sensor_mod,
    tracking as tracking_mod,
)
from ..problem import Obstacles
from .geometry import segment_hits_box

MAX_SEGMENTS = 4  # motion segments per obstacle (1 + changes), padded
NUM_COEFFS = 3  # quadratic motions (D = 3): the sensing and the NLP share it
CHUNK = 512  # sensor samples generated per call
MIN_DOF = 3  # tracking.fit_track default: order 0 needs 1 + MIN_DOF samples


@jax.jit
def _sense_chunk(keys, motions, times, sensor):
    """``sense`` for K stacked motions over ``times (N,)`` with unlimited range."""
    return jax.vmap(lambda k, m: sensor_mod.sense(k, m, times, sensor, jnp.zeros(3, times.dtype)))(
        keys, motions
    )


@partial(jax.jit, static_argnames=("max_order",))
def _fit_core(times, positions, valid, sigma, radius, mask, params, inflation, horizon, alpha,
              reject, max_order):
    """K padded track fits (window times relative to the decision time) and their Obstacles."""

    def one(t, p, v):
        return tracking_mod.fit_track(t, p, v, sigma, max_order=max_order, alpha=alpha,
                                      reject=reject)

    fits = jax.vmap(one)(times, positions, valid)
    obstacles = safety_mod.obstacles_from_tracks(
        fits, radius, mask=mask, params=params, inflation=inflation, horizon=horizon
    )
    return fits, obstacles


def _far_motion(dtype):
    return motion_mod.static((1.0e6, 1.0e6, 1.0e6), max_segments=MAX_SEGMENTS,
                             num_coeffs=NUM_COEFFS, dtype=dtype)


class SensorStream:
    """Pre-generated noisy measurements of the true obstacles on the sensing clock.

    The clock ticks at ``T_j = t_first + j * period`` (mission time). Measurements come from
    :func:`jaxavoid.sensor.sense` at maneuver time ``T_j - t_origin`` (the scenario's obstacle
    motions are in maneuver time).
    """

    def __init__(self, specs, *, t_origin, t_first, period, sigma, dropout_prob=0.0,
                 outlier_prob=0.0, outlier_magnitude=1.0, pad_to=4, seed=0, dtype="float64"):
        self.specs = list(specs)
        self.t_origin = float(t_origin)
        self.t_first = float(t_first)
        self.period = float(period)
        self.pad = max(pad_to, len(self.specs), 1)
        motions = [motion_mod.motion_from_spec(s, max_segments=MAX_SEGMENTS, num_coeffs=NUM_COEFFS,
                                               dtype=dtype) for s in self.specs]
        motions += [_far_motion(dtype)] * (self.pad - len(motions))
        self.motions = motion_mod.stack_motions(motions)
        self.sensor = sensor_mod.make_sensor(sigma, dropout_prob=dropout_prob,
                                             outlier_prob=outlier_prob,
                                             outlier_magnitude=outlier_magnitude, dtype=dtype)
        self.key = jax.random.PRNGKey(seed)
        self.dtype = dtype
        self._chunks = {}

    def time(self, j: int) -> float:
        return self.t_first + j * self.period

    def _chunk(self, c: int):
        if c not in self._chunks:
            j = np.arange(c * CHUNK, (c + 1) * CHUNK)
            T = self.t_first + j * self.period
            keys = jax.random.split(jax.random.fold_in(self.key, c), self.pad)
            out = _sense_chunk(keys, self.motions, jnp.asarray(T - self.t_origin, self.dtype),
                               self.sensor)
            meas = np.asarray(out.positions)[: len(self.specs)]
            valid = np.asarray(out.valid)[: len(self.specs)]
            truth = np.stack([s.position(T - self.t_origin) for s in self.specs]) if self.specs \
                else np.zeros((0, CHUNK, 3))
            self._chunks[c] = (meas, valid, truth)
        return self._chunks[c]

    def measure(self, j: int):
        """``(measured (K, 3), sensor_valid (K,), true (K, 3))`` at tick ``j``."""
        meas, valid, truth = self._chunk(j // CHUNK)
        i = j % CHUNK
        return meas[:, i], valid[:, i], truth[:, i]


def line_of_sight(uav, targets, centers, halves) -> np.ndarray:
    """``(K,)`` bool: the segment from the UAV to each target crosses no prism."""
    targets = np.asarray(targets, float).reshape(-1, 3)
    if len(centers) == 0 or targets.shape[0] == 0:
        return np.ones(targets.shape[0], bool)
    p0 = np.repeat(np.asarray(uav, float)[None], targets.shape[0], axis=0)
    return ~np.any(segment_hits_box(p0, targets, centers, halves), axis=1)


@dataclasses.dataclass
class Track:
    """Samples and latest fit of one obstacle (association by identity)."""

    index: int
    name: str
    radius: float
    d_floor: float
    times: list = dataclasses.field(default_factory=list)
    positions: list = dataclasses.field(default_factory=list)
    onset: float = -np.inf  # samples before it are ignored (a detected change of motion)
    prev_onset: float = -np.inf
    fit: dict | None = None  # latest fit: coeffs, cov, order, t_ref, d_safety, n_used
    exceed: int = 0
    first_exceed: float = np.nan
    pending_refit: bool = False

    def add(self, t, p):
        self.times.append(float(t))
        self.positions.append(np.asarray(p, float))

    def window(self, t_now, history_s, min_samples, onset=None):
        """Sample indices of the fit window ``[max(onset, t_last - history_s), t_now]``.

        With fewer than ``min_samples`` since the onset, the onset is ignored.
        """
        if not self.times:
            return np.zeros(0, int)
        onset = self.onset if onset is None else onset
        t = np.asarray(self.times)
        t_last = min(t[-1], t_now)
        lo = max(onset, t_last - history_s) - 1e-6
        idx = np.nonzero((t >= lo) & (t <= t_now + 1e-6))[0]
        if idx.size < min_samples:  # too few since the onset: the plain window
            idx = np.nonzero((t >= t_last - history_s - 1e-6) & (t <= t_now + 1e-6))[0]
        return idx

    def samples_since(self, t0):
        return int(np.sum(np.asarray(self.times) >= t0 - 1e-6)) if self.times else 0


def _consistent(chi2, n_used, order, sigmas=4.0):
    """Chi-square check of a fit: residuals consistent with the sensor noise on every axis."""
    dof = np.maximum(n_used - (np.asarray(order) + 1), 1)
    return bool(np.all(np.asarray(chi2) <= dof + sigmas * np.sqrt(2.0 * dof)))


def fit_tracks(tracks, t_now, *, window_s, sigma, slots, max_samples, params, inflation,
               horizon, alpha=0.01, reject=5.0, max_order=2, dtype="float64", onsets=None,
               buffer=0.0):
    """Fits the given tracks with their latest windows, times relative to ``t_now``.

    Args:
      tracks: list of :class:`Track` (at most ``slots``), each with enough samples.
      window_s: the history a fit uses (since the track's onset), seconds.
      slots: K, the padded number of obstacle slots. max_samples: M, the padded window size.
      onsets: optional per-track onset overriding ``Track.onset`` for this fit.
      buffer: metres added to each track's ``d_floor`` (estimation error of the fitted centre).

    Returns:
      ``(obstacles, fits, raw)``: :class:`~jaxavoid.problem.Obstacles` (K slots, time 0 =
      ``t_now``, safety distance floored at each track's ``d_floor``), a list of per-track dicts
      (order, n_used, coefficients, d_safety) for the report, and the raw per-track fit data.
    """
    k = slots
    T = np.zeros((k, max_samples))
    P = np.zeros((k, max_samples, 3))
    V = np.zeros((k, max_samples), bool)
    radius = np.zeros(k)
    mask = np.zeros(k, bool)
    for s, tr in enumerate(tracks):
        onset = None if onsets is None else onsets[s]
        idx = tr.window(t_now, window_s, 1 + MIN_DOF, onset)[-max_samples:]
        n = idx.size
        T[s, :n] = np.asarray(tr.times)[idx] - t_now
        P[s, :n] = np.asarray(tr.positions)[idx]
        V[s, :n] = True
        radius[s] = tr.radius
        mask[s] = n > 0
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    sig = np.broadcast_to(np.asarray(sigma, float).reshape(-1), (3,))
    fits, obstacles = _fit_core(
        f(T), f(P), jnp.asarray(V), f(sig), f(radius), jnp.asarray(mask),
        safety_mod.SafetyParams(*(f(p) for p in params)), f(inflation), f(horizon), f(alpha),
        f(reject), max_order=max_order,
    )
    d = np.asarray(obstacles.d_safety, float).copy()
    coeffs = np.asarray(obstacles.coeffs)
    cov = np.asarray(obstacles.cov)
    orders = np.asarray(fits.order)
    n_used = np.asarray(fits.n_used)
    chi2 = np.asarray(fits.chi2)
    out, raw = [], []
    for s, tr in enumerate(tracks):
        d_formula = float(d[s])
        d[s] = max(d_formula, tr.d_floor + buffer) if tr.d_floor > 0 else d_formula
        raw.append(dict(coeffs=coeffs[s], cov=cov[s], order=orders[s].tolist(), t_ref=float(t_now),
                        d_safety=float(d[s]), inflation=float(inflation), n_used=int(n_used[s]),
                        chi2=chi2[s].tolist(),
                        consistent=_consistent(chi2[s], n_used[s], orders[s])))
        out.append(dict(obstacle=tr.name, slot=s, order=orders[s].tolist(),
                        n_used=int(n_used[s]), d_safety=float(d[s]),
                        d_safety_formula=d_formula,
                        position=[round(float(v), 4) for v in coeffs[s][:, 0]],
                        velocity=[round(float(v), 4) for v in coeffs[s][:, 1]],
                        acceleration=[round(2.0 * float(v), 4) for v in coeffs[s][:, 2]]
                        if coeffs.shape[-1] > 2 else None))
    obstacles = obstacles._replace(d_safety=jnp.asarray(d, dtype))
    return obstacles, out, raw


def empty_obstacles(slots, dtype="float64") -> Obstacles:
    """K masked-out slots (no obstacle), shaped like :func:`fit_tracks`' output."""
    from ..problem import make_obstacles

    return make_obstacles(pad_to=slots, degree=NUM_COEFFS - 1, dtype=dtype)


def warmup(slots=4, max_samples=63, dtype="float64"):
    """Compiles the sensing and fitting functions for these shapes (for the demo's start)."""
    from ..world.scenario import ObstacleSpec

    spec = ObstacleSpec(name="w", coeffs=((0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)))
    stream = SensorStream([spec], t_origin=0.0, t_first=0.0, period=0.1, sigma=0.05, pad_to=slots,
                          dtype=dtype)
    stream.measure(0)
    tr = Track(index=0, name="w", radius=0.3, d_floor=1.0)
    for j in range(21):
        tr.add(0.1 * j, [0.1 * j, 0.0, 1.0])
    fit_tracks([tr], 2.0, window_s=2.0, sigma=0.05, slots=slots, max_samples=max_samples,
               params=safety_mod.SafetyParams(), inflation=2.0, horizon=5.0, dtype=dtype)
