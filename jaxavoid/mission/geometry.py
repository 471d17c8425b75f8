"""Numpy geometry of the mission runner on flown paths (:class:`~jaxavoid.world.path.Path`).

Everything here runs on the host in numpy (no JAX compilation):

* :func:`lateral_deviation`, :func:`vertical_deviation`: how far a path strays from its leg;
* :func:`true_min_distance`, :func:`prism_distances`: continuous-time minimum distances of a flown
  path to the ground-truth obstacles and to the room's prisms (golden-section refinement by
  :func:`jaxavoid.nlp.numerics.golden_section`, which runs numpy input on the host);
* braking profiles for the fallback and their largest deceleration.

Units are metres and seconds; positions are ``(..., 3)`` arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..nlp.numerics import golden_min, golden_section
from ..world.path import Path, concat, hover


def lateral_deviation(positions: ArrayLike, start: ArrayLike, end: ArrayLike) -> np.ndarray:
    """Horizontal distance ``(n,)`` m of points ``(n, 3)`` from the line ``start -> end``.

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


def vertical_deviation(positions: ArrayLike, start: ArrayLike, end: ArrayLike) -> np.ndarray:
    """Height ``(n,)`` m of points ``(n, 3)`` above the straight line's height profile
    (projected on the leg ``start -> end``)."""
    positions = np.asarray(positions, float).reshape(-1, 3)
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = end - start
    s = np.clip((positions - start) @ d / max(float(d @ d), 1e-18), 0.0, 1.0)
    return positions[:, 2] - (start[2] + s * d[2])


# ----------------------------------------------------------------------------- ground truth


def true_min_distance(path: Path, position_fn: Callable[[np.ndarray], np.ndarray],
                      breaks: Sequence[float] = (), t0: float | None = None,
                      t1: float | None = None, step: float = 0.002) -> tuple[float, float]:
    """Continuous-time minimum of ``|p(T) - o(T)|`` over ``[t0, t1]``.

    ``position_fn(T (n,)) -> (n, 3)`` is the obstacle's true centre (piecewise smooth, with kinks
    only at ``breaks``). Sampling every ``step`` seconds (path nodes and ``breaks`` included), then
    golden-section refinement on the two intervals around the best sample.

    Returns ``(distance m, time s)``.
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
            x, fx = golden_section(dist, np.array([lo]), np.array([hi]), 40)
            if fx[0] < best_d:
                best_d, best_t = float(fx[0]), float(x[0])
    return best_d, best_t


def point_box_distance(points: ArrayLike, centers: ArrayLike, halves: ArrayLike) -> np.ndarray:
    """Signed distance ``(...)`` m of points ``(..., 3)`` to boxes (centres and half sizes
    ``(..., 3)``, broadcast), negative inside."""
    q = np.abs(np.asarray(points) - centers) - halves
    outside = np.sqrt(np.sum(np.maximum(q, 0.0) ** 2, axis=-1))
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


def segment_box_distance(p0: ArrayLike, p1: ArrayLike, centers: ArrayLike, halves: ArrayLike,
                         iterations: int = 60) -> np.ndarray:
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

    return golden_min(along, np.zeros(shape), np.ones(shape), iterations)


def prism_distances(path: Path, centers: ArrayLike, halves: ArrayLike,
                    clearance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Per prism ``(P, 3)`` boxes: minimum distance of the path to the prism and to the prism
    inflated by ``clearance`` m (signed, negative inside), metres; ``(P,)`` each."""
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


# ----------------------------------------------------------------------------- braking


def brake_along(path: Path, t0: float, speed0: float, decel: float, dt: float = 0.05) -> Path:
    """Decelerate at ``decel`` m/s^2 along ``path`` from time ``t0`` s (speed ``speed0`` m/s).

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


def brake_straight(point: ArrayLike, velocity: ArrayLike, t0: float, decel: float,
                   dt: float = 0.05) -> Path:
    """Decelerate at ``decel`` m/s^2 from ``point`` ``(3,)`` m along ``velocity`` ``(3,)`` m/s
    to rest, starting at ``t0`` s (nodes every ``dt`` s)."""
    v = np.asarray(velocity, float)
    speed = float(np.linalg.norm(v))
    if speed <= 1e-9 or speed < 1e-3 * decel:  # a stop within a millisecond: already at rest
        return hover(point, t0, 0.0)  # (its nodes microseconds apart would carry round-off)
    duration = speed / decel
    n = max(int(np.ceil(duration / dt)), 2) + 1
    tau = np.linspace(0.0, duration, n)
    s = speed * tau - 0.5 * decel * tau * tau
    return Path(t0 + tau, np.asarray(point, float)[None] + s[:, None] * (v / speed)[None])


def evade(point: ArrayLike, velocity: ArrayLike, t0: float, target: ArrayLike, push: float,
          decel: float, dt: float = 0.05) -> Path:
    """An evasive stop: from ``point`` ``(3,)`` m at ``velocity`` ``(3,)`` m/s and time ``t0`` s,
    steer towards the ``target`` velocity ``(3,)`` m/s at ``decel`` m/s^2 (a constant
    acceleration along ``target - velocity``), fly on at ``target`` once it is reached, and
    after ``push`` s in all brake straight to rest at ``decel`` m/s^2.

    The velocity moves on the straight line from ``velocity`` to ``target``, so the speed never
    exceeds the larger of their norms, and the acceleration never exceeds ``decel``."""
    p0, v0, vt = (np.asarray(x, float) for x in (point, velocity, target))
    dv = vt - v0
    gap = float(np.linalg.norm(dv))
    push = float(push) if push >= 1e-3 else 0.0  # a push under a millisecond is no push
    steer = min(gap / decel, push) if decel > 0 else 0.0
    a = decel * dv / gap if gap > 1e-12 else np.zeros(3)
    parts = []
    if steer >= 1e-3:
        t = np.linspace(0.0, steer, max(int(np.ceil(steer / dt)), 1) + 1)
        parts.append(Path(t0 + t, p0[None] + t[:, None] * v0[None]
                          + 0.5 * t[:, None] ** 2 * a[None]))
    else:
        steer = 0.0
    p1, v1 = p0 + steer * v0 + 0.5 * steer * steer * a, v0 + steer * a
    coast = push - steer
    if coast >= 1e-3:
        t = np.linspace(0.0, coast, max(int(np.ceil(coast / dt)), 1) + 1)
        parts.append(Path(t0 + steer + t, p1[None] + t[:, None] * v1[None]))
    else:
        coast = 0.0
    rest = brake_straight(p1 + coast * v1, v1, t0 + steer + coast, decel, dt)
    return concat(parts + [rest]) if parts else rest


def headings(count: int, horizontal_only: bool) -> list[tuple[str, np.ndarray]]:
    """``(name, unit vector (3,))`` of ``count`` evenly spaced horizontal headings, named
    ``"<degrees> deg"`` from +x; unless ``horizontal_only``, each also 45 degrees up and down
    (``"<degrees> deg up"``, ``"... down"``)."""
    out = []
    for k in range(count):
        angle = 2.0 * np.pi * k / count
        h = np.array([np.cos(angle), np.sin(angle), 0.0])
        name = f"{360 * k / count:g} deg"
        out.append((name, h))
        if not horizontal_only:
            out += [(name + " up", (h + [0, 0, 1]) / np.sqrt(2.0)),
                    (name + " down", (h - [0, 0, 1]) / np.sqrt(2.0))]
    return out


def max_acceleration(path: Path) -> float:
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
