"""The simulated quadrotor: MuJoCo physics, the SE(3) controller, contacts and a flight record.

:class:`Quadrotor` owns one ``mujoco.MjModel``/``MjData`` (:func:`~.mjcf.flight_model`) and
flies references: :meth:`Quadrotor.advance` runs the controller at ``control_hz`` and the
physics at ``physics_hz`` until a mission time, tracking the plan it is given
(:class:`~.reference.Reference`), moving every obstacle's mocap body along its ground truth
and applying the linear drag. Every control step is recorded (:class:`FlightRecord`), and
every contact between a UAV geom and anything else is logged with its time and bodies.

MuJoCo steps on the host; one simulator flies one mission.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from ..world.path import Path
from .control import Controller
from .mjcf import UAV_BODY, flight_model, tilt_of
from .reference import Reference
from .vehicle import Vehicle

Motion = Callable[[np.ndarray], np.ndarray]
"""Mission times ``(n,)`` s -> true obstacle centres ``(n, 3)`` m."""


@dataclasses.dataclass
class FlightRecord:
    """What the simulator records at each control step (lists, one entry per step).

    Attributes:
      times: mission time, s. positions, velocities: ``(3,)`` true state, m and m/s.
      planned: ``(3,)`` the plan's position at that time, m (the kinematic UAV's).
      tilts: body tilt, rad. thrusts: total commanded thrust, N. saturated: a rotor clipped.
      contacts: ``{"time", "uav_geom", "other", "depth"}`` for the first step of every contact.
    """

    times: list = dataclasses.field(default_factory=list)
    positions: list = dataclasses.field(default_factory=list)
    velocities: list = dataclasses.field(default_factory=list)
    planned: list = dataclasses.field(default_factory=list)
    tilts: list = dataclasses.field(default_factory=list)
    thrusts: list = dataclasses.field(default_factory=list)
    saturated: list = dataclasses.field(default_factory=list)
    contacts: list = dataclasses.field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-step lists as arrays (``contacts`` left out)."""
        names = ("times", "positions", "velocities", "planned", "tilts", "thrusts", "saturated")
        return {k: np.asarray(getattr(self, k)) for k in names}

    def tracking_errors(self) -> np.ndarray:
        """``(n,)`` distance between the UAV and its plan at each step, m."""
        return np.linalg.norm(np.asarray(self.positions) - np.asarray(self.planned), axis=-1)


class Quadrotor:
    """One simulated quadrotor flight in a room (see the module docstring).

    Args:
      vehicle: the airframe and controller. start: ``(3,)`` initial position at rest, m.
      t0: mission time of the start, s. prisms: ``(name, center, half)`` of the room, m.
      obstacles: ``(name, radius m, motion)`` of the moving obstacles.
    """

    def __init__(self, vehicle: Vehicle, start: Sequence[float], t0: float,
                 prisms: Sequence[tuple] = (), obstacles: Sequence[tuple] = ()):
        import mujoco

        self._mj = mujoco
        self.vehicle = vehicle
        self.model = flight_model(vehicle, start, prisms, [(n, r) for n, r, _ in obstacles])
        self.data = mujoco.MjData(self.model)
        self.body = self.model.body(UAV_BODY).id
        self.motions = [m for _, _, m in obstacles]
        self.uav_geoms = {g for g in range(self.model.ngeom)
                          if self.model.geom_bodyid[g] == self.body}
        self.controller = Controller(vehicle)
        self.dt = 1.0 / vehicle.control_hz
        self.substeps = vehicle.physics_per_control
        self.t0 = float(t0)
        self.ticks = 0
        self.record = FlightRecord()
        self._touching: set = set()
        self._reference: Reference | None = None
        self._move_obstacles(self.time)
        hover = vehicle.mass * 9.81 / 4.0
        self.data.act[:] = hover
        mujoco.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        """Mission time of the current state, s."""
        return self.t0 + self.ticks * self.dt

    @property
    def position(self) -> np.ndarray:
        """True position ``(3,)`` m."""
        return self.data.qpos[:3].copy()

    @property
    def velocity(self) -> np.ndarray:
        """True velocity ``(3,)`` m/s in the room frame."""
        return self.data.qvel[:3].copy()

    def _move_obstacles(self, T: float) -> None:
        for k, motion in enumerate(self.motions):
            self.data.mocap_pos[k] = motion(np.array([T]))[0]

    def advance(self, plan: Path, T: float) -> None:
        """Flies ``plan`` (mission time) until the control step nearest ``T`` s. A new plan is
        continued before its start with the UAV's velocity, so the reference starts where the
        UAV's motion is."""
        if self._reference is None or self._reference.path is not plan:
            # before its start the plan is continued with the velocity the UAV has
            self._reference = Reference(plan, self.vehicle.smoothing_s,
                                        v_before=self.velocity)
        ref, d, veh = self._reference, self.data, self.vehicle
        end = int(round((T - self.t0) / self.dt))
        if end <= self.ticks:
            return
        times = self.t0 + np.arange(self.ticks, end) * self.dt
        p_ref, v_ref, a_ref = ref.sample(times)
        planned = ref.planned(times)
        # every obstacle's centre at every physics step of the chunk, in one call each
        k = self.substeps
        steps = self.t0 + (np.arange(self.ticks * k, end * k) + 1) * (self.dt / k)
        movers = [m(steps).reshape(-1, k, 3) for m in self.motions]
        r = self.record
        for i, t in enumerate(times.tolist()):
            rot = d.xmat[self.body].reshape(3, 3)
            cmd = self.controller(d.qpos[:3], d.qvel[:3], rot, d.qvel[3:6], p_ref[i], v_ref[i],
                                  a_ref[i])
            r.times.append(t)
            r.positions.append(d.qpos[:3].copy())
            r.velocities.append(d.qvel[:3].copy())
            r.planned.append(planned[i])
            r.tilts.append(tilt_of(rot[:, 2]))
            r.thrusts.append(cmd.thrust)
            r.saturated.append(cmd.saturated)
            d.ctrl[:] = cmd.thrusts
            d.xfrc_applied[self.body, :3] = -veh.drag * d.qvel[:3]
            for j in range(k):
                for m, centres in enumerate(movers):
                    d.mocap_pos[m] = centres[i, j]
                self._mj.mj_step(self.model, d)
                if d.ncon:
                    self._contacts(t)
                elif self._touching:
                    self._touching = set()
            self.ticks += 1

    def _contacts(self, t: float) -> None:
        touching = set()
        model = self.model
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 not in self.uav_geoms:
                g1, g2 = g2, g1
            if g1 not in self.uav_geoms or c.dist > 0.0:
                continue
            pair = (g1, g2)
            touching.add(pair)
            if pair not in self._touching:
                self.record.contacts.append({
                    "time": round(t, 4), "uav_geom": model.geom(g1).name,
                    "other": model.geom(g2).name, "depth": float(-c.dist)})
        self._touching = touching

    def flown(self) -> Path:
        """The flown path: the recorded positions at the control steps."""
        r = self.record
        if not r.times:
            return Path(np.array([self.time]), self.position[None])
        return Path(np.asarray(r.times + [self.time]),
                    np.asarray(r.positions + [self.position]))
