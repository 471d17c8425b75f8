"""Numpy geometry of the mission runner: flown paths, predictions, conflicts, true distances.

Everything here runs on the host in numpy (no JAX compilation):

* :class:`Path`: a piecewise-linear trajectory in mission time (the kinematic UAV is where the
  plan says, linear between nodes, so a flown path is exactly such a polyline);
* :class:`Prediction`: K predicted obstacles as polynomials with a coefficient covariance, the
  numpy twin of :class:`jaxavoid.problem.Obstacles` (same formulas as ``nlp.obstacle_safety``);
* :func:`check_conflict`: the closest predicted approach of a path to the predicted obstacles
  (dense sampling refined by golden-section search);
* :func:`true_min_distance`, :func:`prism_distances`: continuous-time minimum distances of a flown
  path to the ground-truth obstacles and to the room's prisms;
* braking profiles for the fallback.

Units are metres and seconds; positions are ``(..., 3)`` arrays.
"""

from __future__ import annotations

import dataclasses

import numpy as np

_GOLDEN = 0.6180339887498949


# ----------------------------------------------------------------------------- paths


@dataclasses.dataclass(frozen=True)
class Path:
    """Piecewise-linear trajectory: ``positions[i]`` at mission time ``times[i]`` (increasing)."""

    times: np.ndarray
    positions: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float).reshape(-1)
        p = np.asarray(self.positions, dtype=float).reshape(-1, 3)
        if t.shape[0] != p.shape[0] or t.shape[0] < 1:
            raise ValueError(f"path needs matching times {t.shape} and positions {p.shape}")
        if np.any(np.diff(t) < -1e-12):
            raise ValueError("path times must not decrease")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", p)

    @property
    def start(self) -> float:
        return float(self.times[0])

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def at(self, t) -> np.ndarray:
        """Positions ``(n, 3)`` at times ``t`` (clamped to the path's span)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.times.shape[0] == 1:
            return np.repeat(self.positions, t.shape[0], axis=0)
        return np.stack([np.interp(t, self.times, self.positions[:, a]) for a in range(3)], -1)

    def velocity(self, t) -> np.ndarray:
        """Velocity ``(n, 3)`` of the segment flown just before ``t`` (left-continuous), m/s.

        At the first node the first segment's velocity is returned; outside the span, zero.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((t.shape[0], 3))
        if self.times.shape[0] < 2:
            return out
        dt = np.diff(self.times)
        dp = np.diff(self.positions, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.where(dt[:, None] > 1e-12, dp / np.where(dt > 1e-12, dt, 1.0)[:, None], 0.0)
        idx = np.searchsorted(self.times, t, side="left") - 1
        idx = np.clip(idx, 0, len(dt) - 1)
        inside = (t >= self.times[0] - 1e-12) & (t <= self.times[-1] + 1e-12)
        out[inside] = v[idx[inside]]
        return out

    def speed_profile(self):
        """``(segment mid times, speeds)`` of the polyline, m/s (zero-length segments dropped)."""
        dt = np.diff(self.times)
        keep = dt > 1e-12
        dp = np.linalg.norm(np.diff(self.positions, axis=0), axis=-1)
        mid = 0.5 * (self.times[1:] + self.times[:-1])
        return mid[keep], dp[keep] / dt[keep]

    def slice(self, t0, t1) -> "Path":
        """The part of the path between ``t0`` and ``t1`` (end points interpolated)."""
        t0, t1 = max(float(t0), self.start), min(float(t1), self.end)
        if t1 < t0:
            t1 = t0
        inner = (self.times > t0 + 1e-12) & (self.times < t1 - 1e-12)
        times = np.concatenate([[t0], self.times[inner], [t1]])
        pos = np.concatenate([self.at(t0), self.positions[inner], self.at(t1)])
        return Path(times, pos)

    def shifted(self, dt) -> "Path":
        return Path(self.times + dt, self.positions)

    def resample(self, n: int, t0=None, t1=None):
        """``n`` positions at uniform times over ``[t0, t1]`` (default the whole path)."""
        t0 = self.start if t0 is None else t0
        t1 = self.end if t1 is None else t1
        t = np.linspace(t0, t1, n)
        return t, self.at(t)


def concat(paths) -> Path:
    """Joins paths end to start (duplicate junction nodes are dropped)."""
    paths = [p for p in paths if p is not None]
    times, pos = [paths[0].times], [paths[0].positions]
    for p in paths[1:]:
        t, q = p.times, p.positions
        if abs(t[0] - times[-1][-1]) < 1e-9 and np.allclose(q[0], pos[-1][-1], atol=1e-9):
            t, q = t[1:], q[1:]
        times.append(t)
        pos.append(q)
    return Path(np.concatenate(times), np.concatenate(pos))


def straight(start, end, t0, duration) -> Path:
    """The scheduled leg: constant speed from ``start`` (at ``t0``) to ``end`` in ``duration``."""
    return Path(np.array([t0, t0 + duration]), np.stack([np.asarray(start, float),
                                                         np.asarray(end, float)]))


def hover(point, t0, duration) -> Path:
    return Path(np.array([t0, t0 + duration]), np.stack([np.asarray(point, float)] * 2))


def lateral_deviation(positions, start, end) -> np.ndarray:
    """Horizontal distance of points from the line ``start -> end``, metres.

    The same quantity as :func:`jaxavoid.nlp.horizontal_deviation`.
    """
    positions = np.asarray(positions, float).reshape(-1, 3)
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = start[:2] - end[:2]
    length = np.linalg.norm(d)
    if length < 1e-9:
        return np.linalg.norm(positions[:, :2] - start[:2], axis=-1)
    rel = positions[:, :2] - end[:2]
    return np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / length


def vertical_deviation(positions, start, end) -> np.ndarray:
    """Height above the straight line's height profile (projected on the leg), metres."""
    positions = np.asarray(positions, float).reshape(-1, 3)
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = end - start
    s = np.clip((positions - start) @ d / max(float(d @ d), 1e-18), 0.0, 1.0)
    return positions[:, 2] - (start[2] + s * d[2])


# ----------------------------------------------------------------------------- predictions


def _powers(t, ncoef):
    t = np.asarray(t, float)
    out = [np.ones_like(t)]
    for _ in range(ncoef - 1):
        out.append(out[-1] * t)
    return np.stack(out, axis=-1)


@dataclasses.dataclass(frozen=True)
class Prediction:
    """Predicted obstacles in mission time: centre ``sum_i coeffs[k, a, i] (T - t_ref)^i``.

    The safety distance is ``d_safety[k] + inflation[k] * sigma_k(T)`` with
    ``sigma_k^2 = sum_a phi^T cov[k, a] phi`` (as :func:`jaxavoid.nlp.obstacle_safety`).
    """

    t_ref: float
    coeffs: np.ndarray  # (K, 3, D)
    cov: np.ndarray  # (K, 3, D, D)
    d_safety: np.ndarray  # (K,)
    inflation: np.ndarray  # (K,)
    mask: np.ndarray  # (K,) bool
    names: tuple = ()

    @classmethod
    def from_obstacles(cls, obstacles, t_ref, names=()):
        """From a :class:`jaxavoid.problem.Obstacles` whose time 0 is mission time ``t_ref``."""
        return cls(
            t_ref=float(t_ref),
            coeffs=np.asarray(obstacles.coeffs, float),
            cov=np.asarray(obstacles.cov, float),
            d_safety=np.asarray(obstacles.d_safety, float),
            inflation=np.asarray(obstacles.inflation, float),
            mask=np.asarray(obstacles.mask, bool),
            names=tuple(names),
        )

    def centres(self, T) -> np.ndarray:
        """``(n, K, 3)`` predicted centres at mission times ``T``."""
        phi = _powers(np.atleast_1d(T) - self.t_ref, self.coeffs.shape[-1])
        return np.einsum("kad,nd->nka", self.coeffs, phi)

    def sigma(self, T) -> np.ndarray:
        """``(n, K)`` standard deviation of the predicted centre (all axes together)."""
        phi = _powers(np.atleast_1d(T) - self.t_ref, self.coeffs.shape[-1])
        var = np.einsum("nd,kade,ne->nk", phi, self.cov, phi)
        return np.sqrt(np.maximum(var, 0.0))

    def axis_sigma(self, T) -> np.ndarray:
        """``(n, K, 3)`` standard deviation per axis of the predicted centre."""
        phi = _powers(np.atleast_1d(T) - self.t_ref, self.coeffs.shape[-1])
        var = np.einsum("nd,kade,ne->nka", phi, self.cov, phi)
        return np.sqrt(np.maximum(var, 0.0))

    def safety(self, T) -> np.ndarray:
        """``(n, K)`` safety distance in force at mission times ``T``."""
        return self.d_safety[None] + self.inflation[None] * self.sigma(T)

    def velocity(self, T) -> np.ndarray:
        """``(n, K, 3)`` predicted velocity at mission times ``T``."""
        d = self.coeffs.shape[-1]
        if d < 2:
            return np.zeros((np.atleast_1d(T).shape[0],) + self.coeffs.shape[:2])
        deriv = self.coeffs[..., 1:] * np.arange(1, d)
        phi = _powers(np.atleast_1d(T) - self.t_ref, d - 1)
        return np.einsum("kad,nd->nka", deriv, phi)


def _golden(fun, lo, hi, iterations=50):
    """Elementwise minimiser of unimodal ``fun`` on ``[lo, hi]`` (arrays); returns (x, f(x))."""
    a, b = np.asarray(lo, float).copy(), np.asarray(hi, float).copy()
    for _ in range(iterations):
        c = b - _GOLDEN * (b - a)
        d = a + _GOLDEN * (b - a)
        left = fun(c) < fun(d)
        a, b = np.where(left, a, c), np.where(left, d, b)
    x = 0.5 * (a + b)
    return x, fun(x)


@dataclasses.dataclass(frozen=True)
class ConflictInfo:
    """Closest predicted approach of a path to predicted obstacles.

    Attributes:
      conflict: some margin ``distance - safety`` is negative.
      obstacle: slot of the obstacle with the smallest margin (-1: none active).
      time: mission time of that smallest margin, s. margin: its value, metres.
      uav_position, obstacle_position: ``(3,)`` at that time. distance, safety: metres.
      entry_time: first mission time with a negative margin (NaN if none).
      margins: ``(K,)`` smallest margin per slot (inf for masked slots).
    """

    conflict: bool
    obstacle: int
    time: float
    margin: float
    uav_position: np.ndarray
    obstacle_position: np.ndarray
    distance: float
    safety: float
    entry_time: float
    margins: np.ndarray

    def as_dict(self):
        return {
            "conflict": bool(self.conflict),
            "obstacle_slot": int(self.obstacle),
            "conflict_time": _f(self.time),
            "margin": _f(self.margin),
            "distance": _f(self.distance),
            "safety": _f(self.safety),
            "entry_time": _f(self.entry_time),
            "uav_position": _list(self.uav_position),
            "obstacle_position": _list(self.obstacle_position),
        }


def _f(x):
    x = float(x)
    return x if np.isfinite(x) else None


def _list(v):
    return [round(float(x), 6) for x in np.asarray(v).reshape(-1)]


def check_conflict(path: Path, pred: Prediction, t0=None, t1=None, step=0.02) -> ConflictInfo:
    """Closest approach of ``path`` over ``[t0, t1]`` to the predicted obstacles.

    The margin ``|p(T) - o_k(T)| - d_k(T)`` is sampled every ``step`` seconds (path nodes
    included) and each obstacle's smallest sample refined by golden-section search on its two
    neighbouring intervals.
    """
    t0 = path.start if t0 is None else max(float(t0), path.start)
    t1 = path.end if t1 is None else float(t1)
    k = pred.coeffs.shape[0]
    n = max(int(np.ceil((t1 - t0) / step)) + 1, 2)
    grid = np.linspace(t0, t1, n)
    nodes = path.times[(path.times > t0) & (path.times < t1)]
    grid = np.unique(np.concatenate([grid, nodes]))

    def margins(T):
        gap = path.at(T)[:, None, :] - pred.centres(T)
        m = np.linalg.norm(gap, axis=-1) - pred.safety(T)
        return np.where(pred.mask[None], m, np.inf)

    m = margins(grid)
    if not np.any(pred.mask):
        return ConflictInfo(False, -1, float("nan"), float("inf"), path.at(t0)[0],
                            np.full(3, np.nan), float("inf"), float("nan"), float("nan"),
                            np.full(k, np.inf))
    idx = np.argmin(m, axis=0)
    best_t = grid[idx]
    best_m = m[idx, np.arange(k)]
    # refine every obstacle on both neighbouring intervals at once (vectorised golden search)
    nbs = np.concatenate([np.clip(idx - 1, 0, len(grid) - 1), np.clip(idx + 1, 0, len(grid) - 1)])
    here = np.concatenate([idx, idx])
    lo, hi = np.minimum(grid[here], grid[nbs]), np.maximum(grid[here], grid[nbs])
    slot = np.tile(np.arange(k), 2)
    near = np.tile(pred.mask & (best_m < 1.0), 2)  # far obstacles: the samples are enough
    if near.any():
        slot, lo, hi = slot[near], lo[near], hi[near]
        rows = np.arange(slot.size)
        x, fx = _golden(lambda q: margins(q)[rows, slot], lo, hi, 24)
        for i, j in enumerate(slot):
            if fx[i] < best_m[j]:
                best_m[j], best_t[j] = fx[i], x[i]
    best_m = np.where(pred.mask, best_m, np.inf)
    j = int(np.argmin(best_m))
    t_star = float(best_t[j])
    p = path.at(t_star)[0]
    o = pred.centres(t_star)[0, j]
    neg = np.min(m, axis=1) < 0
    entry = float(grid[np.argmax(neg)]) if np.any(neg) or best_m[j] < 0 else float("nan")
    if not np.any(neg) and best_m[j] < 0:
        entry = t_star
    return ConflictInfo(
        conflict=bool(best_m[j] < 0),
        obstacle=j,
        time=t_star,
        margin=float(best_m[j]),
        uav_position=p,
        obstacle_position=o,
        distance=float(np.linalg.norm(p - o)),
        safety=float(pred.safety(t_star)[0, j]),
        entry_time=entry,
        margins=best_m,
    )


# ----------------------------------------------------------------------------- ground truth


def true_min_distance(path: Path, position_fn, breaks=(), t0=None, t1=None, step=0.002):
    """Continuous-time minimum of ``|p(T) - o(T)|`` over ``[t0, t1]``.

    ``position_fn(T (n,)) -> (n, 3)`` is the obstacle's true centre (piecewise smooth, with kinks
    only at ``breaks``). Sampling every ``step`` seconds (path nodes and ``breaks`` included), then
    golden-section refinement on the two intervals around the best sample.

    Returns ``(distance, time)``.
    """
    t0 = path.start if t0 is None else float(t0)
    t1 = path.end if t1 is None else float(t1)
    n = max(int(np.ceil((t1 - t0) / step)) + 1, 2)
    extra = np.concatenate([path.times, np.asarray(breaks, float)])
    grid = np.unique(np.concatenate([np.linspace(t0, t1, n), extra[(extra > t0) & (extra < t1)]]))

    def dist(T):
        T = np.atleast_1d(T)
        return np.linalg.norm(path.at(T) - position_fn(T), axis=-1)

    d = dist(grid)
    i = int(np.argmin(d))
    best_d, best_t = float(d[i]), float(grid[i])
    for nb in (i - 1, i + 1):
        if 0 <= nb < len(grid):
            lo, hi = sorted((grid[i], grid[nb]))
            x, fx = _golden(dist, np.array([lo]), np.array([hi]), 40)
            if fx[0] < best_d:
                best_d, best_t = float(fx[0]), float(x[0])
    return best_d, best_t


def point_box_distance(points, centers, halves):
    """Signed distance of points ``(..., 3)`` to boxes (broadcast), negative inside."""
    q = np.abs(points - centers) - halves
    outside = np.sqrt(np.sum(np.maximum(q, 0.0) ** 2, axis=-1))
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


def segment_box_distance(p0, p1, centers, halves, iterations=60):
    """Minimum signed distance of segments ``p0 -> p1`` ``(S, 3)`` to boxes ``(P, 3)``: ``(S, P)``.

    The signed distance to a convex box is convex along a segment: golden-section search.
    """
    p0 = np.asarray(p0, float)[:, None, :]
    p1 = np.asarray(p1, float)[:, None, :]
    c = np.asarray(centers, float)[None]
    h = np.asarray(halves, float)[None]
    shape = (p0.shape[0], c.shape[1])

    def along(s):
        return point_box_distance(p0 + s[..., None] * (p1 - p0), c, h)

    _, mid = _golden(along, np.zeros(shape), np.ones(shape), iterations)
    return np.minimum(np.minimum(along(np.zeros(shape)), along(np.ones(shape))), mid)


def prism_distances(path: Path, centers, halves, clearance=0.0):
    """Per prism: minimum distance of the path to the prism and to the prism inflated by
    ``clearance`` (signed, negative inside), metres; ``(P,)`` each."""
    pos = path.positions
    if pos.shape[0] < 2:
        pos = np.concatenate([pos, pos])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pos, axis=0), axis=-1) > 1e-12])
    pos = pos[keep]
    if pos.shape[0] < 2:
        pos = np.concatenate([pos, pos])
    raw = segment_box_distance(pos[:-1], pos[1:], centers, halves).min(axis=0)
    infl = segment_box_distance(pos[:-1], pos[1:], centers, np.asarray(halves) + clearance)
    return raw, infl.min(axis=0)


def segment_hits_box(p0, p1, centers, halves):
    """Does each segment ``(S, 3)`` cross each open box ``(P, 3)``? ``(S, P)`` bool (slab test)."""
    p0 = np.asarray(p0, float)[:, None, :]
    d = np.asarray(p1, float)[:, None, :] - p0
    lo = np.asarray(centers)[None] - np.asarray(halves)[None] - p0
    hi = np.asarray(centers)[None] + np.asarray(halves)[None] - p0
    parallel = np.abs(d) < 1e-15
    safe = np.where(parallel, 1.0, d)
    ta, tb = lo / safe, hi / safe
    near = np.where(parallel, -np.inf, np.minimum(ta, tb))
    far = np.where(parallel, np.inf, np.maximum(ta, tb))
    ok_par = np.all(np.where(parallel, (lo < 0) & (hi > 0), True), axis=-1)
    enter = np.maximum(near.max(axis=-1), 0.0)
    leave = np.minimum(far.min(axis=-1), 1.0)
    return ok_par & (enter < leave)


# ----------------------------------------------------------------------------- braking


def brake_along(path: Path, t0: float, speed0: float, decel: float, dt=0.05) -> Path:
    """Decelerate at ``decel`` along ``path`` from mission time ``t0`` (speed ``speed0``) to rest.

    The braking follows the path's geometry (so it stays where the plan was cleared of prisms);
    it stops at the path's end at the latest. Returns the braking path, ending at rest.
    """
    rest = path.slice(t0, path.end)
    pts = rest.positions
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=-1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(arc[-1])
    stop_dist = speed0 * speed0 / (2.0 * decel) if decel > 0 else 0.0
    dist = min(stop_dist, total)
    # time to cover dist under constant deceleration from speed0
    if speed0 <= 1e-9 or dist <= 1e-9:
        return hover(pts[0], t0, 0.0)
    disc = max(speed0 * speed0 - 2.0 * decel * dist, 0.0)
    duration = (speed0 - np.sqrt(disc)) / decel
    n = max(int(np.ceil(duration / dt)), 2) + 1
    tau = np.linspace(0.0, duration, n)
    s = np.minimum(speed0 * tau - 0.5 * decel * tau * tau, dist)
    p = np.stack([np.interp(s, arc, pts[:, a]) for a in range(3)], -1)
    return Path(t0 + tau, p)


def brake_straight(point, velocity, t0: float, decel: float, dt=0.05) -> Path:
    """Decelerate at ``decel`` along the current velocity direction to rest."""
    v = np.asarray(velocity, float)
    speed = float(np.linalg.norm(v))
    if speed <= 1e-9:
        return hover(point, t0, 0.0)
    duration = speed / decel
    n = max(int(np.ceil(duration / dt)), 2) + 1
    tau = np.linspace(0.0, duration, n)
    s = speed * tau - 0.5 * decel * tau * tau
    return Path(t0 + tau, np.asarray(point, float)[None] + s[:, None] * (v / speed)[None])


def max_acceleration(path: Path, v_in=None) -> float:
    """Largest velocity change per unit time between consecutive segments (m/s^2)."""
    if path.times.shape[0] < 3:
        return 0.0
    dt = np.diff(path.times)
    keep = dt > 1e-12
    v = np.diff(path.positions, axis=0)[keep] / dt[keep][:, None]
    mid = 0.5 * (path.times[1:] + path.times[:-1])[keep]
    if v.shape[0] < 2:
        return 0.0
    dv = np.linalg.norm(np.diff(v, axis=0), axis=-1)
    return float(np.max(dv / np.maximum(np.diff(mid), 1e-12)))
