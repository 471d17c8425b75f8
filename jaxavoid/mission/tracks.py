"""The mission's tracks: in-flight sampling, the corridor test, and fits at decisions.

The mission runner samples the obstacles in flight at a fixed period and fits tracks at its
decision points, with fixed array shapes so that each jitted function compiles once per
mission shape. It runs the perception pipeline's two stages apart:

* :func:`jaxavoid.perception.sense_all` (the sensor model: Gaussian noise, dropouts, outliers)
  over a long chunk of the sampling clock at once (:class:`SensorStream`). The sensor's range
  limit is applied on the host per sample (same rule as ``sense``: true centre within
  ``range_m`` of the UAV), because the UAV's position at a future sample depends on decisions
  not yet taken; on the host we also apply occlusion by the room's prisms (a sample is lost when
  the segment from the UAV to the obstacle's centre crosses a prism), which the sensor module
  does not model;
* :func:`jaxavoid.perception.fit_all` (polynomial track fit with order test, safety distance
  from size and speed) over K padded track slots with a padded sample window
  (:func:`fit_tracks`).

:class:`TrackSet` keeps one :class:`Track` per obstacle: it samples (:meth:`TrackSet.sample`),
watches each fitted track's predicted corridor (:meth:`TrackSet.corridor`) and fits the usable
tracks at a decision (:meth:`TrackSet.fit`). Association is by identity: the simulated sensor
reports which obstacle a sample belongs to.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike

from ..perception import motion as motion_mod
from ..perception.pipeline import fit_all, sense_all
from ..perception.prediction import Prediction, axis_prediction
from ..perception.safety import SafetyParams
from ..perception.sensor import Samples, make_sensor
from ..problem import Obstacles, make_obstacles
from ..world.route import segments_hit
from ..world.scenario import ObstacleSpec
from .log import MissionLog

MAX_SEGMENTS = 4  # motion segments per obstacle (1 + changes), padded
NUM_COEFFS = 3  # quadratic motions (D = 3): the sensing and the NLP share it
CHUNK = 512  # sensor samples generated per call
MIN_DOF = 3  # tracking.fit_track default: order 0 needs 1 + MIN_DOF samples
ONSET_LOOKBACK = 10
"""Samples a corridor exit may look back for the onset of the change (see
:meth:`TrackSet._change_onset`)."""
CHANGE_SAMPLES = 2 + MIN_DOF
"""Samples since a corridor exit before the track is re-fitted: enough for a velocity (order 1)
after a change of motion; with fewer, the fit after a change could only be order 0 and would
predict a walker that turned as standing still."""

_sense_chunk = jax.jit(sense_all)


@partial(jax.jit, static_argnames=("max_order", "ambiguity"))
def _fit_core(times, positions, valid, sigma, radius, mask, params, inflation, horizon, alpha,
              reject, min_order, max_order, ambiguity):
    """K padded track fits (window times relative to the decision time) and their Obstacles."""
    obstacles, fits = fit_all(Samples(times, positions, valid), sigma, radius, mask=mask,
                              params=params, inflation=inflation, horizon=horizon,
                              min_order=min_order, max_order=max_order, alpha=alpha,
                              reject=reject, ambiguity=ambiguity)
    return fits, obstacles


def _far_motion(dtype: str) -> motion_mod.Motion:
    return motion_mod.static((1.0e6, 1.0e6, 1.0e6), max_segments=MAX_SEGMENTS,
                             num_coeffs=NUM_COEFFS, dtype=dtype)


class SensorStream:
    """Pre-generated noisy measurements of the true obstacles on the sensing clock.

    The clock ticks at ``T_j = t_first + j * period`` (mission time, s). Measurements come from
    :func:`jaxavoid.perception.sense_all` at maneuver time ``T_j - t_origin`` (the scenario's
    obstacle motions are in maneuver time), ``CHUNK`` ticks at a time, padded to ``pad_to``
    obstacle slots.
    """

    def __init__(self, specs: Sequence[ObstacleSpec], *, t_origin: float, t_first: float,
                 period: float, sigma: float, dropout_prob: float = 0.0,
                 outlier_prob: float = 0.0, outlier_magnitude: float = 1.0, pad_to: int = 4,
                 seed: int = 0, dtype: str = "float64"):
        self.specs = list(specs)
        self.t_origin = float(t_origin)
        self.t_first = float(t_first)
        self.period = float(period)
        self.pad = max(pad_to, len(self.specs), 1)
        motions = [motion_mod.motion_from_spec(s, max_segments=MAX_SEGMENTS, num_coeffs=NUM_COEFFS,
                                               dtype=dtype) for s in self.specs]
        motions += [_far_motion(dtype)] * (self.pad - len(motions))
        self.motions = motion_mod.stack_motions(motions)
        self.sensor = make_sensor(sigma, dropout_prob=dropout_prob, outlier_prob=outlier_prob,
                                  outlier_magnitude=outlier_magnitude, dtype=dtype)
        self.key = jax.random.PRNGKey(seed)
        self.dtype = dtype
        self._chunks = {}

    def time(self, j: int) -> float:
        """Mission time of tick ``j``, s."""
        return self.t_first + j * self.period

    def _chunk(self, c: int):
        if c not in self._chunks:
            j = np.arange(c * CHUNK, (c + 1) * CHUNK)
            T = self.t_first + j * self.period
            keys = jax.random.split(jax.random.fold_in(self.key, c), self.pad)
            out = _sense_chunk(keys, self.motions, jnp.asarray(T - self.t_origin, self.dtype),
                               self.sensor, jnp.zeros(3, self.dtype))
            meas = np.asarray(out.positions)[: len(self.specs)]
            valid = np.asarray(out.valid)[: len(self.specs)]
            truth = np.stack([s.position(T - self.t_origin) for s in self.specs]) if self.specs \
                else np.zeros((0, CHUNK, 3))
            self._chunks[c] = (meas, valid, truth)
        return self._chunks[c]

    def measure(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(measured (K, 3) m, sensor_valid (K,), true (K, 3) m)`` at tick ``j``."""
        meas, valid, truth = self._chunk(j // CHUNK)
        i = j % CHUNK
        return meas[:, i], valid[:, i], truth[:, i]


def line_of_sight(uav: ArrayLike, targets: ArrayLike, centers: ArrayLike,
                  halves: ArrayLike) -> np.ndarray:
    """``(K,)`` bool: the segment from the UAV ``(3,)`` to each target ``(K, 3)`` crosses no
    open box ``(P, 3)`` (centres and half sizes, metres)."""
    targets = np.asarray(targets, float).reshape(-1, 3)
    if len(centers) == 0 or targets.shape[0] == 0:
        return np.ones(targets.shape[0], bool)
    p0 = np.repeat(np.asarray(uav, float)[None], targets.shape[0], axis=0)
    lo = np.asarray(centers, float) - np.asarray(halves, float)
    hi = np.asarray(centers, float) + np.asarray(halves, float)
    return ~np.any(segments_hit(p0, targets, lo, hi), axis=1)


@dataclasses.dataclass
class Track:
    """Samples and latest fit of one obstacle (association by identity).

    Attributes:
      index: the obstacle's index in the scenario. name: its name. radius: metres.
      d_floor: lowest safety distance of its fits, metres (0: the formula's alone).
      times, positions: its samples (mission time s, metres).
      onset: samples before it are ignored (a detected change of motion), s.
      prev_onset: the onset before the last corridor exit, s.
      fit: the latest fit (``coeffs``, ``cov``, ``order``, ``t_ref``, ``d_safety``, ``n_used``,
        ...), or None before the first.
      exceed: consecutive samples outside the corridor; first_exceed: time of the first, s.
      pending_refit: a corridor exit waits for a refit.
      suspect: onset of the last corridor exit that its refit took as a smooth motion, still
        tested at the later fits (``-inf``: none), s.
    """

    index: int
    name: str
    radius: float
    d_floor: float
    times: list = dataclasses.field(default_factory=list)
    positions: list = dataclasses.field(default_factory=list)
    onset: float = -np.inf
    prev_onset: float = -np.inf
    fit: dict | None = None
    exceed: int = 0
    first_exceed: float = np.nan
    pending_refit: bool = False
    suspect: float = -np.inf

    def add(self, t: float, p: ArrayLike) -> None:
        """Appends a sample at time ``t`` s, position ``p`` ``(3,)`` m."""
        self.times.append(float(t))
        self.positions.append(np.asarray(p, float))

    def window(self, t_now: float, history_s: float, min_samples: int,
               onset: float | None = None) -> np.ndarray:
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

    def samples_since(self, t0: float) -> int:
        """Number of samples at or after ``t0`` s."""
        return int(np.sum(np.asarray(self.times) >= t0 - 1e-6)) if self.times else 0


RECENT_SIGMAS = 3.5
"""A smooth fit after a corridor exit is rejected when its residuals on the samples since the
exit have a mean beyond this many standard errors on some axis (see :func:`recent_bias`)."""


def recent_bias(track: Track, fit: dict, since: float, sigma: float) -> bool:
    """The fit (``coeffs``, ``t_ref``) misses the samples of ``track`` since ``since`` s in a
    systematic way: on some axis their mean residual exceeds :data:`RECENT_SIGMAS` times
    ``sigma / sqrt(n)``. A fit over a long history can absorb a change (a person who starts
    walking looks like a gentle acceleration to a quadratic) and still pass the chi-square
    test of all its samples; the recent ones then lie on one side of it."""
    t = np.asarray(track.times)
    keep = t >= since - 1e-6
    n = int(np.sum(keep))
    if n < 2:
        return False
    coeffs = np.asarray(fit["coeffs"], float)
    phi = (t[keep] - fit["t_ref"])[:, None] ** np.arange(coeffs.shape[-1])[None, :]
    mean = np.mean(np.asarray(track.positions)[keep] - phi @ coeffs.T, axis=0)
    return bool(np.any(np.abs(mean) > RECENT_SIGMAS * sigma / np.sqrt(n)))


def _consistent(chi2, n_used, order, sigmas=4.0):
    """Chi-square check of a fit: residuals consistent with the sensor noise on every axis."""
    dof = np.maximum(n_used - (np.asarray(order) + 1), 1)
    return bool(np.all(np.asarray(chi2) <= dof + sigmas * np.sqrt(2.0 * dof)))


class FitSettings(NamedTuple):
    """How :func:`fit_tracks` fits (all but the horizon fixed for a mission).

    Attributes:
      window_s: the history a fit uses (since the track's onset), s.
      sigma: sensor noise per axis the fit assumes, m (> 0).
      slots: K, the padded number of obstacle slots. max_samples: M, the padded window size.
      params: safety-distance parameters. inflation: multiple of the prediction's sigma.
      alpha: false-raise probability of the order test. reject: outlier threshold (sigmas).
      max_order: highest polynomial order. ambiguity: the next order's covariance plus the
        fits' disagreement for axes below ``max_order`` (see
        :func:`jaxavoid.perception.tracking.fit_track`). buffer: metres added to each track's
        ``d_floor``.
      dtype: floating point type of the fit.
    """

    window_s: float
    sigma: float
    slots: int
    max_samples: int
    params: SafetyParams = SafetyParams()
    inflation: float = 2.0
    alpha: float = 0.01
    reject: float = 5.0
    max_order: int = 2
    ambiguity: bool = False
    buffer: float = 0.0
    dtype: str = "float64"


def after_change_orders(track: Track, onset: float, first: float, t_now: float,
                        window_s: float) -> np.ndarray:
    """``(3,)`` lowest polynomial orders of a fit whose window starts at a change of motion:
    ``onset`` s is within ``window_s`` of ``t_now`` and the first sample of the window, at
    ``first`` s, is at or after it. Then the horizontal axes, and the vertical one where the
    track's last fit moved vertically, are fitted at order 1 at least: the few samples after a
    change cannot show a velocity to the order test, and order 0 would predict a walker that
    turned, or started walking, as standing still. Zeros otherwise."""
    if not (onset > t_now - window_s and first >= onset - 1e-6):
        return np.zeros(3, np.int32)
    vertical = track.fit is not None and int(track.fit["order"][2]) >= 1
    return np.array([1, 1, int(vertical)], np.int32)


def fit_tracks(tracks: Sequence[Track], t_now: float, horizon: float, settings: FitSettings,
               onsets: Sequence[float] | None = None) -> tuple[Obstacles, list, list]:
    """Fits the given tracks with their latest windows, times relative to ``t_now`` s.

    Args:
      tracks: at most ``settings.slots`` tracks, each with enough samples.
      horizon: seconds over which the safety distance takes the largest predicted speed.
      onsets: optional per-track onset overriding ``Track.onset`` for this fit, s.

    Returns:
      ``(obstacles, fits, raw)``: :class:`~jaxavoid.problem.Obstacles` (K slots, time 0 =
      ``t_now``, safety distance floored at each track's ``d_floor`` plus the buffer), a list of
      per-track dicts (order, n_used, coefficients, d_safety) for the report, and the raw
      per-track fit data.
    """
    k, m, dtype = settings.slots, settings.max_samples, settings.dtype
    T = np.zeros((k, m))
    P = np.zeros((k, m, 3))
    V = np.zeros((k, m), bool)
    radius = np.zeros(k)
    mask = np.zeros(k, bool)
    floors = np.zeros((k, 3), np.int32)
    for s, tr in enumerate(tracks):
        onset = tr.onset if onsets is None else onsets[s]
        idx = tr.window(t_now, settings.window_s, 1 + MIN_DOF, onset)[-m:]
        n = idx.size
        T[s, :n] = np.asarray(tr.times)[idx] - t_now
        P[s, :n] = np.asarray(tr.positions)[idx]
        V[s, :n] = True
        radius[s] = tr.radius
        mask[s] = n > 0
        floors[s] = after_change_orders(tr, onset, T[s, 0] + t_now if n else -np.inf, t_now,
                                        settings.window_s)
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    sig = np.broadcast_to(np.asarray(settings.sigma, float).reshape(-1), (3,))
    fits, obstacles = _fit_core(
        f(T), f(P), jnp.asarray(V), f(sig), f(radius), jnp.asarray(mask),
        SafetyParams(*(f(p) for p in settings.params)), f(settings.inflation), f(horizon),
        f(settings.alpha), f(settings.reject), jnp.asarray(floors),
        max_order=settings.max_order, ambiguity=settings.ambiguity,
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
        d[s] = max(d_formula, tr.d_floor + settings.buffer) if tr.d_floor > 0 else d_formula
        raw.append(dict(coeffs=coeffs[s], cov=cov[s], order=orders[s].tolist(), t_ref=float(t_now),
                        d_safety=float(d[s]), inflation=float(settings.inflation),
                        n_used=int(n_used[s]), chi2=chi2[s].tolist(),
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


# ----------------------------------------------------------------------------- the track set


@dataclasses.dataclass(frozen=True)
class TrackRules:
    """When samples are taken, when a track exists, and when it leaves its corridor.

    Attributes:
      period: sampling period, s. window: sensing window, s. appear: mission time from which
        the obstacles can be seen, s (``-inf``: always).
      usable: samples that make a new track; min_track: samples in the last window that make
        a track at a waypoint decision.
      range_m: sensor range, m. sigma: the sensor's noise per axis, m (the corridor's width).
      occlusion: prisms block the line of sight; prism_centers, prism_halves: ``(P, 3)`` m.
      corridor_sigmas, corridor_margin, corridor_hits: the corridor test (runner's docstring).
      fit: how tracks are fitted.
    """

    period: float
    window: float
    appear: float
    usable: int
    min_track: int
    range_m: float
    sigma: float
    occlusion: bool
    prism_centers: np.ndarray
    prism_halves: np.ndarray
    corridor_sigmas: float
    corridor_margin: float
    corridor_hits: int
    fit: FitSettings


class Estimate(NamedTuple):
    """The fitted obstacles at a decision: for the NLP, on the host, and the tracks used."""

    obstacles: Obstacles
    prediction: Prediction
    tracks: list


class TrackSet:
    """The mission's tracks of every obstacle of a scenario, fed by a :class:`SensorStream`."""

    def __init__(self, specs: Sequence[ObstacleSpec], stream: SensorStream, rules: TrackRules,
                 floors: Sequence[float], log: MissionLog):
        self.stream = stream
        self.rules = rules
        self.log = log
        self.tracks = [Track(index=k, name=o.name, radius=o.radius, d_floor=floors[k])
                       for k, o in enumerate(specs)]
        self.tick = 0  # next sensor tick

    def next_time(self) -> float:
        """Mission time of the next sensor tick, s."""
        return self.stream.time(self.tick)

    def last_time(self) -> float:
        """Mission time of the last tick sampled (0 before the first), s."""
        return self.stream.time(self.tick - 1) if self.tick else 0.0

    def sample(self, uav_at: Callable[[float], np.ndarray]) -> tuple[float, list[int]]:
        """Takes the next tick's samples with the UAV at ``uav_at(T)`` ``(3,)`` m.

        Returns ``(T, obstacles seen)``: the tick's time and the indices of the tracks that got
        a sample (in range, visible, after their appearance).
        """
        j, r = self.tick, self.rules
        self.tick += 1
        T = self.stream.time(j)
        uav = uav_at(T)
        meas, ok, truth = self.stream.measure(j)
        if not self.tracks:
            return T, []
        in_range = np.linalg.norm(truth - uav, axis=-1) <= r.range_m
        seen = ok & in_range & (T >= r.appear - 1e-9)
        if r.occlusion and seen.any():
            seen &= line_of_sight(uav, truth, r.prism_centers, r.prism_halves)
        got = []
        for k, tr in enumerate(self.tracks):
            if seen[k]:
                tr.add(T, meas[k])
                got.append(k)
        return T, got

    def corridor(self, T: float, got: Sequence[int]) -> list[int]:
        """Corridor test of the fitted tracks sampled at ``T``; returns those due for a refit."""
        r = self.rules
        due = []
        for k in got:
            tr = self.tracks[k]
            if tr.fit is None:
                continue
            z = tr.positions[-1]
            mean, var = axis_prediction(tr.fit["coeffs"], tr.fit["cov"], tr.fit["t_ref"], T)
            tol = r.corridor_sigmas * np.sqrt(r.sigma**2 + np.maximum(var, 0.0))
            tol = tol + r.corridor_margin
            dev = np.abs(z - mean)
            if np.any(dev > tol):
                self._exceeded(tr, T, z - mean, dev, tol)
            else:
                tr.exceed = 0
            if tr.pending_refit and tr.samples_since(tr.onset) >= CHANGE_SAMPLES:
                due.append(k)
        return due

    def _exceeded(self, tr: Track, T: float, gap, dev, tol) -> None:
        r = self.rules
        if tr.exceed == 0:
            tr.first_exceed = T
        tr.exceed += 1
        if tr.exceed == r.corridor_hits and not tr.pending_refit:
            tr.prev_onset = tr.onset
            tr.onset = self._change_onset(tr, np.asarray(gap, float))
            tr.pending_refit = True
            self.log.event(T, "corridor_exit", obstacle=tr.name,
                           deviation=float(np.max(dev - tol + r.corridor_margin)),
                           deviation_vector=gap.tolist(), tolerance=tol.tolist(), onset=tr.onset)

    def _change_onset(self, tr: Track, gap: np.ndarray) -> float:
        """Onset of the change of motion that left the corridor, s: walking back from the first
        sample outside it (at most :data:`ONSET_LOOKBACK` samples), the first sample of the run
        whose residual along the exit's deviation ``gap (3,)`` m exceeds one sensor sigma, less
        one sensing period. A walker that starts moving leaves the 4-sigma corridor several
        samples after it started: those samples belong to the new motion, so the
        :data:`CHANGE_SAMPLES` samples the refit needs since the onset are usually there at
        the exit."""
        r = self.rules
        u = gap / max(float(np.linalg.norm(gap)), 1e-12)
        t = np.asarray(tr.times)
        first = int(np.searchsorted(t, tr.first_exceed - 1e-6))
        i = first
        while i > max(first - ONSET_LOOKBACK, 0):
            mean, _ = axis_prediction(tr.fit["coeffs"], tr.fit["cov"], tr.fit["t_ref"], t[i - 1])
            if float((tr.positions[i - 1] - mean) @ u) <= r.sigma:
                break
            i -= 1
        return float(t[i]) - r.period

    def new_tracks(self) -> list[Track]:
        """Tracks never fitted that have been sampled enough to make one."""
        return [tr for tr in self.tracks if tr.fit is None and len(tr.times) >= self.rules.usable]

    def any_fitted(self) -> bool:
        """Some track has been fitted."""
        return any(tr.fit is not None for tr in self.tracks)

    def partial(self, T: float) -> list[Track]:
        """Tracks seen only during part of the window ending at ``T`` (still being sampled)."""
        r = self.rules
        return [tr for tr in self.tracks if tr.fit is None and 0 < len(tr.times) < r.usable
                and tr.times[-1] >= T - 2 * r.period]

    def index_of(self, name: str) -> int | None:
        """The scenario index of the obstacle called ``name``."""
        for tr in self.tracks:
            if tr.name == name:
                return tr.index
        return None

    def usable(self, T: float, uav: np.ndarray, at_waypoint: bool = False) -> list[Track]:
        """Tracks that enter a fit: fitted before, sampled for a window, or (at a waypoint
        decision) sampled at least ``min_track`` times in the last window; at most K, the
        closest to the UAV at ``uav`` ``(3,)`` m."""
        r, slots = self.rules, self.rules.fit.slots
        out = []
        for tr in self.tracks:
            recent = tr.samples_since(T - r.window) if at_waypoint else 0
            if len(tr.times) >= r.usable or (tr.fit is not None and tr.times) or \
                    recent >= r.min_track:
                out.append(tr)
        if len(out) > slots:  # keep the K closest to the UAV
            out.sort(key=lambda tr: np.linalg.norm(tr.positions[-1] - uav))
            self.log.event(T, "too_many_tracks", kept=[tr.name for tr in out[:slots]],
                           dropped=[tr.name for tr in out[slots:]])
            out = out[:slots]
        return out

    def fit(self, T: float, uav: np.ndarray, horizon: float, at_waypoint: bool = False,
            log: bool = True) -> Estimate | None:
        """Fits every usable track (see :meth:`usable`); None when there is none.

        A track re-fitted after a corridor exit is first fitted over its history before the
        exit (a smooth motion, e.g. an acceleration the window could not reveal); when that fit
        is inconsistent with the sensor noise (chi-square), or misses the samples since the
        exit on one side (:func:`recent_bias`), the exit is taken as a change of motion and the
        track is fitted from the samples after it. An exit taken as smooth stays suspect: the
        same test runs at every later fit while the history still reaches before it (a walker
        that starts moving fits a quadratic for a few samples, and then less and less).
        """
        tracks = self.usable(T, uav, at_waypoint)
        if not tracks:
            return None
        settings = self.rules.fit
        for tr in tracks:
            if tr.pending_refit or T - tr.suspect > settings.window_s:
                tr.suspect = -np.inf
        smooth = [tr.prev_onset if tr.pending_refit else tr.onset for tr in tracks]
        obstacles, info, raw = fit_tracks(tracks, T, horizon, settings, onsets=smooth)
        tested = [tr.onset if tr.pending_refit else tr.suspect for tr in tracks]
        change = [since > -np.inf and (not r["consistent"] or recent_bias(
            tr, r, since, settings.sigma)) for tr, r, since in zip(tracks, raw, tested)]
        for tr, ch, since in zip(tracks, change, tested):
            if tr.pending_refit or ch:
                self.log.event(T, "motion_change" if ch else "motion_smooth", obstacle=tr.name,
                               onset=since if ch else tr.prev_onset,
                               deferred=not tr.pending_refit)
            if ch:
                tr.onset, tr.suspect = since, -np.inf
            elif tr.pending_refit:
                tr.onset, tr.suspect = tr.prev_onset, since
        if any(change):
            obstacles, info, raw = fit_tracks(tracks, T, horizon, settings,
                                              onsets=[tr.onset for tr in tracks])
        for tr, r in zip(tracks, raw):
            tr.fit = r
            tr.pending_refit = False
            tr.exceed = 0
        if log:
            self.log.event(T, "track_fit", tracks=info)
        pred = Prediction.from_obstacles(obstacles, T, names=[tr.name for tr in tracks])
        return Estimate(obstacles, pred, tracks)


def empty_obstacles(slots: int, dtype: str = "float64") -> Obstacles:
    """K masked-out slots (no obstacle), shaped like :func:`fit_tracks`' output."""
    return make_obstacles(pad_to=slots, degree=NUM_COEFFS - 1, dtype=dtype)


def warmup(slots: int = 4, max_samples: int = 63, dtype: str = "float64") -> None:
    """Compiles the sensing and fitting functions for these shapes (for the demo's start)."""
    spec = ObstacleSpec(name="w", coeffs=((0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)))
    stream = SensorStream([spec], t_origin=0.0, t_first=0.0, period=0.1, sigma=0.05, pad_to=slots,
                          dtype=dtype)
    stream.measure(0)
    tr = Track(index=0, name="w", radius=0.3, d_floor=1.0)
    for j in range(21):
        tr.add(0.1 * j, [0.1 * j, 0.0, 1.0])
    fit_tracks([tr], 2.0, 5.0, FitSettings(window_s=2.0, sigma=0.05, slots=slots,
                                           max_samples=max_samples, dtype=dtype))
