"""Exact separation between UAVs flying piecewise-linear plans in time.

Another UAV's plan is not a prediction: its nodes and their times are known, and between
nodes it flies a straight line at constant velocity. Two such plans therefore have a relative
position that is piecewise linear in time, with breaks at the union of both plans' node
times. On each piece the squared distance is a quadratic in time, minimised in closed form.
This module computes that minimum exactly, on the host (numpy), independently of the
solver's smoothed constraint rows: it is the check that a deconflicted fleet is really
separated.

Units: seconds and metres. A path is a :class:`TimedPath` of ``(M,)`` times and ``(M, 3)``
nodes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike

from ..errors import FleetError


@dataclasses.dataclass(frozen=True)
class TimedPath:
    """A plan flown at constant velocity between nodes.

    Attributes:
      times: ``(M,)`` strictly increasing node times, seconds (M >= 1; one node is a hover).
      nodes: ``(M, 3)`` positions at those times, metres.

    Raises FleetError on wrong shapes, non-finite values or times that do not increase.
    """

    times: np.ndarray
    nodes: np.ndarray

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=float).reshape(-1)
        nodes = np.asarray(self.nodes, dtype=float)
        if nodes.ndim != 2 or nodes.shape != (times.size, 3) or times.size == 0:
            raise FleetError("path.nodes", f"<array of shape {nodes.shape}>",
                             f"must be ({times.size}, 3): one node per time")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(nodes))):
            raise FleetError("path", "non-finite values", "times and nodes must be finite")
        if np.any(np.diff(times) <= 0):
            raise FleetError("path.times", times.tolist()[:8], "must strictly increase")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "nodes", nodes)

    def position(self, t: ArrayLike) -> np.ndarray:
        """``(T, 3)`` positions at times ``t (T,)`` inside the path's span, metres (held at the
        end nodes outside it)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        return np.stack([np.interp(t, self.times, self.nodes[:, k]) for k in range(3)], axis=1)

    def held(self, start: float, end: float) -> TimedPath:
        """The path hovering at its first node from ``start`` and at its last node until
        ``end`` (s), where those lie outside its span."""
        times, nodes = self.times, self.nodes
        if start < times[0]:
            times, nodes = np.r_[start, times], np.vstack([nodes[:1], nodes])
        if end > times[-1]:
            times, nodes = np.r_[times, end], np.vstack([nodes, nodes[-1:]])
        return TimedPath(times, nodes)


@dataclasses.dataclass(frozen=True)
class Approach:
    """The closest approach of two paths over the time both are flown.

    Attributes:
      distance: the minimum distance between the two positions, metres (``inf`` when the
        paths share no time).
      time: when it happens, seconds (``nan`` without a shared time).
      point_a, point_b: ``(3,)`` the two positions then, metres.
    """

    distance: float
    time: float
    point_a: np.ndarray
    point_b: np.ndarray


def closest_approach(a: TimedPath, b: TimedPath, *, hold: bool = False) -> Approach:
    """The exact minimum distance between ``a`` and ``b`` at equal times.

    Only the time both paths span counts, unless ``hold``: then each path hovers at its end
    nodes over the other's span too (a UAV waiting to start or hovering at its goal).
    """
    if hold:
        start, end = min(a.times[0], b.times[0]), max(a.times[-1], b.times[-1])
        a, b = a.held(start, end), b.held(start, end)
    t0, t1 = max(a.times[0], b.times[0]), min(a.times[-1], b.times[-1])
    if t1 < t0:
        return Approach(np.inf, np.nan, np.full(3, np.nan), np.full(3, np.nan))
    cuts = np.union1d(a.times, b.times)
    cuts = np.union1d(cuts[(cuts > t0) & (cuts < t1)], [t0, t1])
    u = cuts[:-1] if cuts.size > 1 else cuts
    v = cuts[1:] if cuts.size > 1 else cuts
    r0 = a.position(u) - b.position(u)
    dr = (a.position(v) - b.position(v)) - r0
    den = np.einsum("ij,ij->i", dr, dr)
    s = np.where(den > 0, -np.einsum("ij,ij->i", r0, dr) / np.where(den > 0, den, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    gap = np.linalg.norm(r0 + s[:, None] * dr, axis=1)
    k = int(np.argmin(gap))
    t = float(u[k] + s[k] * (v[k] - u[k]))
    return Approach(float(gap[k]), t, a.position([t])[0], b.position([t])[0])


def pairwise_approaches(paths: list[TimedPath], *,
                        hold: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(distance (P, P), time (P, P))`` of the closest approach of every pair of ``paths``
    (see :func:`closest_approach`); the diagonal is ``inf`` / ``nan``."""
    n = len(paths)
    dist, when = np.full((n, n), np.inf), np.full((n, n), np.nan)
    for i in range(n):
        for j in range(i + 1, n):
            ap = closest_approach(paths[i], paths[j], hold=hold)
            dist[i, j] = dist[j, i] = ap.distance
            when[i, j] = when[j, i] = ap.time
    return dist, when


def conflicts(paths: list[TimedPath], separation: ArrayLike, *,
              hold: bool = False) -> list[tuple[int, int, float, float]]:
    """``[(i, j, distance, time), ...]`` of the pairs closer than their required separation.

    ``separation`` is a ``(P, P)`` array of required distances (m), or one number for every
    pair; for UAVs of radii ``r_i`` with a margin ``m`` it is ``r_i + r_j + m``.
    """
    n = len(paths)
    need = np.broadcast_to(np.asarray(separation, dtype=float), (n, n))
    if not np.all(np.isfinite(need)) or np.any(need < 0):
        raise FleetError("separation", np.asarray(separation).tolist(),
                         "must be finite and >= 0 (m)")
    dist, when = pairwise_approaches(paths, hold=hold)
    return [(i, j, float(dist[i, j]), float(when[i, j]))
            for i in range(n) for j in range(i + 1, n) if dist[i, j] < need[i, j]]
