"""Flyability of a plan without a simulation, from differential flatness.

A multirotor's position trajectory fixes its thrust and attitude: the force it must produce is
``F(t) = m (a(t) + g e3) + c_d v(t)``, its body z axis is ``F / |F|`` and its roll/pitch rate is
the turning rate of that axis. :func:`flyability` evaluates them along the reference the
controller would track (:class:`~.reference.Reference`, the plan averaged over
``smoothing_s``) and compares them with the vehicle's limits: total thrust against the four
rotors' maximum less a reserve for attitude control, tilt against ``max_tilt``, and the body
rate against ``max_body_rate``. The score is the largest ratio of need to limit; a plan is
flyable when it is at most 1.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ..world.path import Path
from .reference import Reference
from .vehicle import GRAVITY, Vehicle

THRUST_RESERVE = 0.2
"""Share of the rotors' total thrust kept for attitude control."""


class Flyability(NamedTuple):
    """The need of a plan against the vehicle's limits.

    Attributes:
      flyable: ``score <= 1``. score: the largest need-to-limit ratio.
      thrust_ratio: peak thrust over the usable thrust (the total less the reserve).
      max_tilt: peak tilt, rad. max_body_rate: peak roll/pitch rate, rad/s.
      worst_time: when the score peaks, s. limiting: which limit gives the score.
    """

    flyable: bool
    score: float
    thrust_ratio: float
    max_tilt: float
    max_body_rate: float
    worst_time: float
    limiting: str


def flyability(plan: Path, vehicle: Vehicle, v_start: ArrayLike | None = (0.0, 0.0, 0.0),
               v_end: ArrayLike | None = None, step: float | None = None) -> Flyability:
    """The :class:`Flyability` of ``plan`` for ``vehicle``, sampled every ``step`` s (default:
    the control period).

    ``v_start``, ``v_end``: ``(3,)`` m/s the vehicle has before the plan starts and after it
    ends (default: at rest before it, and its last segment's velocity after it; None: the
    plan's own first or last segment velocity).
    """
    dt = float(step or 1.0 / vehicle.control_hz)
    ref = Reference(plan, vehicle.smoothing_s, v_before=v_start, v_after=v_end)
    times = np.arange(plan.start, plan.end + 0.5 * dt, dt)
    if times.shape[0] < 2:
        times = np.array([plan.start, plan.start + dt])
    _, v, a = ref.sample(times)
    force = vehicle.mass * (a + GRAVITY * np.array([0.0, 0.0, 1.0])) + vehicle.drag * v
    thrust = np.linalg.norm(force, axis=-1)
    axis = force / thrust[:, None]
    tilt = np.arccos(np.clip(axis[:, 2], -1.0, 1.0))
    turn = np.linalg.norm(np.diff(axis, axis=0), axis=-1) / dt
    rate = np.concatenate([turn[:1], np.maximum(turn[1:], turn[:-1]), turn[-1:]])
    usable = 4.0 * vehicle.max_thrust * (1.0 - THRUST_RESERVE)
    ratios = {"thrust": thrust / usable, "tilt": tilt / vehicle.max_tilt,
              "body rate": rate / vehicle.max_body_rate}
    peaks = {k: float(np.max(r)) for k, r in ratios.items()}
    limiting = max(peaks, key=peaks.get)
    worst = int(np.argmax(ratios[limiting]))
    return Flyability(flyable=peaks[limiting] <= 1.0, score=peaks[limiting],
                      thrust_ratio=peaks["thrust"], max_tilt=float(np.max(tilt)),
                      max_body_rate=float(np.max(rate)), worst_time=float(times[worst]),
                      limiting=limiting)
