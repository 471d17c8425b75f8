"""Which way is up: the floor of a cloud in any orientation, floor told from ceiling.

A cloud from a terrestrial or mobile scanner may be stored in any frame (a project frame, a
rotated export). Every bounding plane of a closed room has the points on one side, so
:func:`jaxavoid.scan.level.find_floor` accepts the ceiling and the walls as readily as the
floor; this module finds them all and judges them:

1. the candidates are the planes found along the file's conventional up directions and along
   each dominant normal direction (:func:`jaxavoid.scan.level.up_candidates`);
2. with sensor positions, the floor is the plane with the scanner's blind spot at the foot
   of each station (a tripod scanner sees the ceiling straight above it and a wall straight
   beside it, but not the floor straight below; a camera looks ahead, not at its feet);
3. without them, walls drop out on support (floor and ceiling are the largest planes: a
   plane is kept with at least half the best support), and the plane along the first
   conventional direction (``z``) wins, else the largest. A cloud stored far from z-up and
   without sensor positions can therefore come out upside down: give ``up``.

Points and normals are ``(N, 3)`` metres in the file's frame; origins ``(S, 3)``.
"""

from __future__ import annotations

import numpy as np

from . import level

BLIND_HALF_ANGLE_DEG = 30.0
"""Half-angle of the blind cone below a scanner, degrees (a 300 deg vertical field)."""


def _blind_spot(plane: level.Plane, points: np.ndarray, origins: np.ndarray) -> float:
    """Plane inliers per station within half the blind cone's radius of its foot point."""
    inl = points[plane.inliers]
    count = 0
    for o in origins:
        height = float(plane.normal @ o + plane.offset)
        if height <= 0:
            return np.inf  # a floor lies below the scanner
        foot = o - height * plane.normal
        radius = max(0.5 * height * np.tan(np.deg2rad(BLIND_HALF_ANGLE_DEG)), 0.2)
        count += int(np.sum(np.linalg.norm(inl - foot, axis=1) < radius))
    return count / len(origins)


def choose_floor(points: np.ndarray, normals: np.ndarray, origins: np.ndarray,
                 priors: list[np.ndarray], *, dist: float, min_points: int,
                 max_tilt_deg: float, seed: int = 0) -> level.Plane | None:
    """The floor plane (normal pointing up into the room) among all orientations, or None.

    ``priors`` are the conventional up directions in order of preference (each searched
    within ``max_tilt_deg``); ``dist`` is the plane inlier distance (m); ``min_points`` the
    smallest support. See the module docstring for how floor, ceiling and walls are told
    apart.
    """
    found = []
    for rank, up in enumerate(priors):
        plane = level.find_floor(points, normals, up, dist=dist, max_tilt_deg=max_tilt_deg,
                                 min_points=min_points, seed=seed)
        if plane is not None:
            found.append((rank, plane))
    for up in level.up_candidates(normals):
        plane = level.find_floor(points, normals, up, dist=dist, max_tilt_deg=15.0,
                                 min_points=min_points, seed=seed)
        if plane is not None and not any(
                q.normal @ plane.normal > np.cos(np.deg2rad(10.0))
                and abs(q.offset - plane.offset) < 3 * dist for _, q in found):
            found.append((len(priors), plane))
    if not found:
        return None
    if len(origins):
        spots = [_blind_spot(q, points, origins) for _, q in found]
        best = int(np.argmin(spots))
        if np.isfinite(spots[best]) and sum(s <= spots[best] for s in spots) == 1:
            return found[best][1]
    support = max(q.inliers.size for _, q in found)
    found = [(r, q) for r, q in found if q.inliers.size >= support / 2]
    return min(found, key=lambda f: (f[0], -f[1].inliers.size))[1]
