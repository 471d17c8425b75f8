"""What a mission fixes before it starts: the route, clocks, shapes and settings of its parts.

:class:`MissionSetup` is derived once from the scenario and the
:class:`~jaxavoid.mission.MissionOptions`; it builds the settings of the mission's tracks
(:meth:`MissionSetup.track_set`) and planner (:meth:`MissionSetup.planner_settings`).
Units are metres and seconds; mission time ``T`` is 0 at the departure from the first waypoint.
Options are annotated ``object``: :class:`~jaxavoid.mission.MissionOptions` is defined in
:mod:`.runner`, which imports this module, and a type-only import back would close a cycle.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..perception.sensor import num_samples
from ..problem import Config
from ..world.scenario import Route, Scenario
from . import tracks as mt
from .log import MissionLog
from .planner import PlannerSettings
from .summary import weight

ROOM_PAD = 16  # prism slots: one padded shape for every room of the project (Hall 16, MTI 10)
MIN_TRACK = 1 + mt.MIN_DOF + 2  # samples in the window that make a track at a waypoint decision


def route_of(scenario: Scenario) -> Route:
    """The scenario's route, or a one-leg route over its avoidance leg."""
    if scenario.route is not None:
        return scenario.route
    return Route(waypoints=(scenario.start, scenario.end), tf_sched=(scenario.tf_sched,))


def maneuver_origin(scenario: Scenario) -> float:
    """Nominal mission time of the scenario's maneuver start (t = 0 of its obstacle motions), s."""
    route = route_of(scenario)
    w = scenario.sensing.window_s
    t = 0.0
    for i in range(scenario.avoid_leg):
        t += route.tf_sched[i]
        if (i + 1) in route.hover_at:
            t += w
    return t + (scenario.detect_time or 0.0)


def padded_prisms(scenario: Scenario, options: object) -> int:
    """Prism slots P of the mission's NLP: ``max(ROOM_PAD, prisms)`` unless the options say."""
    n = len(scenario.room.prisms)
    return max(n, ROOM_PAD) if options.pad_prisms is None else options.pad_prisms


@dataclasses.dataclass(frozen=True)
class MissionSetup:
    """Everything a mission fixes before it starts, from the scenario and the options.

    Attributes:
      scenario, options, route: what is flown. waypoints: the route's ``(3,)`` waypoints, m.
      window: sensing window, s. period: in-flight sampling period, s.
      t_origin: mission time of the maneuver's t = 0, s (:func:`maneuver_origin`).
      config: the NLP's static configuration. slots: obstacle slots K.
      a, b: cost weights. decel: the fallback's braking, m/s^2. hold_s: its hover, s.
      prism_centers, prism_halves: ``(P, 3)`` the room's prisms, m.
    """

    scenario: Scenario
    options: object
    route: Route
    waypoints: tuple
    window: float
    period: float
    t_origin: float
    config: Config
    slots: int
    a: float
    b: float
    decel: float
    hold_s: float
    prism_centers: np.ndarray
    prism_halves: np.ndarray

    @classmethod
    def build(cls, scenario: Scenario, options: object) -> MissionSetup:
        """The setup of flying ``scenario`` with ``options``."""
        route = route_of(scenario)
        window = scenario.sensing.window_s
        return cls(
            scenario=scenario, options=options, route=route,
            waypoints=tuple(np.asarray(w, float) for w in route.waypoints),
            window=window, period=options.sense_period or 1.0 / scenario.sensing.rate_hz,
            t_origin=maneuver_origin(scenario),
            config=scenario.config(options.nstep, smoothness=float(options.smoothness)),
            slots=max(options.pad_obstacles, 1), a=weight(options.a, scenario.a),
            b=weight(options.b, scenario.b), decel=options.brake_decel or scenario.a_max,
            hold_s=options.hold_s if options.hold_s is not None else window,
            prism_centers=np.reshape([p.center for p in scenario.room.prisms], (-1, 3)),
            prism_halves=np.reshape([p.half for p in scenario.room.prisms], (-1, 3)),
        )

    def track_rules(self) -> mt.TrackRules:
        """Sampling, track and corridor rules of the mission's :class:`~.tracks.TrackSet`."""
        o, sens = self.options, self.scenario.sensing
        history = max(o.history_s, self.window)
        fit = mt.FitSettings(
            window_s=history, sigma=sens.sigma or 1e-6, slots=self.slots,
            max_samples=num_samples(1.0 / self.period, history) + 2, params=o.safety,
            inflation=o.inflation, alpha=o.fit_alpha, max_order=o.max_order,
            ambiguity=bool(o.fit_ambiguity), buffer=o.safety_buffer)
        detected = self.scenario.detect_time is not None
        return mt.TrackRules(
            period=self.period, window=self.window,
            appear=(self.t_origin - self.window) if detected else -np.inf,
            usable=max(num_samples(1.0 / self.period, self.window), 1 + mt.MIN_DOF),
            min_track=MIN_TRACK, range_m=sens.range_m, sigma=sens.sigma, occlusion=o.occlusion,
            prism_centers=self.prism_centers, prism_halves=self.prism_halves,
            corridor_sigmas=o.corridor_sigmas, corridor_margin=o.corridor_margin,
            corridor_hits=o.corridor_hits, fit=fit)

    def track_set(self, log: MissionLog) -> mt.TrackSet:
        """The mission's tracks, fed by a sensor stream from ``-window`` on."""
        o, sens, specs = self.options, self.scenario.sensing, self.scenario.obstacles
        stream = mt.SensorStream(
            specs, t_origin=self.t_origin, t_first=-self.window, period=self.period,
            sigma=sens.sigma if sens.sigma > 0 else 1e-6, dropout_prob=o.dropout_prob,
            pad_to=self.slots, seed=o.seed)
        floors = [spec.d_safety if o.spec_floor else 0.0 for spec in specs]
        return mt.TrackSet(specs, stream, self.track_rules(), floors, log)

    def planner_settings(self) -> PlannerSettings:
        """The planner's view: the room's problem (empty obstacles), starts and solver."""
        template = self.scenario.problem_with(
            mt.empty_obstacles(self.slots), pad_prisms=padded_prisms(self.scenario, self.options),
            a=self.a, b=self.b)
        return PlannerSettings(
            config=self.config, template=template, starts=self.options.starts,
            solver=self.options.solver, prism_centers=self.prism_centers,
            prism_halves=self.prism_halves, clearance=self.scenario.room.clearance)
