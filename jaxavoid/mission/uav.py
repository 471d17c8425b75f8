"""The UAV a mission flies: kinematic (where its plan says) or a simulated quadrotor.

The closed loop asks its UAV where it is, how fast it moves, to fly the current plan up to a
mission time, and for the straight leg it flies when no maneuver is needed. Two kinds:

* :class:`KinematicUAV` (the default, the paper's model): it is where its plan says, linear
  between the plan's nodes; the scheduled leg is flown at constant speed.
* :class:`SimulatedUAV` (``MissionOptions.dynamics = "mujoco"``): a MuJoCo quadrotor
  (:class:`~jaxavoid.dynamics.Quadrotor`) tracks each plan with its SE(3) controller. Its
  true state starts every re-plan; scheduled legs ramp their speed at ``a_max`` and stop where
  the UAV hovers (:func:`~jaxavoid.dynamics.ramped_straight`), and avoidance plans into a
  waypoint where it hovers end at rest. Its flown path is the recorded true trajectory.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import MissionOptionsError
from ..world.path import Path, straight
from .log import MissionLog, json_ready
from .plan import PlanState
from .setup import MissionSetup
from .summary import obstacle_summaries, prism_summaries


class KinematicUAV:
    """The paper's UAV: exactly on its plan."""

    stops_at_hover = False
    """Avoidance plans into a hover waypoint are left free to arrive moving."""

    def advance(self, plan: PlanState, T: float) -> None:
        """Flies the current plan to ``T`` s (nothing to do: the UAV is on its plan)."""

    def position(self, plan: PlanState, T: float) -> np.ndarray:
        """Position ``(3,)`` m at ``T`` s."""
        return plan.position(T)

    def velocity(self, plan: PlanState, T: float) -> np.ndarray:
        """Velocity ``(3,)`` m/s at ``T`` s."""
        return plan.velocity(T)

    def scheduled(self, start: np.ndarray, end: np.ndarray, T: float, tf_sched: float,
                  velocity: np.ndarray, stop: bool) -> Path:
        """The scheduled leg: constant speed from ``start`` to ``end`` in ``tf_sched`` s."""
        return straight(start, end, T, tf_sched)

    def flown(self, plan: PlanState) -> Path:
        """The flown path: the plans as flown."""
        return plan.flown()

    def report(self, plan: PlanState, log: MissionLog) -> dict | None:
        """The dynamics report (none for the kinematic UAV)."""
        return None

    def flight(self) -> dict | None:
        """The simulated flight's time series (none for the kinematic UAV)."""
        return None


class SimulatedUAV:
    """A MuJoCo quadrotor flying the mission's plans (see the module docstring)."""

    stops_at_hover = True

    def __init__(self, setup: MissionSetup):
        from ..dynamics import Quadrotor, Vehicle, load_vehicle

        o, sc = setup.options, setup.scenario
        if not isinstance(o.vehicle, (Vehicle, str, os.PathLike, type(None))):
            raise MissionOptionsError("options.vehicle", o.vehicle,
                                      "must be a vehicle file's path, a Vehicle or None")
        self.vehicle = o.vehicle if isinstance(o.vehicle, Vehicle) else load_vehicle(o.vehicle)
        prisms = [(p.name, p.center, p.half) for p in sc.room.prisms]
        movers = [(spec.name, spec.radius,
                   lambda T, s=spec: s.position(T - setup.t_origin))
                  for spec in sc.obstacles]
        self.sim = Quadrotor(self.vehicle, setup.waypoints[0], -setup.window, prisms, movers)
        self.setup = setup

    def advance(self, plan: PlanState, T: float) -> None:
        """Simulates the quadrotor tracking the current plan until ``T`` s."""
        self.sim.advance(plan.plan, T)

    def position(self, plan: PlanState, T: float) -> np.ndarray:
        """True position ``(3,)`` m (the simulation stands at ``T``)."""
        return self.sim.position

    def velocity(self, plan: PlanState, T: float) -> np.ndarray:
        """True velocity ``(3,)`` m/s."""
        return self.sim.velocity

    def scheduled(self, start: np.ndarray, end: np.ndarray, T: float, tf_sched: float,
                  velocity: np.ndarray, stop: bool) -> Path:
        """The scheduled leg with speed ramps (:func:`~jaxavoid.dynamics.ramped_straight`)."""
        from ..dynamics import ramped_straight

        sc = self.setup.scenario
        return ramped_straight(start, end, T, tf_sched, sc.v_max, self.setup.decel,
                               v_start=velocity, stop=stop)

    def flown(self, plan: PlanState) -> Path:
        """The true flown path, sampled at the control rate."""
        return self.sim.flown()

    def report(self, plan: PlanState, log: MissionLog) -> dict:
        """Tracking, attitude, thrust and contact figures of the flight
        (:func:`~jaxavoid.dynamics.flight_report`), with the plans' own clearances beside the
        flown ones (``planned_obstacles``, ``planned_prisms``) and the flatness check of every
        adopted NLP plan (``plan_flyability``, :func:`~jaxavoid.dynamics.flyability`, each
        plan continued before its start with its own first segment's velocity)."""
        from ..dynamics import flight_report, flyability

        s, planned = self.setup, plan.flown()
        report = flight_report(self.sim.record, self.vehicle)
        report["plan_flyability"] = [
            {"kind": p["kind"], "t0": p["t0"], **flyability(
                p["path"], self.vehicle, v_start=None)._asdict()} for p in log.plans]
        report["planned_obstacles"] = obstacle_summaries(s.scenario, planned, s.t_origin, log)
        report["planned_prisms"] = prism_summaries(s.scenario, planned, s.prism_centers,
                                                   s.prism_halves)
        return json_ready(report)

    def flight(self) -> dict[str, np.ndarray]:
        """Per control step: ``times``, ``positions``, ``velocities``, ``planned``, ``tilts``,
        ``thrusts``, ``saturated`` (:meth:`~jaxavoid.dynamics.FlightRecord.arrays`) and
        ``tracking_errors`` (m)."""
        out = self.sim.record.arrays()
        out["tracking_errors"] = self.sim.record.tracking_errors()
        return out


def uav_for(setup: MissionSetup) -> KinematicUAV | SimulatedUAV:
    """The UAV of ``setup.options.dynamics``."""
    if setup.options.dynamics == "mujoco":
        return SimulatedUAV(setup)
    return KinematicUAV()
