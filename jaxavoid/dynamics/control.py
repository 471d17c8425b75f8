"""A geometric tracking controller on SE(3) (Lee, Leok and McClamroch, CDC 2010).

From the position and velocity errors and the reference acceleration it computes the desired
force ``F = -kx e_p - kv e_v + m (a_ref + g e3) + c_d v_ref`` (the last term feeds forward the
vehicle file's linear drag); its direction, tilted at most ``max_tilt`` from the vertical, is
the desired body z axis, and the reference yaw (0: body x along the room's x) completes the
desired attitude ``R_d``. The thrust is ``F . R e3``; the moments are
``-kR e_R - kOmega Omega + Omega x J Omega`` with ``e_R = vee(R_d^T R - R^T R_d) / 2``. The
desired body rate is taken as zero: the plans' accelerations change in steps, so a
differentiated ``R_d`` would be a train of spikes, and at these tilts the rate feed-forward is
small. The thrust and moments are mixed into the four rotors by the inverse of the allocation
matrix and clipped to ``[0, max_thrust]``; when a rotor saturates, the yaw moment is given up
first, so roll and pitch keep authority.

Everything is numpy on the host, one call per control step; units are SI.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .mjcf import allocation
from .vehicle import GRAVITY, Vehicle

E3 = np.array([0.0, 0.0, 1.0])


class Command(NamedTuple):
    """One control step's output.

    Attributes:
      thrusts: ``(4,)`` rotor thrust commands, N. thrust: total commanded thrust, N.
      desired_tilt: tilt of the desired body z axis, rad. saturated: a rotor was clipped.
    """

    thrusts: np.ndarray
    thrust: float
    desired_tilt: float
    saturated: bool


def _vee(m: np.ndarray) -> np.ndarray:
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` of two ``(3,)`` vectors (``np.cross`` costs ten times more on one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


class Controller:
    """The SE(3) controller of one vehicle (gains from its vehicle file)."""

    def __init__(self, vehicle: Vehicle):
        self.vehicle = vehicle
        self.kx = np.asarray(vehicle.position_gain)
        self.kv = np.asarray(vehicle.velocity_gain)
        self.kr = np.asarray(vehicle.attitude_gain)
        self.kw = np.asarray(vehicle.rate_gain)
        self.inertia = np.asarray(vehicle.inertia)
        self.mix = np.linalg.inv(allocation(vehicle))
        self.tan_tilt = math.tan(vehicle.max_tilt)

    def desired_force(self, p: np.ndarray, v: np.ndarray, p_ref: np.ndarray,
                      v_ref: np.ndarray, a_ref: np.ndarray) -> np.ndarray:
        """Desired force ``(3,)`` N in the room frame, tilt-limited (see the module docstring)."""
        veh = self.vehicle
        f = (-self.kx * (p - p_ref) - self.kv * (v - v_ref)
             + veh.mass * (a_ref + GRAVITY * E3) + veh.drag * v_ref)
        f[2] = max(f[2], 0.1 * veh.mass * GRAVITY)
        horizontal = math.hypot(f[0], f[1])
        if horizontal > self.tan_tilt * f[2]:
            f[:2] *= self.tan_tilt * f[2] / horizontal
        return f

    def __call__(self, p: np.ndarray, v: np.ndarray, rotation: np.ndarray, omega: np.ndarray,
                 p_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray,
                 yaw_ref: float = 0.0) -> Command:
        """Rotor thrusts for the state (position ``p``, velocity ``v`` in the room frame,
        ``rotation`` ``(3, 3)`` body to room, body rates ``omega`` rad/s) and the reference."""
        f = self.desired_force(p, v, p_ref, v_ref, a_ref)
        b3 = f / math.sqrt(f @ f)
        b1c = np.array([math.cos(yaw_ref), math.sin(yaw_ref), 0.0])
        b2 = _cross(b3, b1c)
        b2 /= math.sqrt(b2 @ b2)
        r_d = np.array([_cross(b2, b3), b2, b3]).T
        e_r = 0.5 * _vee(r_d.T @ rotation - rotation.T @ r_d)
        moments = -self.kr * e_r - self.kw * omega + _cross(omega, self.inertia * omega)
        thrust = float(f @ rotation[:, 2])
        wrench = np.array([thrust, *moments])
        rotors = self.mix @ wrench
        top = self.vehicle.max_thrust
        saturated = bool(rotors.min() < 0.0 or rotors.max() > top)
        if saturated:  # give up yaw first
            wrench[3] = 0.0
            rotors = self.mix @ wrench
        return Command(np.minimum(np.maximum(rotors, 0.0), top), thrust,
                       math.acos(min(1.0, b3[2])), saturated)
