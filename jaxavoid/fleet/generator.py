"""Seeded random fleets whose legs cross: the test and benchmark population of the schemes.

Every UAV starts on a circle around the centre of an empty hall and flies to near the
opposite point, so the legs cross close to the centre at about the same time; start delays
and speeds vary, so some pairs meet and some miss each other. Units: metres and seconds.
"""

from __future__ import annotations

import numpy as np

from ..errors import FleetError
from ..problem import make_leg, make_problem, make_room
from .members import FleetMember


def random_fleet(seed: int, count: int, *, radius: float = 7.0, hall: float = 20.0,
                 height: float = 4.0, uav_radius: float = 0.3, margin: float = 0.2,
                 dtype: str = "float64") -> list[FleetMember]:
    """``count`` UAVs (2..8) crossing an empty ``hall`` x ``hall`` m hall of ceiling
    ``height`` m.

    Starts lie on a circle of ``radius`` m at random angles; each end is the start's opposite
    point turned by up to 25 degrees; all starts and ends are at least twice the separation
    ``2 r + margin`` apart.
    Flight heights are 1.5 m give or take 5 cm, start delays 0..2 s, scheduled speeds
    0.8..1.4 m/s with ``v_max = 2`` m/s and ``a_max = 1.5`` m/s^2; each leg starts and ends
    in a hover. The same seed gives the same fleet.
    """
    if isinstance(count, bool) or not isinstance(count, int) or not 2 <= count <= 8:
        raise FleetError("count", count, "must be an integer from 2 to 8")
    rng = np.random.default_rng(seed)
    # Starts and ends all lie on the circle, pairwise at least twice the separation apart.
    spacing = 2.0 * np.arcsin(min(1.0, 2.0 * (2.0 * uav_radius + margin) / (2.0 * radius)))
    ends: list[float] = []
    pairs: list[tuple[float, float]] = []
    while len(pairs) < count:
        a = rng.uniform(0.0, 2.0 * np.pi)
        b = a + np.pi + rng.uniform(-1.0, 1.0) * np.deg2rad(25.0)
        if all(abs((c - e + np.pi) % (2.0 * np.pi) - np.pi) > spacing
               for c in (a, b) for e in ends):
            pairs.append((a, b))
            ends += [a, b]
    centre = np.array([hall / 2.0, hall / 2.0])
    room = make_room(np.zeros((0, 3)), np.zeros((0, 3)), h_max=height, dtype=dtype)
    members = []
    for k, (a, b) in enumerate(pairs):
        z = 1.5 + rng.uniform(-0.05, 0.05)
        start = np.r_[centre + radius * np.array([np.cos(a), np.sin(a)]), z]
        end = np.r_[centre + radius * np.array([np.cos(b), np.sin(b)]), z]
        speed = rng.uniform(0.8, 1.4)
        leg = make_leg(start, end, float(np.linalg.norm(end - start) / speed),
                       v_start=np.zeros(3), v_end=np.zeros(3), dtype=dtype)
        problem = make_problem(room, leg, v_max=2.0, a_max=1.5, a=1.0, b=1.0, dtype=dtype)
        members.append(FleetMember(problem, start_time=float(rng.uniform(0.0, 2.0)),
                                   radius=uav_radius, name=f"uav{k}"))
    return members
