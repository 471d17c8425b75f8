"""References a multirotor can follow: the plan averaged over a short window, and straight legs
with speed ramps.

A plan (:class:`~jaxavoid.world.path.Path`) is linear between its nodes, so its velocity jumps
at every node. :class:`Reference` gives the controller the plan averaged with a triangular
window of half-width ``h`` (``smoothing_s`` of the vehicle file), ``p_ref = p * w_h``. With
``P1`` and ``P2`` the first and second primitives of the plan, this is

* position ``(P2(t + h) - 2 P2(t) + P2(t - h)) / h^2``,
* velocity ``(P1(t + h) - 2 P1(t) + P1(t - h)) / h^2``,
* acceleration ``(p(t + h) - 2 p(t) + p(t - h)) / h^2``: the plan's second difference, which
  is what the NLP bounds by ``a_max``;

a curve with continuous acceleration and bounded jerk, within about ``a h^2 / 12`` of the plan
at its corners, with no lag (the window is centred; plans are known ahead). Beyond its ends
the plan is continued with the given velocities (default: its first and last segments'), so a
plan starting from the measured velocity starts without a jump.

The tracking error the simulator reports is measured against the plan itself, not the average.

:func:`ramped_straight` is the straight leg of a mission flown with dynamics: along the line,
from the current speed along it to a cruise speed and (where the UAV stops at the leg's end)
down to rest, at the acceleration limit; the cruise speed keeps the scheduled duration where
the limits allow it, else the leg is flown as fast as they allow.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ..world.path import Path


class Reference:
    """The averaged plan of ``path`` (see the module docstring).

    Args:
      path: the plan. smoothing: the window's half-width h, s.
      v_before, v_after: ``(3,)`` m/s velocities that continue the plan before its start and
        after its end (default: its first and last segments' velocities).
    """

    def __init__(self, path: Path, smoothing: float, v_before: ArrayLike | None = None,
                 v_after: ArrayLike | None = None):
        h = float(smoothing)
        t, p = path.times, path.positions
        keep = np.concatenate([[True], np.diff(t) > 1e-9])
        t, p = t[keep] - path.start, p[keep]
        if t.shape[0] == 1:
            t, p = np.array([t[0], t[0] + 1e-6]), np.stack([p[0], p[0]])
        v = np.diff(p, axis=0) / np.diff(t)[:, None]
        first = v[0] if v_before is None else np.asarray(v_before, float)
        last = v[-1] if v_after is None else np.asarray(v_after, float)
        pad = 2.0 * h + 1.0
        self.times = np.concatenate([[t[0] - pad], t, [t[-1] + pad]])
        self.positions = np.concatenate([[p[0] - first * pad], p, [p[-1] + last * pad]])
        self.velocities = np.concatenate([first[None], v, last[None]])  # segment velocities
        dt = np.diff(self.times)[:, None]
        n = self.times.shape[0]
        self.first = np.zeros((n, 3))  # P1 at the nodes
        self.second = np.zeros((n, 3))  # P2 at the nodes
        for k in range(n - 1):
            pk, vk, d = self.positions[k], self.velocities[k], dt[k]
            self.first[k + 1] = self.first[k] + pk * d + 0.5 * vk * d * d
            self.second[k + 1] = (self.second[k] + self.first[k] * d + 0.5 * pk * d * d
                                  + vk * d ** 3 / 6.0)
        self.h = h
        self.path = path
        self.origin = path.start

    def _values(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(p, P1, P2)``, each ``(n, 3)``, at local times ``t`` ``(n,)``."""
        k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0,
                    self.times.shape[0] - 2)
        tau = (t - self.times[k])[:, None]
        pk, vk, first = self.positions[k], self.velocities[k], self.first[k]
        p = pk + vk * tau
        p1 = first + pk * tau + 0.5 * vk * tau * tau
        p2 = self.second[k] + first * tau + 0.5 * pk * tau * tau + vk * tau ** 3 / 6.0
        return p, p1, p2

    def planned(self, t: ArrayLike) -> np.ndarray:
        """The plan's own positions ``(n, 3)`` at times ``t`` ``(n,)`` s (held at its ends), m."""
        t = np.clip(np.atleast_1d(np.asarray(t, float)), self.path.start, self.path.end)
        return self._values(t - self.origin)[0]

    def sample(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(positions m, velocities m/s, accelerations m/s^2)``, each ``(n, 3)``, of the
        reference at times ``t`` ``(n,)`` s."""
        t = np.atleast_1d(np.asarray(t, float)) - self.origin
        h = self.h
        lo, mid, hi = self._values(t - h), self._values(t), self._values(t + h)
        scale = 1.0 / (h * h)
        return tuple((hi[i] - 2.0 * mid[i] + lo[i]) * scale for i in (2, 1, 0))

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(position m, velocity m/s, acceleration m/s^2)``, each ``(3,)``, at ``t`` s."""
        return tuple(x[0] for x in self.sample(t))


def _ramp_time(length: float, u0: float, cruise: float, u1: float, a: float) -> float:
    """Duration of the ramp ``u0 -> cruise -> u1`` over ``length`` m (ramps at ``a``)."""
    ramps = (abs(cruise * cruise - u0 * u0) + abs(cruise * cruise - u1 * u1)) / (2.0 * a)
    return (abs(cruise - u0) + abs(cruise - u1)) / a + max(length - ramps, 0.0) / cruise


def ramped_straight(start: ArrayLike, end: ArrayLike, t0: float, duration: float, v_max: float,
                    a_max: float, v_start: ArrayLike | None = None, stop: bool = True,
                    sample_s: float = 0.05) -> Path:
    """The straight leg from ``start`` to ``end`` ``(3,)`` m departing at ``t0`` s with speed
    ramps at ``a_max`` m/s^2 (see the module docstring), sampled every ``sample_s`` s.

    ``v_start`` ``(3,)`` m/s: its component along the leg is the initial speed (default 0);
    ``stop``: come to rest at ``end`` (else arrive at the cruise speed). The cruise speed is
    at most ``v_max`` and makes the leg last ``duration`` s where possible.
    """
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = end - start
    length = float(np.linalg.norm(d))
    if length < 1e-9:
        return Path(np.array([t0, t0 + max(duration, 0.0)]), np.stack([start, start]))
    u = d / length
    u0 = float(np.clip(0.0 if v_start is None else np.asarray(v_start, float) @ u, 0.0, v_max))
    a = float(a_max)
    # highest speed reachable and left in time to stop (or to keep) within the length
    peak = math.sqrt(max(a * length + 0.5 * u0 * u0, 0.0)) if stop else math.sqrt(
        2.0 * a * length + u0 * u0)
    top = max(min(v_max, peak), 1e-6)
    u1 = (lambda c: 0.0) if stop else (lambda c: c)
    lo, hi = 1e-6, top
    if _ramp_time(length, u0, top, u1(top), a) < duration:
        for _ in range(60):  # the slowest cruise that still keeps the schedule
            mid = 0.5 * (lo + hi)
            if _ramp_time(length, u0, mid, u1(mid), a) > duration:
                lo = mid
            else:
                hi = mid
    cruise = hi
    return _sampled(start, u, length, t0, u0, cruise, u1(cruise), a, sample_s)


def _sampled(start, u, length, t0, u0, cruise, u1, a, sample_s) -> Path:
    t1 = abs(cruise - u0) / a
    d1 = abs(cruise * cruise - u0 * u0) / (2.0 * a)
    d3 = abs(cruise * cruise - u1 * u1) / (2.0 * a)
    t2 = max(length - d1 - d3, 0.0) / cruise
    t3 = abs(cruise - u1) / a
    total = t1 + t2 + t3
    n = max(int(math.ceil(total / sample_s)), 1)
    tau = np.linspace(0.0, total, n + 1)
    s1 = np.sign(cruise - u0) * a
    s3 = np.sign(u1 - cruise) * a
    s = np.where(tau <= t1, u0 * tau + 0.5 * s1 * tau ** 2,
                 np.where(tau <= t1 + t2, d1 + cruise * (tau - t1),
                          d1 + cruise * t2 + cruise * (tau - t1 - t2)
                          + 0.5 * s3 * (tau - t1 - t2) ** 2))
    s = np.clip(s, 0.0, length)
    s[-1] = length
    return Path(t0 + tau, start + s[:, None] * u)
