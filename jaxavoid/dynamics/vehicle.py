"""Vehicle files: a multirotor's airframe, rotors, drag, limits, controller gains and rates.

A vehicle file is TOML (read with ``tomllib``); ``scenarios/vehicles/quad_x.toml`` is the
default, a 1.5 kg X-frame quadrotor. Every bad value raises
:class:`~jaxavoid.errors.VehicleFileError` naming the file, the field and the value. Units are
SI: kg, m, s, N and rad (the tilt limit in degrees, as its key says).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import tomllib

from ..errors import VehicleFileError
from ..world.scenario import SCENARIO_DIR

DEFAULT_VEHICLE = SCENARIO_DIR / "vehicles" / "quad_x.toml"
GRAVITY = 9.81
"""m/s^2."""


@dataclasses.dataclass(frozen=True)
class Vehicle:
    """An X-frame quadrotor and its tracking controller.

    Attributes:
      name: the airframe's name. mass: kg. inertia: ``(3,)`` principal moments, kg m^2.
      arm_length: centre to rotor axis, m. rotor_radius: propeller disc radius, m.
      body_half: ``(3,)`` half sizes of the central collision box, m.
      max_thrust: per rotor, N. rotor_time_constant: first-order thrust lag, s.
      yaw_moment: yaw moment per newton of rotor thrust, m. drag: linear drag, N s/m.
      max_tilt: the controller's tilt limit, rad. max_body_rate: roll/pitch rate limit, rad/s.
      position_gain, velocity_gain: ``(3,)`` kx (N/m) and kv (N s/m).
      attitude_gain, rate_gain: ``(3,)`` kR (N m/rad) and kOmega (N m s/rad).
      smoothing_s: half-width of the triangular window that averages a plan into the
        controller's reference, s (:class:`~.reference.Reference`).
      physics_hz, control_hz: simulation and controller rates, Hz (physics a whole multiple).
    """

    name: str = "quad_x_1500g"
    mass: float = 1.5
    inertia: tuple = (0.0152, 0.0152, 0.0276)
    arm_length: float = 0.225
    rotor_radius: float = 0.115
    body_half: tuple = (0.08, 0.08, 0.04)
    max_thrust: float = 9.2
    rotor_time_constant: float = 0.03
    yaw_moment: float = 0.016
    drag: float = 0.25
    max_tilt: float = math.radians(35.0)
    max_body_rate: float = 6.0
    position_gain: tuple = (14.0, 14.0, 18.0)
    velocity_gain: tuple = (8.0, 8.0, 10.0)
    attitude_gain: tuple = (6.0, 6.0, 1.0)
    rate_gain: tuple = (0.5, 0.5, 0.2)
    smoothing_s: float = 0.2
    physics_hz: float = 500.0
    control_hz: float = 250.0

    @property
    def physics_per_control(self) -> int:
        """Physics steps per controller step."""
        return int(round(self.physics_hz / self.control_hz))

    @property
    def hover_thrust_ratio(self) -> float:
        """Total thrust at hover over the total available thrust."""
        return self.mass * GRAVITY / (4.0 * self.max_thrust)


# (table, key, attribute, kind); kind: "positive", "nonneg", "vector+", "angle" (degrees > 0)
_FIELDS = (
    ("body", "mass", "mass", "positive"),
    ("body", "inertia", "inertia", "vector+"),
    ("body", "arm_length", "arm_length", "positive"),
    ("body", "rotor_radius", "rotor_radius", "positive"),
    ("body", "body_half", "body_half", "vector+"),
    ("rotors", "max_thrust", "max_thrust", "positive"),
    ("rotors", "time_constant", "rotor_time_constant", "positive"),
    ("rotors", "yaw_moment", "yaw_moment", "positive"),
    ("drag", "linear", "drag", "nonneg"),
    ("limits", "max_tilt_deg", "max_tilt", "angle"),
    ("limits", "max_body_rate", "max_body_rate", "positive"),
    ("controller", "position_gain", "position_gain", "vector+"),
    ("controller", "velocity_gain", "velocity_gain", "vector+"),
    ("controller", "attitude_gain", "attitude_gain", "vector+"),
    ("controller", "rate_gain", "rate_gain", "vector+"),
    ("controller", "smoothing_s", "smoothing_s", "positive"),
    ("simulation", "physics_hz", "physics_hz", "positive"),
    ("simulation", "control_hz", "control_hz", "positive"),
)
_TABLES = {"body", "rotors", "drag", "limits", "controller", "simulation"}


def _number(path, field: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise VehicleFileError(path, field, value, "must be a number")
    if not math.isfinite(value) or abs(value) > 1e6:
        raise VehicleFileError(path, field, value, "must be finite and at most 1e6 in size")
    return float(value)


def _value(path, field: str, value, kind: str):
    if kind == "vector+":
        if not isinstance(value, list) or len(value) != 3:
            raise VehicleFileError(path, field, value, "must be a list of 3 numbers")
        out = tuple(_number(path, field, v) for v in value)
        if min(out) <= 0:
            raise VehicleFileError(path, field, value, "every entry must be > 0")
        return out
    x = _number(path, field, value)
    if kind == "angle":
        if not 0.0 < x < 90.0:
            raise VehicleFileError(path, field, value, "must be between 0 and 90 degrees")
        return math.radians(x)
    if (kind == "positive" and x <= 0) or (kind == "nonneg" and x < 0):
        raise VehicleFileError(path, field, value, "must be > 0" if kind == "positive"
                               else "must be >= 0")
    return x


def check_vehicle(vehicle: Vehicle, path: str | Path = "<vehicle>") -> Vehicle:
    """Raises :class:`~jaxavoid.errors.VehicleFileError` for a vehicle that cannot fly or be
    simulated: it cannot hover with a margin, rates that do not divide, a smoothing window
    shorter than a control step. Returns ``vehicle``."""
    if vehicle.hover_thrust_ratio >= 0.8:
        raise VehicleFileError(path, "rotors.max_thrust", vehicle.max_thrust,
                               f"4 rotors must lift the mass {vehicle.mass} kg with a margin "
                               f"(hover needs {vehicle.hover_thrust_ratio:.0%} of full thrust; "
                               "at most 80 % allowed)")
    ratio = vehicle.physics_hz / vehicle.control_hz
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise VehicleFileError(path, "simulation.physics_hz", vehicle.physics_hz,
                               f"must be a whole multiple of control_hz ({vehicle.control_hz})")
    if vehicle.smoothing_s < 1.0 / vehicle.control_hz:
        raise VehicleFileError(path, "controller.smoothing_s", vehicle.smoothing_s,
                               f"must be at least one control step ({1 / vehicle.control_hz} s)")
    if vehicle.rotor_radius >= vehicle.arm_length:
        raise VehicleFileError(path, "body.rotor_radius", vehicle.rotor_radius,
                               f"must be below arm_length ({vehicle.arm_length} m): rotor discs "
                               "would overlap")
    return vehicle


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Reads a vehicle file (default: :data:`DEFAULT_VEHICLE`); missing keys take the
    defaults of :class:`Vehicle`.

    Raises:
      VehicleFileError: a missing or unparsable file, an unknown table or key, or a bad value.
    """
    path = Path(DEFAULT_VEHICLE if path is None else path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise VehicleFileError(path, None, None, "file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise VehicleFileError(path, None, None, f"not valid TOML ({e})") from None
    except OSError as e:
        raise VehicleFileError(path, None, None, f"cannot be read ({e})") from None
    for key, value in data.items():
        if key != "name" and key not in _TABLES:
            raise VehicleFileError(path, key, None, "unknown table (allowed: name, "
                                   + ", ".join(sorted(_TABLES)) + ")")
        if key in _TABLES and not isinstance(value, dict):
            raise VehicleFileError(path, key, value, "must be a table")
    known = {(t, k) for t, k, _, _ in _FIELDS}
    for table in _TABLES & data.keys():
        for key in data[table]:
            if (table, key) not in known:
                raise VehicleFileError(path, f"{table}.{key}", data[table][key], "unknown key")
    values = {}
    name = data.get("name", Vehicle.name)
    if not isinstance(name, str) or not name:
        raise VehicleFileError(path, "name", name, "must be a non-empty string")
    values["name"] = name
    for table, key, attr, kind in _FIELDS:
        if key in data.get(table, {}):
            values[attr] = _value(path, f"{table}.{key}", data[table][key], kind)
    return check_vehicle(Vehicle(**values), path)
