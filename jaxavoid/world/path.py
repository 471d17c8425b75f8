"""Piecewise-linear trajectories in time: what a kinematic UAV flies, and what is exported.

A :class:`Path` holds ``positions (n, 3)`` metres at increasing ``times (n,)`` seconds and is
linear between its nodes. The mission runner flies plans as paths and joins them into the flown
path; :mod:`jaxavoid.output.export` writes paths as CSV samples and QGroundControl waypoints.
It lives in ``world`` because nothing in it is mission-specific: it is the shape of a flight in
the room, read by the mission (which makes paths), perception (conflict checks along a path)
and output (which writes them). Everything is numpy on the host.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

from ..errors import PathError


@dataclasses.dataclass(frozen=True)
class Path:
    """Piecewise-linear trajectory: ``positions[i]`` (metres) at time ``times[i]`` (seconds).

    Attributes:
      times: ``(n,)`` non-decreasing times, s (n >= 1).
      positions: ``(n, 3)`` positions, m.

    Raises:
      PathError: times and positions of different lengths, none, or decreasing times.
    """

    times: np.ndarray
    positions: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float).reshape(-1)
        p = np.asarray(self.positions, dtype=float).reshape(-1, 3)
        if t.shape[0] != p.shape[0] or t.shape[0] < 1:
            raise PathError("path.times", t.shape,
                            f"needs one time per position (positions {p.shape}) and at least one")
        if np.any(np.diff(t) < -1e-12):
            raise PathError("path.times", t.tolist(), "must not decrease")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", p)

    @property
    def start(self) -> float:
        """First time, s."""
        return float(self.times[0])

    @property
    def end(self) -> float:
        """Last time, s."""
        return float(self.times[-1])

    def at(self, t: ArrayLike) -> np.ndarray:
        """Positions ``(n, 3)`` m at times ``t`` ``(n,)`` s (clamped to the path's span)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.times.shape[0] == 1:
            return np.repeat(self.positions, t.shape[0], axis=0)
        return np.stack([np.interp(t, self.times, self.positions[:, a]) for a in range(3)], -1)

    def velocity(self, t: ArrayLike) -> np.ndarray:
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

    def speed_profile(self) -> tuple[np.ndarray, np.ndarray]:
        """``(segment mid times (s,), speeds (s,))`` of the polyline, s and m/s (zero-length
        segments dropped)."""
        dt = np.diff(self.times)
        keep = dt > 1e-12
        dp = np.linalg.norm(np.diff(self.positions, axis=0), axis=-1)
        mid = 0.5 * (self.times[1:] + self.times[:-1])
        return mid[keep], dp[keep] / dt[keep]

    def slice(self, t0: float, t1: float) -> Path:
        """The part of the path between ``t0`` and ``t1`` s (end points interpolated)."""
        t0, t1 = max(float(t0), self.start), min(float(t1), self.end)
        if t1 < t0:
            t1 = t0
        inner = (self.times > t0 + 1e-12) & (self.times < t1 - 1e-12)
        times = np.concatenate([[t0], self.times[inner], [t1]])
        pos = np.concatenate([self.at(t0), self.positions[inner], self.at(t1)])
        return Path(times, pos)

    def resample(self, n: int, t0: float | None = None,
                 t1: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(times (n,), positions (n, 3))`` at uniform times over ``[t0, t1]`` (default the
        whole path)."""
        t0 = self.start if t0 is None else t0
        t1 = self.end if t1 is None else t1
        t = np.linspace(t0, t1, n)
        return t, self.at(t)


def concat(paths: Iterable[Path | None]) -> Path:
    """Joins paths end to start (duplicate junction nodes are dropped; ``None`` is skipped)."""
    paths = [p for p in paths if p is not None]
    times, pos = [paths[0].times], [paths[0].positions]
    for p in paths[1:]:
        t, q = p.times, p.positions
        if abs(t[0] - times[-1][-1]) < 1e-9 and np.allclose(q[0], pos[-1][-1], atol=1e-9):
            t, q = t[1:], q[1:]
        times.append(t)
        pos.append(q)
    return Path(np.concatenate(times), np.concatenate(pos))


def straight(start: ArrayLike, end: ArrayLike, t0: float, duration: float) -> Path:
    """Constant speed from ``start`` ``(3,)`` m at ``t0`` s to ``end`` ``(3,)`` m in
    ``duration`` s (the scheduled leg)."""
    return Path(np.array([t0, t0 + duration]), np.stack([np.asarray(start, float),
                                                         np.asarray(end, float)]))


def hover(point: ArrayLike, t0: float, duration: float) -> Path:
    """At rest at ``point`` ``(3,)`` m from ``t0`` for ``duration`` s."""
    return Path(np.array([t0, t0 + duration]), np.stack([np.asarray(point, float)] * 2))
