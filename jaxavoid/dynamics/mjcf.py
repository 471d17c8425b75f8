"""The MuJoCo model of a flight: the quadrotor, the room's prisms and the moving obstacles.

:func:`flight_model` writes an MJCF document and compiles it with ``mujoco.MjModel``:

* the UAV is a free body with the vehicle file's mass and inertia, a central collision box and
  four rotor discs (cylinders) on an X frame; a site at each rotor carries a ``general``
  actuator whose force along the rotor axis is the thrust, with ``gear`` adding the rotor's
  yaw moment (alternate spin directions), a control range ``[0, max_thrust]`` and a
  first-order lag (``dyntype="filter"``, the rotor time constant);
* each prism of the room is a static box geom (its true extent, not the inflated one);
* each obstacle is a mocap body carrying a sphere of its physical radius at its true centre,
  moved by the simulator along its ground-truth motion;
* a floor plane at z = 0.

MuJoCo's contacts between the UAV's geoms and anything else are the collision ground truth.
Linear drag is applied by the simulator (``xfrc_applied``), not by the model.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

import numpy as np

from .vehicle import Vehicle

if TYPE_CHECKING:
    import mujoco

UAV_BODY = "uav"
ROTOR_SIGNS = (1.0, -1.0, 1.0, -1.0)
"""Spin direction of rotors 0-3 (front-left, back-left, back-right, front-right): the sign of
their yaw moment per newton of thrust."""
ROTOR_ANGLES = (45.0, 135.0, 225.0, 315.0)
"""Rotor arm headings in the body frame, degrees from the body x axis."""


def rotor_positions(vehicle: Vehicle) -> np.ndarray:
    """``(4, 3)`` rotor hub positions in the body frame, m."""
    a = np.radians(ROTOR_ANGLES)
    return np.stack([vehicle.arm_length * np.cos(a), vehicle.arm_length * np.sin(a),
                     np.zeros(4)], -1)


def _vec(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def flight_xml(vehicle: Vehicle, start: Sequence[float], prisms: Sequence[tuple] = (),
               obstacles: Sequence[tuple] = ()) -> str:
    """The MJCF document (see the module docstring).

    Args:
      vehicle: the airframe. start: ``(3,)`` initial UAV position, m.
      prisms: ``(name, center (3,), half (3,))`` of the room's prisms, m.
      obstacles: ``(name, radius)`` of the moving obstacles, m.
    """
    v = vehicle
    rotors = rotor_positions(v)
    hub_z = v.body_half[2] + 0.01
    geoms = [f'<geom name="uav_body" type="box" size="{_vec(v.body_half)}" rgba="0.2 0.2 0.8 1"/>']
    sites, actuators = [], []
    for i, (p, sign) in enumerate(zip(rotors, ROTOR_SIGNS, strict=True)):
        pos = (p[0], p[1], hub_z)
        geoms.append(f'<geom name="rotor_{i}" type="cylinder" size="{v.rotor_radius:.9g} 0.005" '
                     f'pos="{_vec(pos)}" rgba="0.6 0.6 0.6 0.6"/>')
        sites.append(f'<site name="rotor_{i}" pos="{_vec(pos)}"/>')
        actuators.append(
            f'<general name="thrust_{i}" site="rotor_{i}" '
            f'gear="0 0 1 0 0 {sign * v.yaw_moment:.9g}" ctrllimited="true" '
            f'ctrlrange="0 {v.max_thrust:.9g}" dyntype="filter" '
            f'dynprm="{v.rotor_time_constant:.9g}"/>')
    room = [f'<geom name={quoteattr("prism " + str(name))} type="box" pos="{_vec(c)}" '
            f'size="{_vec(np.maximum(h, 1e-4))}" rgba="0.7 0.6 0.5 1"/>'
            for name, c, h in prisms]
    movers = [f'<body name={quoteattr("obstacle " + str(name))} mocap="true" pos="0 0 -100">'
              f'<geom name={quoteattr("obstacle " + str(name))} type="sphere" '
              f'size="{max(float(r), 1e-3):.9g}" rgba="0.9 0.3 0.2 0.8"/></body>'
              for name, r in obstacles]
    timestep = 1.0 / v.physics_hz
    return f"""<mujoco model="jaxavoid flight">
  <compiler angle="radian"/>
  <option timestep="{timestep:.9g}" gravity="0 0 {-9.81}" integrator="RK4"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" rgba="0.9 0.9 0.9 1"/>
    {chr(10).join(room)}
    {chr(10).join(movers)}
    <body name="{UAV_BODY}" pos="{_vec(start)}">
      <freejoint name="uav"/>
      <inertial pos="0 0 0" mass="{v.mass:.9g}" diaginertia="{_vec(v.inertia)}"/>
      {chr(10).join(geoms)}
      {chr(10).join(sites)}
    </body>
  </worldbody>
  <actuator>
    {chr(10).join(actuators)}
  </actuator>
</mujoco>
"""


def flight_model(vehicle: Vehicle, start: Sequence[float], prisms: Sequence[tuple] = (),
                 obstacles: Sequence[tuple] = ()) -> mujoco.MjModel:
    """The compiled ``mujoco.MjModel`` of :func:`flight_xml`."""
    import mujoco

    return mujoco.MjModel.from_xml_string(flight_xml(vehicle, start, prisms, obstacles))


def allocation(vehicle: Vehicle) -> np.ndarray:
    """``(4, 4)`` matrix from rotor thrusts to ``[total thrust N, roll, pitch, yaw moment N m]``
    in the body frame."""
    p = rotor_positions(vehicle)
    return np.stack([np.ones(4), p[:, 1], -p[:, 0],
                     vehicle.yaw_moment * np.asarray(ROTOR_SIGNS)])


def tilt_of(z_axis: np.ndarray) -> float:
    """Angle between a body z axis ``(3,)`` and the vertical, rad."""
    return math.acos(max(-1.0, min(1.0, float(z_axis[2]))))
