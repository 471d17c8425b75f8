"""Pre-flight check of a mission's route: every leg is checked before anything is flown.

The mission runner flies a leg as scheduled (straight, at constant speed ``length / tf_sched``)
whenever no moving obstacle conflicts with it, so a route that the NLP's input checks would
reject must be refused before the flight, not discovered in its report. For a route with
waypoints ``w_0 .. w_n`` (metres) and leg durations ``tf_sched`` (seconds) the checks are:

* ``height``: every waypoint inside the flight band ``0 <= z <= h_max``;
* ``inside_prism``: every waypoint outside every prism inflated by the room's clearance;
* ``length``: every leg has a non-zero length;
* ``crosses_prism``: every scheduled straight leg outside every inflated prism, by the exact
  slab test of :func:`jaxavoid.world.route.segments_hit` (touching a face is allowed, entering
  the open box is not);
* ``speed``: every leg's scheduled speed ``length / tf_sched`` at most ``v_max``;
* ``boundary``: the boundary velocities given in the scenario file (``[leg] v_start``,
  ``v_end``) at most ``v_max``, and at every waypoint the UAV reaches in flight (all but the
  first) it can brake from its arrival velocity within ``a_max``: the straight braking segment of
  length ``v^2 / (2 a_max)`` stays in the band and outside every inflated prism (it is the path
  the runner's fallback brake would take there).

:func:`route_problems` returns every violation as a :class:`~jaxavoid.errors.PreflightError`
(naming the waypoint, the leg and the prism); :func:`preflight` raises the first. With
``mode="plan"`` :func:`preflight` instead replaces each leg that only crosses a prism by a
detour planned with the voxel A* route planner (:func:`jaxavoid.world.route.plan_route`),
stopping (hovering) at each new waypoint, and returns the re-routed scenario.

Everything is numpy on the host; nothing is traced.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection

import numpy as np

from ..errors import PreflightError, RouteError
from .route import inflated_boxes, plan_route, segments_hit
from .scenario import Route, Scenario

CHECKS = ("height", "inside_prism", "length", "crosses_prism", "speed", "boundary")
MODES = ("refuse", "plan")
SPEED_TOL = 1e-9  # relative tolerance of the speed check (legs scheduled at exactly v_max)


def scenario_route(scenario: Scenario) -> Route:
    """The route the runner flies: the scenario's ``[route]``, else its ``[leg]`` alone."""
    if scenario.route is not None:
        return scenario.route
    return Route(waypoints=(scenario.start, scenario.end), tf_sched=(scenario.tf_sched,))


def _prism_text(room, j):
    p = room.prisms[j]
    return (f"prism {j} {p.name!r} (centre {list(p.center)}, half {list(p.half)}, clearance "
            f"{room.clearance} m)")


def _point_issues(room, field, point, waypoint, leg=None):
    """Height band and inside-prism checks of one point ``(3,)``."""
    out = []
    value = [float(v) for v in point]
    if not 0.0 <= point[2] <= room.h_max:
        out.append(PreflightError(
            field, value, f"height z = {point[2]:g} m is outside the flight band "
            f"[0, h_max = {room.h_max:g}] m", check="height", waypoint=waypoint, leg=leg))
    if room.prisms:
        lo, hi = inflated_boxes(room)
        inside = np.all((point > lo) & (point < hi), axis=-1)
        for j in np.flatnonzero(inside):
            out.append(PreflightError(
                field, value, f"inside {_prism_text(room, j)}", check="inside_prism",
                waypoint=waypoint, leg=leg, prism=room.prisms[j].name))
    return out


def _segment_issues(room, field, value, p0, p1, waypoint, leg, check, what):
    """Band and prism checks of the straight segment ``p0 -> p1``."""
    out = []
    if room.prisms:
        lo, hi = inflated_boxes(room)
        hit = segments_hit(p0[None], p1[None], lo, hi)[0]
        for j in np.flatnonzero(hit):
            out.append(PreflightError(
                field, value, f"{what} enters {_prism_text(room, j)}", check=check,
                waypoint=waypoint, leg=leg, prism=room.prisms[j].name))
    z = (p0[2], p1[2])
    if check == "boundary" and not (0.0 <= min(z) and max(z) <= room.h_max):
        out.append(PreflightError(
            field, value, f"{what} leaves the flight band [0, h_max = {room.h_max:g}] m "
            f"(z from {z[0]:g} to {z[1]:g} m)", check=check, waypoint=waypoint, leg=leg))
    return out


def route_problems(scenario: Scenario) -> list:
    """Every pre-flight violation of the scenario's route, as :class:`PreflightError` objects.

    An empty list means the route may be flown as scheduled. See the module docstring for the
    checks and their order.
    """
    room = scenario.room
    route = scenario_route(scenario)
    wps = np.asarray(route.waypoints, float).reshape(-1, 3)
    out = []
    for i, w in enumerate(wps):
        out += _point_issues(room, f"route.waypoints[{i}]", w, i)
    v_arrive = np.zeros((len(wps), 3))
    for i, tf in enumerate(route.tf_sched):
        p0, p1 = wps[i], wps[i + 1]
        field = f"route.leg[{i}]"
        value = [p0.tolist(), p1.tolist()]
        length = float(np.linalg.norm(p1 - p0))
        if length < 1e-6:
            out.append(PreflightError(field, value, "leg has zero length (waypoint "
                                      f"{i + 1} equals waypoint {i})", check="length",
                                      waypoint=i, leg=i))
            continue
        out += _segment_issues(room, field, value, p0, p1, i, i, "crosses_prism",
                               f"the straight leg from waypoint {i} to {i + 1}")
        speed = length / tf
        if speed > scenario.v_max * (1 + SPEED_TOL):
            out.append(PreflightError(
                field, value, f"scheduled speed {length:.6g} m / {tf:g} s = {speed:.6g} m/s "
                f"exceeds v_max = {scenario.v_max:g} m/s (needs tf_sched >= "
                f"{length / scenario.v_max:.6g} s)", check="speed", waypoint=i, leg=i))
        v_arrive[i + 1] = (p1 - p0) / tf
    for name in ("v_start", "v_end"):
        v = getattr(scenario, name)
        if v is not None and np.linalg.norm(v) > scenario.v_max * (1 + SPEED_TOL):
            out.append(PreflightError(
                f"leg.{name}", list(v), f"speed {np.linalg.norm(v):.6g} m/s exceeds v_max = "
                f"{scenario.v_max:g} m/s", check="boundary", waypoint=0))
    if scenario.v_start is not None:
        v_s = np.asarray(scenario.v_start, float)
        out += _brake_issues(scenario, "leg.v_start", np.asarray(scenario.start, float), v_s, 0)
    for i in range(1, len(wps)):
        out += _brake_issues(scenario, f"route.waypoints[{i}]", wps[i], v_arrive[i], i)
    return out


def _brake_issues(scenario, field, point, velocity, waypoint):
    speed = float(np.linalg.norm(velocity))
    if speed < 1e-9:
        return []
    dist = speed**2 / (2.0 * scenario.a_max)
    stop = point + velocity / speed * dist
    what = (f"braking from {speed:.3g} m/s at a_max = {scenario.a_max:g} m/s^2 at waypoint "
            f"{waypoint} ({dist:.3g} m, to {np.round(stop, 3).tolist()})")
    return _segment_issues(scenario.room, field, [float(v) for v in point], point, stop,
                           waypoint, None, "boundary", what)


def preflight(scenario: Scenario, *, mode: str = "refuse", voxel: float = 0.15) -> Scenario:
    """Checks the scenario's route before a mission; returns the scenario to fly.

    Args:
      mode: ``"refuse"`` (default) raises the first violation; ``"plan"`` replaces every
        leg whose only fault is crossing a prism by a detour of the voxel A* planner (lattice
        spacing ``voxel`` metres, flown at the leg's scheduled speed, hovering at each new
        waypoint) and raises any other violation.

    Raises:
      PreflightError: naming the waypoint (and leg, and prism) of the first violation.
      RouteError: ``mode="plan"`` found no detour.
    """
    if mode not in MODES:
        raise RouteError(f"preflight mode = {mode!r}: must be one of {MODES}")
    problems = route_problems(scenario)
    if not problems:
        return scenario
    fatal = [p for p in problems if mode == "refuse" or p.check != "crosses_prism"]
    if fatal:
        raise fatal[0]
    rerouted = plan_around(scenario, sorted({p.leg for p in problems}), voxel=voxel)
    remaining = route_problems(rerouted)
    if remaining:
        raise remaining[0]
    return rerouted


def plan_around(scenario: Scenario, legs: Collection[int], *, voxel: float = 0.15) -> Scenario:
    """The scenario with each leg in ``legs`` replaced by a voxel A* detour (hover at its turns).

    Leg and hover indices after a replaced leg, and ``avoid_leg``, are shifted to the new
    numbering; each detour segment keeps the replaced leg's scheduled speed.
    """
    route = scenario_route(scenario)
    wps = [tuple(map(float, w)) for w in route.waypoints]
    new_wps, new_tf, hover, index_of = [wps[0]], [], [], {0: 0}
    for i, tf in enumerate(route.tf_sched):
        p0, p1 = np.asarray(wps[i]), np.asarray(wps[i + 1])
        if i in legs:
            speed = float(np.linalg.norm(p1 - p0)) / tf
            try:
                detour = plan_route(scenario.room, p0, p1, voxel=voxel, speed=speed)
            except RouteError as e:
                raise RouteError(f"route.leg[{i}]: no detour around the prisms between waypoint "
                                 f"{i} and {i + 1} ({e})") from None
            for w, t in zip(detour.waypoints[1:], detour.leg_times, strict=True):
                new_wps.append(tuple(map(float, w)))
                new_tf.append(float(t))
                hover.append(len(new_wps) - 1)
            hover.pop()  # the leg's own end keeps its original hover setting
        else:
            new_wps.append(wps[i + 1])
            new_tf.append(float(tf))
        index_of[i + 1] = len(new_wps) - 1
    hover += [index_of[h] for h in route.hover_at]
    avoid = index_of[scenario.avoid_leg]
    new_route = Route(waypoints=tuple(new_wps), tf_sched=tuple(new_tf),
                      hover_at=tuple(sorted(set(hover))))
    return dataclasses.replace(scenario, route=new_route, avoid_leg=avoid)
