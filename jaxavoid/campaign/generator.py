"""Seeded evaluation scenarios for the solver, separate from the test fixtures.

:func:`generate` draws ``count`` avoidance problems of one static shape:

* a room 8-30 m by 8-30 m inside four walls, with a low ceiling (``h_max`` 2.5-3 m, for
  ``horizontal_only``) or a high one (4-8 m, 3D);
* 3-20 boxes of five kinds: ``pillar`` (floor to ceiling), ``rack`` (1-4 m long, 1.8-3.5 m
  high), ``table`` (0.75 m high), ``partition`` (thin, 1.5-2.2 m high) and, in 3D,
  ``beam`` (a duct or beam across the room, hanging 0.3-1 m below the ceiling);
* a leg 4-20 m long (2 m/s, 1 m/s^2), whose straight line passes through an inflated box in
  about 30 % of the cases (a box is put on it) and which starts right beside a box in about
  15 %;
* 0-3 obstacles, each static, at constant velocity or at constant acceleration, meeting the
  UAV ``crossing``, ``following``, ``head-on`` or ``late`` (crossing its line after it);
* every tenth case (indices 9, 19, ...) **infeasible by construction**: a wall across the
  room between the leg's ends, sealed to the room's walls and above the height band, whose
  only opening (a slot, or a window in 3D) holds a static obstacle whose safety sphere covers
  the opening.

Every case carries a :class:`CaseInfo`: its features and its ``expectation``
(``"infeasible"`` by construction, otherwise ``"unknown"``: to be labelled by IPOPT). Draws
that fail :func:`jaxavoid.validate.check_problem` are redrawn.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..batch.trees import stack, to_host
from ..errors import InvalidProblemError
from ..problem import Config, Problem, make_leg, make_obstacles, make_problem, make_room
from ..validate import check_problem

CLEARANCE = 0.3
"""Inflation of every box, m."""
MAX_BOXES = 20
PRISM_SLOTS = 4 + 4 + MAX_BOXES
"""Room walls, the four parts of a closing wall, and the boxes."""
OBSTACLE_SLOTS = 3
INFEASIBLE_EVERY = 10
"""Every tenth case (indices 9, 19, ...) is infeasible by construction."""
ENCOUNTERS = ("crossing", "following", "head-on", "late")


class CaseInfo(NamedTuple):
    """What one generated case holds (lengths in metres)."""

    index: int
    room: tuple
    h_max: float
    boxes: tuple
    leg_length: float
    line_blocked: bool
    starts_beside: bool
    obstacles: tuple
    expectation: str


def _walls(w: float, d: float, top: float) -> list[tuple[list, list]]:
    hz = top / 2
    return [([w / 2, -0.1, hz], [w / 2 + 0.2, 0.1, hz]),
            ([w / 2, d + 0.1, hz], [w / 2 + 0.2, 0.1, hz]),
            ([-0.1, d / 2, hz], [0.1, d / 2, hz]), ([w + 0.1, d / 2, hz], [0.1, d / 2, hz])]


def _box(rng: np.random.Generator, kind: str, xy: np.ndarray, w: float, d: float,
         h_max: float, top: float) -> tuple[list, list]:
    """Centre and half sizes of a box of ``kind`` standing at ``xy``."""
    along_x = rng.random() < 0.5
    if kind == "pillar":
        half = [rng.uniform(0.15, 0.4), rng.uniform(0.15, 0.4), top / 2]
    elif kind == "rack":
        long, short = rng.uniform(1.0, 4.0), rng.uniform(0.3, 0.6)
        half = [long, short, min(rng.uniform(1.8, 3.5), top) / 2]
    elif kind == "table":
        half = [rng.uniform(0.4, 1.0), rng.uniform(0.3, 0.6), 0.375]
    elif kind == "partition":
        half = [rng.uniform(0.5, 1.5), 0.05, rng.uniform(1.5, 2.2) / 2]
    else:  # beam across the room, below the ceiling
        low = h_max - rng.uniform(0.3, 1.0)
        thick = rng.uniform(0.2, 0.4)
        half = [w / 2, thick, thick]
        centre = [w / 2, xy[1], low + thick] if along_x else [xy[0], d / 2, low + thick]
        return centre, half if along_x else [half[1], d / 2, half[2]]
    if not along_x:
        half = [half[1], half[0], half[2]]
    return [xy[0], xy[1], half[2]], half


def _clear_of(points: list[np.ndarray], centre, half, margin: float) -> bool:
    c, h = np.asarray(centre), np.asarray(half) + CLEARANCE + margin
    return all(np.any(np.abs(p - c) > h) for p in points)


def _obstacle(rng: np.random.Generator, start: np.ndarray, end: np.ndarray, tf: float,
              horizontal_only: bool) -> tuple[np.ndarray, str]:
    """``(coeffs (3, 3), description)`` of one obstacle meeting the leg."""
    direction = (end - start) / np.linalg.norm(end - start)
    normal = np.array([-direction[1], direction[0], 0.0])
    motion = str(rng.choice(["static", "velocity", "acceleration"], p=[0.25, 0.45, 0.3]))
    encounter = str(rng.choice(ENCOUNTERS))
    u = rng.uniform(0.3, 0.7)
    if motion == "static":
        p = start + u * (end - start) + rng.uniform(-0.5, 0.5) * normal
        return np.stack([p, np.zeros(3), np.zeros(3)], axis=1), "static"
    speed = rng.uniform(0.5, 1.5)
    if encounter == "crossing" or encounter == "late":
        u = rng.uniform(0.6, 0.9) if encounter == "late" else u
        heading = normal * rng.choice([-1.0, 1.0]) + rng.uniform(-0.5, 0.5) * direction
        t_meet = u * tf + (rng.uniform(1.0, 2.0) if encounter == "late" else 0.0)
    elif encounter == "following":
        heading, speed = direction, rng.uniform(0.3, 0.8)
        t_meet = u * tf
    else:
        heading, speed = -direction, rng.uniform(0.5, 1.2)
        t_meet = u * tf
    velocity = speed * heading / np.linalg.norm(heading)
    accel = np.zeros(3)
    if motion == "acceleration":
        angle = rng.uniform(0, 2 * np.pi)
        accel = rng.uniform(0.1, 0.3) * np.array([np.cos(angle), np.sin(angle), 0.0])
    meet = start + u * (end - start) + rng.uniform(-0.2, 0.2) * normal
    if not horizontal_only:
        meet[2] += rng.uniform(-0.2, 0.2)
    p0 = meet - velocity * t_meet - 0.5 * accel * t_meet**2
    return np.stack([p0, velocity, 0.5 * accel], axis=1), f"{motion} {encounter}"


def _closing_wall(rng: np.random.Generator, w: float, d: float, h_max: float, top: float,
                  z: float, horizontal_only: bool) -> tuple[list, np.ndarray, float]:
    """Prisms of a wall across the room at ``x = w / 2`` with one opening, and the static
    obstacle (centre, safety distance) that closes it."""
    gap = rng.uniform(0.9, 1.6)
    y_open = rng.uniform(1.5 + gap, d - 1.5 - gap)
    x, t = w / 2, 0.1
    lo, hi = y_open - gap / 2, y_open + gap / 2
    parts = [([x, lo / 2, top / 2], [t, lo / 2 + 0.1, top / 2]),
             ([x, (hi + d) / 2, top / 2], [t, (d - hi) / 2 + 0.1, top / 2])]
    if horizontal_only:
        d_safety = gap / 2 + 0.2
    else:  # a window: lintel above and sill below the opening
        z_lo, z_hi = max(z - gap / 2, 0.05), z + gap / 2
        parts += [([x, y_open, (z_hi + top) / 2], [t, gap / 2 + 0.1, (top - z_hi) / 2]),
                  ([x, y_open, z_lo / 2], [t, gap / 2 + 0.1, z_lo / 2])]
        d_safety = float(np.sqrt(2.0)) * gap / 2 + 0.2
    return parts, np.array([x, y_open, z]), d_safety


def _leg_ends(rng: np.random.Generator, w: float, d: float, z: float, h_max: float,
              infeasible: bool, horizontal_only: bool) -> tuple[np.ndarray, np.ndarray]:
    """Start and end ``(3,)`` of the leg: across the room's middle (infeasible cases, where the
    closing wall stands at ``x = w / 2``), else 4-20 m long in a random direction."""
    if infeasible:
        start = np.array([rng.uniform(1.5, w / 2 - 1.5), rng.uniform(1.5, d - 1.5), z])
        end = np.array([rng.uniform(w / 2 + 1.5, w - 1.5), rng.uniform(1.5, d - 1.5), z])
        return start, end
    for _ in range(100):
        length = rng.uniform(4.0, 20.0)
        angle = rng.uniform(0, 2 * np.pi)
        start = np.array([rng.uniform(1.5, w - 1.5), rng.uniform(1.5, d - 1.5), z])
        end = start + length * np.array([np.cos(angle), np.sin(angle), 0.0])
        if 1.5 <= end[0] <= w - 1.5 and 1.5 <= end[1] <= d - 1.5:
            break
    else:
        end = np.array([w - start[0], d - start[1], z])
    if not horizontal_only:
        end[2] = np.clip(z + rng.uniform(-0.5, 0.5), 1.0, h_max - 1.0)
    return start, end


def _place_boxes(rng: np.random.Generator, prisms: list, start: np.ndarray, end: np.ndarray,
                 room: tuple[float, float, float, float], infeasible: bool,
                 horizontal_only: bool, blocked: bool, beside: bool) -> list[str]:
    """Appends 3-20 boxes (3-8 beside a closing wall) to ``prisms``, clear of the leg's ends;
    the first on the straight line when ``blocked``, one 0.1 m beside the start when
    ``beside``. Returns their kinds."""
    w, d, h_max, top = room
    direction = (end - start) / np.linalg.norm(end - start)
    normal = np.array([-direction[1], direction[0], 0.0])
    kinds = ["pillar", "rack", "table", "partition"] + ([] if horizontal_only else ["beam"])
    count = int(rng.integers(3, 9 if infeasible else MAX_BOXES + 1))
    boxes = []
    for i in range(count):
        kind = str(rng.choice(kinds))
        for _ in range(50):
            if blocked and i == 0:
                kind = str(rng.choice(["pillar", "rack", "partition"]))
                xy = (start + rng.uniform(0.35, 0.65) * (end - start))[:2]
            elif beside and i == (1 if blocked else 0):
                kind = "pillar"
                xy = None
            else:
                xy = np.array([rng.uniform(0.5, w - 0.5), rng.uniform(0.5, d - 0.5)])
            if xy is None:  # 0.1 m beside the start, across the leg's main direction
                c, h = _box(rng, kind, start[:2], w, d, h_max, top)
                axis = int(np.argmax(np.abs(normal[:2])))
                c[axis] = start[axis] + rng.choice([-1.0, 1.0]) * (h[axis] + CLEARANCE + 0.1)
                margin = 0.05
            else:
                c, h = _box(rng, kind, xy, w, d, h_max, top)
                margin = 0.3
            away = not infeasible or abs(c[0] - w / 2) > h[0] + CLEARANCE + 0.5
            if away and _clear_of([start, end], c, h, margin):
                prisms.append((c, h))
                boxes.append(kind)
                break
    return boxes


def _case(rng: np.random.Generator, index: int, horizontal_only: bool,
          dtype: str) -> tuple[Problem, CaseInfo]:
    w, d = rng.uniform(8.0, 30.0), rng.uniform(8.0, 30.0)
    h_max = rng.uniform(2.5, 3.0) if horizontal_only else rng.uniform(4.0, 8.0)
    top = h_max + 0.5
    infeasible = index % INFEASIBLE_EVERY == INFEASIBLE_EVERY - 1
    z = 1.2 if horizontal_only else rng.uniform(1.0, min(2.5, h_max - 1.0))
    start, end = _leg_ends(rng, w, d, z, h_max, infeasible, horizontal_only)
    prisms = _walls(w, d, top)
    coeffs, d_safety, described = [], [], []
    if infeasible:
        parts, centre, d_close = _closing_wall(rng, w, d, h_max, top, z, horizontal_only)
        prisms += parts
        coeffs.append(np.stack([centre, np.zeros(3), np.zeros(3)], axis=1))
        d_safety.append(d_close)
        described.append("static in the opening")
    blocked = not infeasible and rng.random() < 0.3
    beside = not infeasible and rng.random() < 0.15
    boxes = _place_boxes(rng, prisms, start, end, (w, d, h_max, top), infeasible,
                         horizontal_only, blocked, beside)
    n_obstacles = int(rng.choice([0, 1, 2, 3], p=[0.15, 0.45, 0.25, 0.15]))
    v_max, a_max = 2.0, 1.0
    tf = float(np.linalg.norm(end - start)) / v_max * rng.uniform(1.0, 1.2)
    for _ in range(min(n_obstacles, OBSTACLE_SLOTS - len(coeffs))):
        c, what = _obstacle(rng, start, end, tf, horizontal_only)
        coeffs.append(c)
        d_safety.append(rng.uniform(0.8, 1.2))
        described.append(what)
    room = make_room(np.array([p[0] for p in prisms]), np.array([p[1] for p in prisms]),
                     clearance=CLEARANCE, h_max=h_max, pad_to=PRISM_SLOTS, dtype=dtype)
    leg = make_leg(start, end, tf, v_start=np.zeros(3) if rng.random() < 0.5 else None,
                   dtype=dtype)
    obstacles = make_obstacles(coeffs, d_safety, pad_to=OBSTACLE_SLOTS, dtype=dtype)
    problem = make_problem(room, leg, v_max=v_max, a_max=a_max, a=1.0,
                           b=float(rng.choice([0.0, 1.0, 3.0, 10.0])), obstacles=obstacles,
                           dtype=dtype)
    info = CaseInfo(index=index, room=(float(w), float(d)), h_max=float(h_max),
                    boxes=tuple(boxes), leg_length=float(np.linalg.norm(end - start)),
                    line_blocked=blocked, starts_beside=beside, obstacles=tuple(described),
                    expectation="infeasible" if infeasible else "unknown")
    return problem, info


def generate(count: int, seed: int = 0, *, nstep: int = 50, horizontal_only: bool = False,
             dtype: str = "float64") -> tuple[Problem, Config, list[CaseInfo]]:
    """``count`` seeded cases of one static shape: ``(batched Problem (leading axis count),
    Config, infos)`` (see the module docstring)."""
    if not isinstance(count, int) or count < 1:
        raise InvalidProblemError("count", count, "must be an integer >= 1")
    config = Config(nstep=nstep, horizontal_only=horizontal_only)
    rng = np.random.default_rng([seed, int(horizontal_only)])
    problems, infos, rejected = [], [], 0
    while len(problems) < count:
        problem, info = _case(rng, len(problems), horizontal_only, dtype)
        try:
            check_problem(problem, config)
        except InvalidProblemError:
            rejected += 1
            if rejected > 50 * (len(problems) + 1):
                raise
            continue
        problems.append(to_host(problem))
        infos.append(info)
    return stack(problems), config, infos
