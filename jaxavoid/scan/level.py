"""Levelling: the floor plane, the up direction, the ceiling and the dominant wall direction.

All points are ``(N, 3)`` arrays in metres. Rotations are ``(3, 3)`` matrices acting on column
vectors (``p' = R @ p``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScanError

UP_PRIORS = {"z": (0, 0, 1), "-z": (0, 0, -1), "y": (0, 1, 0), "-y": (0, -1, 0),
             "x": (1, 0, 0), "-x": (-1, 0, 0)}
"""Named up directions; a depth camera frame (z forward, y down) has up ``"-y"``."""


@dataclasses.dataclass(frozen=True)
class Plane:
    """Plane ``normal . p + offset = 0`` (unit ``normal``), its ``inliers`` (indices)."""

    normal: np.ndarray
    offset: float
    inliers: np.ndarray


def rotate(points: ArrayLike, rot: np.ndarray) -> np.ndarray:
    """``(N, 3)`` points rotated by ``rot`` (``R @ p`` per row), without threaded BLAS."""
    return np.einsum("ij,nj->ni", rot, points)


def plane_distance(points: ArrayLike, normal: np.ndarray, offset: float) -> np.ndarray:
    """``(N,)`` signed distances ``normal . p + offset`` (m), without threaded BLAS."""
    return np.einsum("nj,j->n", points, normal) + offset


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through ``(N, 3)`` points: ``(unit normal (3,), offset)``."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    n = vt[-1]
    return n, -float(n @ centre)


def _ransac(points, dist, iterations, seed, max_points: int = 10000):
    """Largest plane (open3d RANSAC) fitted on at most ``max_points`` random points;
    returns ``(normal, offset, inlier indices into points)``."""
    import open3d as o3d

    from .prep import to_o3d

    sample = points
    if points.shape[0] > max_points:
        pick = np.random.default_rng(seed).choice(points.shape[0], max_points, replace=False)
        sample = points[pick]
    o3d.utility.random.seed(seed)
    model, _ = to_o3d(sample).segment_plane(dist, 3, iterations)
    n, d = np.asarray(model[:3], float), float(model[3])
    return n, d, np.flatnonzero(np.abs(plane_distance(points, n, d)) < dist)


def find_floor(points: np.ndarray, normals: np.ndarray, up: np.ndarray | None, *, dist: float,
               max_tilt_deg: float = 35.0, below_frac: float = 0.05, min_points: int = 50,
               tries: int = 6, seed: int = 0) -> Plane | None:
    """The largest plane near-perpendicular to ``up`` with (almost) every point above it.

    Candidates are points whose normal is within ``max_tilt_deg + 10`` degrees of ``up``;
    RANSAC (``dist`` m) picks the largest plane, which is kept when at most ``below_frac`` of
    all points lie more than ``3 dist`` below it, else removed and the search repeated.
    The returned normal points up (towards the points), refined by least squares.
    """
    up = np.asarray(up, float) / np.linalg.norm(up)
    cos_cand = np.cos(np.deg2rad(max_tilt_deg + 10.0))
    idx = np.flatnonzero(np.abs(plane_distance(normals, up, 0.0)) >= cos_cand)
    for k in range(tries):
        if idx.size < max(min_points, 3):
            return None
        n, d, inl = _ransac(points[idx], dist, 300, seed + k)
        if inl.size < min_points:
            return None
        if n @ up < 0:
            n, d = -n, -d
        sel = idx[inl]
        if n @ up >= np.cos(np.deg2rad(max_tilt_deg)):
            n, d = fit_plane(points[sel])
            if n @ up < 0:
                n, d = -n, -d
            dist_all = plane_distance(points, n, d)
            below = np.mean(dist_all < -3 * dist)
            if below <= below_frac:
                near = np.flatnonzero(np.abs(dist_all) < dist)
                return Plane(n, d, near)
        idx = np.setdiff1d(idx, sel, assume_unique=True)
    return None


def _canonical(axis: np.ndarray) -> np.ndarray:
    """``axis`` or ``-axis``: the one pointing along +z, else along -y, else along +x."""
    for ref in ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)):
        d = float(np.dot(axis, ref))
        if abs(d) > 1e-6:
            return axis if d > 0 else -axis
    return axis


def _axial_mode(pool: np.ndarray, cos_win: float, seeds: int = 128) -> np.ndarray:
    """The densest axis (sign-free direction) of unit vectors ``pool`` ``(M, 3)``: the seed
    (an evenly spaced subset of ``pool``) with most vectors within the window, refined by
    axial mean shift (principal axis of the window's members) until it stops moving."""
    pick = pool[np.linspace(0, pool.shape[0] - 1, min(seeds, pool.shape[0])).astype(np.int64)]
    support = (np.abs(np.einsum("sj,nj->sn", pick, pool)) > cos_win).sum(axis=1)
    axis = pick[int(np.argmax(support))]
    for _ in range(30):
        member = pool[np.abs(np.einsum("nj,j->n", pool, axis)) > cos_win]
        _, vec = np.linalg.eigh(np.einsum("ni,nj->ij", member, member))
        new = vec[:, -1] * (1.0 if vec[:, -1] @ axis >= 0 else -1.0)
        done = float(new @ axis) > 1 - 1e-12
        axis = new / np.linalg.norm(new)
        if done:
            break
    return axis


def up_candidates(normals: np.ndarray, *, count: int = 6, window_deg: float = 15.0,
                  max_normals: int = 20000) -> list[np.ndarray]:
    """Candidate up directions ``(3,)`` (unit vectors, best first) of an unorganized cloud
    in any orientation, from the dominant directions of its ``(N, 3)`` surface normals.

    Indoors, floor/ceiling and walls make a few dense clusters of (sign-free) normal axes. The
    densest axis is found by a mode search on the sphere: among evenly spaced seed normals,
    the one with most normals within ``window_deg`` of its axis, refined by axial mean shift
    (the principal eigenvector of the scatter matrix of the normals in the window, repeated
    until it stops moving; sign-free, so arbitrary normal signs do not matter). Normals
    within ``2 window_deg`` of that axis are then removed and the next axis is sought, until
    ``count / 2`` axes are found or fewer than 2 % of the normals remain in a window. Unlike
    the eigenvectors of the whole scatter matrix, this stays well defined when two clusters
    hold as many normals (a square room, walls as large as the floor).

    The axes are ranked by support (normals in the window: area, for a voxel-downsampled
    cloud), each given as both signs, the one pointing along +z (else -y, else +x) first.
    The normals alone cannot tell the floor from the ceiling or a wall: try each candidate
    (e.g. with :func:`find_floor`) and judge the planes found. At most ``count`` vectors are
    returned (none without usable normals); the result is deterministic. ``max_normals``
    caps the normals used (an evenly spaced subset). Raises ScanError for a non-``(N, 3)``
    input or ``count < 1``.
    """
    arr = np.asarray(normals, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ScanError(f"normals must be an (N, 3) array, got shape {arr.shape}")
    if count < 1:
        raise ScanError(f"count = {count!r}: must be >= 1")
    arr = arr[np.isfinite(arr).all(axis=1)]
    length = np.linalg.norm(arr, axis=1)
    arr = arr[length > 0.5] / length[length > 0.5, None]
    if arr.shape[0] > max_normals:
        arr = arr[np.linspace(0, arr.shape[0] - 1, max_normals).astype(np.int64)]
    cos_win = np.cos(np.deg2rad(window_deg))
    cos_out = np.cos(np.deg2rad(min(2 * window_deg, 89.0)))
    min_support = max(3, int(0.02 * arr.shape[0]))
    free = np.ones(arr.shape[0], bool)
    found = []
    while 2 * len(found) < count and free.sum() >= min_support:
        axis = _axial_mode(arr[free], cos_win)
        near = np.abs(np.einsum("nj,j->n", arr, axis))
        support = int(np.sum(near[free] > cos_win))
        if support < min_support:
            break
        found.append((support, _canonical(axis)))
        free &= near < cos_out
    found.sort(key=lambda item: -item[0])
    out = [v for _, axis in found for v in (axis, -axis)]
    return out[:count]


def rotation_between(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b``, ``(3, 3)``."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-12:  # opposite: turn half a circle about any perpendicular axis
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def rot_z(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about +z, ``(3, 3)``."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wall_angle(points: np.ndarray, normals: np.ndarray, *, dist: float, min_points: int = 50,
               planes: int = 8, seed: int = 0) -> float:
    """Dominant wall direction of a levelled cloud: yaw (rad, in [-pi/4, pi/4)).

    RANSAC (``dist`` m) extracts up to ``planes`` planes from the points whose normals are
    roughly horizontal; the vertical ones (normal within 6 degrees of horizontal, at least
    ``min_points`` inliers) vote with their inlier counts for their normal's angle modulo 90
    degrees, averaged around the largest plane's angle. Plane fits, unlike local normals, are
    not biased by depth-camera quantisation.
    """
    idx = np.flatnonzero((np.abs(normals[:, 2]) < np.sin(np.deg2rad(40.0)))
                         & (points[:, 2] > 3 * dist))
    votes = []
    for k in range(planes):
        if idx.size < max(min_points, 3):
            break
        n, _, inl = _ransac(points[idx], dist, 300, seed + k)
        if inl.size < min_points:
            break
        if abs(n[2]) < np.sin(np.deg2rad(6.0)):
            votes.append((4.0 * np.arctan2(n[1], n[0]), inl.size))
        idx = np.delete(idx, inl)
    if not votes:
        return 0.0
    quad = np.array([v[0] for v in votes])
    weight = np.array([v[1] for v in votes], float)
    ref = quad[np.argmax(weight)]
    near = np.abs(np.angle(np.exp(1j * (quad - ref)))) < np.deg2rad(4 * 10.0)
    mean = np.angle(np.sum(weight[near] * np.exp(1j * (quad[near] - ref)))) + ref
    angle = float(np.angle(np.exp(1j * mean))) / 4.0
    return float((angle + np.pi / 4) % (np.pi / 2) - np.pi / 4)


def find_ceiling(points: np.ndarray, normals: np.ndarray, *, dist: float, min_height: float = 1.8,
                 min_area: float = 1.0, voxel: float = 0.05, above_frac: float = 0.02,
                 tries: int = 4, seed: int = 0) -> float | None:
    """Height (m) of the ceiling in a levelled cloud, or None when the data show none.

    The ceiling is the largest horizontal plane above ``min_height`` covering at least
    ``min_area`` m^2 (inliers times ``voxel^2``) with at most ``above_frac`` of the points
    more than ``3 dist`` above it.
    """
    cand = np.flatnonzero((np.abs(normals[:, 2]) > np.cos(np.deg2rad(10.0)))
                          & (points[:, 2] > min_height))
    min_points = max(int(min_area / voxel**2), 10)
    for k in range(tries):
        if cand.size < min_points:
            return None
        n, d, inl = _ransac(points[cand], dist, 200, seed + k)
        sel = cand[inl]
        if inl.size < min_points:
            return None
        if abs(n[2]) > np.cos(np.deg2rad(5.0)):
            z = float(np.median(points[sel, 2]))
            if np.mean(points[:, 2] > z + 3 * dist) <= above_frac:
                return z
        cand = np.setdiff1d(cand, sel, assume_unique=True)
    return None


def level_transform(floor: Plane) -> tuple[np.ndarray, float]:
    """``(R (3, 3), dz)``: ``R @ p + (0, 0, dz)`` puts the floor at z = 0 with z up."""
    rot = rotation_between(floor.normal, [0.0, 0.0, 1.0])
    return rot, floor.offset


def check_up(up: str | ArrayLike) -> np.ndarray | None:
    """``up`` as a unit vector, or None for ``"auto"``; raises ScanError when invalid."""
    if isinstance(up, str):
        if up == "auto":
            return None
        if up not in UP_PRIORS:
            raise ScanError(f"up = {up!r}: expected 'auto', one of {sorted(UP_PRIORS)} or a vector")
        return np.asarray(UP_PRIORS[up], float)
    v = np.asarray(up, float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise ScanError(f"up = {up!r}: must be a non-zero 3-vector")
    return v / np.linalg.norm(v)
