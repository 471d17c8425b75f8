"""Figures of a simulated flight: tracking error, tilt and thrust against limits, contacts."""

from __future__ import annotations

import math

import numpy as np

from .simulator import FlightRecord
from .vehicle import Vehicle


def flight_report(record: FlightRecord, vehicle: Vehicle) -> dict:
    """JSON-ready figures of ``record``:

    ``tracking_error`` (p50, p95 and max distance to the plan, m, and the time of the max),
    ``tilt`` (max, rad and degrees, against the limit), ``thrust`` (max total commanded thrust
    and its ratio to the four rotors' maximum), ``saturated_fraction`` (control steps with a
    rotor clipped), ``contacts`` (each contact's start time, UAV geom, other geom and depth)
    and the vehicle's name and rates.
    """
    arr = record.arrays()
    err = record.tracking_errors()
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
        },
        "tilt": {"max_rad": tilt, "max_deg": math.degrees(tilt),
                 "limit_deg": math.degrees(vehicle.max_tilt)},
        "thrust": {"max_n": thrust, "max_ratio": thrust / full, "available_n": full},
        "saturated_fraction": float(np.mean(arr["saturated"])) if n else 0.0,
        "contacts": list(record.contacts),
    }
