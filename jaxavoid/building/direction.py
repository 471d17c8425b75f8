"""Horizontal directions of triangle meshes, modulo 90 degrees.

A building's walls run along two perpendicular directions, so a direction is only known
modulo 90 degrees: every angle here is in radians and wrapped into ``[-pi/4, pi/4]``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

QUARTER = math.pi / 2
"""A quarter turn, radians: the period of a wall direction."""
WINDOW = math.radians(2.0)
"""Half-width of the window, radians, within which angles count as the same direction."""
BINS = 360
"""Histogram bins per quarter turn (0.25 degree each) used to find the dominant angle."""
VERTICAL = 0.1
"""A face is vertical when the z component of its unit normal is at most this."""


def wrap_quarter(angle: float) -> float:
    """``angle`` (rad) shifted by a multiple of 90 degrees into ``[-pi/4, pi/4]``."""
    return float(angle - QUARTER * round(angle / QUARTER))


def rotate_z(points: ArrayLike, angle: float) -> np.ndarray:
    """``(N, 3)`` points (m) rotated by ``angle`` (rad, counter-clockwise) about the z axis."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    c, s = math.cos(angle), math.sin(angle)
    out = points.copy()
    out[:, 0] = c * points[:, 0] - s * points[:, 1]
    out[:, 1] = s * points[:, 0] + c * points[:, 1]
    return out


def dominant_angle(angles: ArrayLike, weights: ArrayLike, window: float = WINDOW) -> float:
    """The weighted dominant direction, modulo 90 degrees, of ``angles`` (rad).

    The angles are binned modulo 90 degrees with their ``weights`` (e.g. lengths in metres or
    areas in square metres); the bin whose ``+-window`` neighbourhood holds the most weight
    wins, and the result is the weighted circular mean (period 90 degrees) of the angles in
    that neighbourhood, in ``[-pi/4, pi/4]``. Returns 0.0 when every weight is zero.
    """
    angles = np.mod(np.asarray(angles, dtype=float).ravel(), QUARTER)
    weights = np.asarray(weights, dtype=float).ravel()
    if angles.size == 0 or not np.any(weights > 0):
        return 0.0
    index = np.minimum((angles / QUARTER * BINS).astype(int), BINS - 1)
    hist = np.bincount(index, weights=weights, minlength=BINS)
    half = max(1, int(round(window / QUARTER * BINS)))
    kernel = np.ones(2 * half + 1)
    padded = np.concatenate([hist[-half:], hist, hist[:half]])
    smooth = np.convolve(padded, kernel, mode="valid")
    centre = (int(np.argmax(smooth)) + 0.5) * QUARTER / BINS
    gap = np.abs(wrap_quarter_array(angles - centre))
    near = gap <= window + QUARTER / BINS
    phase = np.sum(weights[near] * np.exp(4j * angles[near]))
    return wrap_quarter(float(np.angle(phase)) / 4.0)


def wrap_quarter_array(angles: ArrayLike) -> np.ndarray:
    """:func:`wrap_quarter` of every element of ``angles`` (rad)."""
    angles = np.asarray(angles, dtype=float)
    return angles - QUARTER * np.round(angles / QUARTER)


def face_normals(vertices: ArrayLike, faces: ArrayLike) -> np.ndarray:
    """``(M, 3)`` normals of the triangles ``faces`` (``(M, 3)`` vertex indices) of the mesh
    ``vertices`` (``(N, 3)``, m); each normal's length is twice the triangle's area (m^2)."""
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces, dtype=int)]
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def horizontal_direction(vertices: ArrayLike, faces: ArrayLike) -> float:
    """The principal horizontal direction of a mesh, radians modulo 90 degrees.

    ``vertices`` ``(N, 3)`` (m) and triangle ``faces`` ``(M, 3)``. The direction is the
    area-weighted dominant angle of the horizontal normals of the mesh's vertical faces (a
    wall's sides and ends, a column's faces); a mesh without vertical faces falls back to the
    principal axis of its vertices' horizontal spread, and to 0.0 when that is isotropic.
    """
    normals = face_normals(vertices, faces)
    length = np.linalg.norm(normals, axis=1)
    horizontal = np.hypot(normals[:, 0], normals[:, 1])
    vertical = (length > 0) & (np.abs(normals[:, 2]) <= VERTICAL * length)
    if np.any(vertical):
        angles = np.arctan2(normals[vertical, 1], normals[vertical, 0])
        return dominant_angle(angles, horizontal[vertical])
    points = np.asarray(vertices, dtype=float)[np.unique(np.asarray(faces, dtype=int))]
    if len(points) < 2:
        return 0.0
    spread = np.cov((points[:, :2] - points[:, :2].mean(axis=0)).T)
    values, vectors = np.linalg.eigh(spread)
    if values[1] - values[0] <= 1e-9 * max(values[1], 1e-300):
        return 0.0
    return wrap_quarter(float(math.atan2(vectors[1, 1], vectors[0, 1])))


def horizontal_extent(vertices: ArrayLike, angle: float) -> tuple[float, float]:
    """Horizontal extents (m) of ``(N, 3)`` points along ``angle`` (rad) and across it."""
    own = rotate_z(vertices, -angle)
    span = np.ptp(own[:, :2], axis=0) if len(own) else np.zeros(2)
    return float(span[0]), float(span[1])
