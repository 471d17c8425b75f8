"""Figures of a simulated flight: tracking error, tilt and thrust against limits, contacts."""

from __future__ import annotations

import math

import numpy as np

from .simulator import FlightRecord
from .vehicle import Vehicle


def cross_track_errors(record: FlightRecord) -> np.ndarray:
    """``(n,)`` the part of each step's tracking error across the plan's direction of motion,
    m (all of it where the plan moves slower than 5 cm/s)."""
    arr = record.arrays()
    if arr["times"].shape[0] < 2:
        return np.zeros(arr["times"].shape[0])
    err = arr["positions"] - arr["planned"]
    velocity = np.gradient(arr["planned"], arr["times"], axis=0)
    speed = np.linalg.norm(velocity, axis=-1, keepdims=True)
    tangent = np.where(speed > 0.05, velocity / np.maximum(speed, 1e-12), 0.0)
    return np.linalg.norm(err - np.sum(err * tangent, -1, keepdims=True) * tangent, axis=-1)


def flight_report(record: FlightRecord, vehicle: Vehicle) -> dict:
    """JSON-ready figures of ``record``:

    ``tracking_error`` (p50, p95 and max distance to the plan, m, and the time of the max;
    ``cross_p95`` and ``cross_max``: the part across the plan's direction of motion),
    ``tilt`` (max, rad and degrees, against the limit), ``thrust`` (max total commanded thrust
    and its ratio to the four rotors' maximum), ``saturated_fraction`` (control steps with a
    rotor clipped), ``contacts`` (each contact's start time, UAV geom, other geom and depth)
    and the vehicle's name and rates.
    """
    arr = record.arrays()
    err = record.tracking_errors()
    cross = cross_track_errors(record)
    n = err.shape[0]
    worst = int(np.argmax(err)) if n else 0
    full = 4.0 * vehicle.max_thrust
    tilt = float(np.max(arr["tilts"], initial=0.0))
    thrust = float(np.max(arr["thrusts"], initial=0.0))
    return {
        "vehicle": vehicle.name, "physics_hz": vehicle.physics_hz,
        "control_hz": vehicle.control_hz, "steps": n,
        "tracking_error": {
            "p50": float(np.percentile(err, 50)) if n else 0.0,
            "p95": float(np.percentile(err, 95)) if n else 0.0,
            "max": float(err[worst]) if n else 0.0,
            "max_time": float(arr["times"][worst]) if n else None,
            "cross_p95": float(np.percentile(cross, 95)) if n else 0.0,
            "cross_max": float(np.max(cross)) if n else 0.0,
        },
        "tilt": {"max_rad": tilt, "max_deg": math.degrees(tilt),
                 "limit_deg": math.degrees(vehicle.max_tilt)},
        "thrust": {"max_n": thrust, "max_ratio": thrust / full, "available_n": full},
        "saturated_fraction": float(np.mean(arr["saturated"])) if n else 0.0,
        "contacts": list(record.contacts),
    }
