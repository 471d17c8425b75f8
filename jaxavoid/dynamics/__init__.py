"""Vehicle dynamics: a MuJoCo quadrotor with a geometric tracking controller, flying plans.

In: a :class:`Vehicle` (a vehicle file, :func:`load_vehicle`), the room's prisms, the
obstacles' true motions and the plans. Out: the simulated flight (:class:`Quadrotor`, its
:class:`FlightRecord` and :func:`flight_report`), and the flyability of a plan without a
simulation (:func:`flyability`). Parts: ``vehicle`` (files), ``mjcf`` (the MuJoCo model),
``control`` (the SE(3) controller), ``reference`` (what the controller tracks), ``simulator``,
``report``, ``flatness``. MuJoCo steps on the host, in numpy; nothing here is traced by JAX.
"""

from .control import Controller as Controller
from .flatness import Flyability as Flyability, flyability as flyability
from .reference import Reference as Reference, ramped_straight as ramped_straight
from .report import flight_report as flight_report
from .simulator import FlightRecord as FlightRecord, Quadrotor as Quadrotor
from .vehicle import (
    DEFAULT_VEHICLE as DEFAULT_VEHICLE,
    Vehicle as Vehicle,
    check_vehicle as check_vehicle,
    load_vehicle as load_vehicle,
)
