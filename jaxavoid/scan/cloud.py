"""Scans with sensor origins: one entry point, :func:`read_scan`, for every supported format.

A :class:`Cloud` holds the points of a scan in one registered frame (metres) together with the
sensor positions they were measured from, where the file says (E57 scan poses, the VIEWPOINT
of a PCD depth-camera frame) or the caller gives them. Every failure is a
:class:`~jaxavoid.errors.ScanError` naming the file.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScanError
from . import io

SCAN_FORMATS = (".e57", ".las", ".laz") + io.FORMATS
"""File suffixes :func:`read_scan` accepts."""

_DEFAULT_VIEWPOINT = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


@dataclasses.dataclass(frozen=True)
class Cloud:
    """A scan: points in one registered frame and the sensor positions they were seen from.

    Attributes:
      points: ``(N, 3)`` float64 finite points, metres.
      station: ``(N,)`` int64 row of ``origins`` each point was measured from, or -1 where the
        sensor position is not known.
      origins: ``(S, 3)`` float64 sensor positions, metres, same frame as ``points`` (S may
        be 0).
      path: the source file, or ``''``.

    Raises ScanError when the shapes do not fit together or a station index is out of range.
    """

    points: np.ndarray
    station: np.ndarray
    origins: np.ndarray
    path: str = ""

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=float)
        station = np.asarray(self.station, dtype=np.int64)
        origins = np.asarray(self.origins, dtype=float)
        where = self.path or "cloud"
        if origins.size == 0:
            origins = origins.reshape(0, 3)
        if origins.ndim != 2 or origins.shape[1] != 3:
            raise ScanError(f"{where}: origins must be an (S, 3) array, got shape "
                            f"{origins.shape}")
        if points.ndim != 2 or points.shape[1] != 3:
            raise ScanError(f"{where}: points must be an (N, 3) array, got shape {points.shape}")
        if station.shape != (points.shape[0],):
            raise ScanError(f"{where}: station must have shape ({points.shape[0]},), got "
                            f"{station.shape}")
        if station.size and (station.min() < -1 or station.max() >= origins.shape[0]):
            raise ScanError(f"{where}: station indices must lie in [-1, {origins.shape[0]}) "
                            f"(there are {origins.shape[0]} origins)")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "station", station)
        object.__setattr__(self, "origins", origins)
        object.__setattr__(self, "path", str(self.path))


def _show(value) -> object:
    """A short form of a user value for an error message."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return value
    return arr.tolist() if arr.size <= 12 else f"<array of shape {arr.shape}>"


def _check_origin(path: Path, origin: ArrayLike) -> np.ndarray:
    """``origin`` as an ``(S, 3)`` float64 array of finite positions, or ScanError."""
    try:
        arr = np.asarray(origin, dtype=float)
    except (TypeError, ValueError):
        raise ScanError(f"{path}: origin = {_show(origin)!r}: must be a (3,) or (S, 3) array of "
                        "sensor positions in metres") from None
    if arr.shape == (3,):
        arr = arr.reshape(1, 3)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] == 0:
        raise ScanError(f"{path}: origin = {_show(origin)!r}: must be a (3,) or (S, 3) array of "
                        f"sensor positions in metres, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ScanError(f"{path}: origin = {_show(origin)!r}: sensor positions must be finite")
    return arr


def _with_origin(cloud: Cloud, path: Path, origin: np.ndarray, given) -> Cloud:
    """``cloud`` with the user's origins: one row takes every point, S rows replace the S scan
    positions of an E57 file."""
    n = cloud.points.shape[0]
    if origin.shape[0] == 1:
        return Cloud(cloud.points, np.zeros(n, np.int64), origin, cloud.path)
    scans = cloud.origins.shape[0]
    if path.suffix.lower() != ".e57" or scans != origin.shape[0]:
        what = f"{scans} scans" if path.suffix.lower() == ".e57" else "no scan positions"
        raise ScanError(f"{path}: origin = {_show(given)!r}: shape {origin.shape} has "
                        f"{origin.shape[0]} rows but the file holds {what}; give one (3,) "
                        "position, or one row per scan of an E57 file")
    return Cloud(cloud.points, cloud.station, origin, cloud.path)


def _read_o3d(path: Path, min_points: int) -> Cloud:
    """A PLY/PCD/XYZ cloud; a PCD depth-camera frame (organized) sits at its VIEWPOINT, an
    unorganized PCD only when its VIEWPOINT is not the default identity."""
    pts = io.read_cloud(path, min_points=min_points)
    origins = np.zeros((0, 3))
    if path.suffix.lower() == ".pcd":
        view = io.pcd_viewpoint(path)
        if io.is_organized(path):
            origins = (view[:3] if view is not None else np.zeros(3)).reshape(1, 3)
        elif view is not None and not np.array_equal(view, _DEFAULT_VIEWPOINT):
            origins = view[:3].reshape(1, 3)
    station = np.full(pts.shape[0], 0 if origins.shape[0] else -1, dtype=np.int64)
    return Cloud(pts, station, origins, str(path))


def read_scan(path: str | os.PathLike, *, origin: ArrayLike | None = None,
              min_points: int = 10) -> Cloud:
    """Reads a scan of any format in :data:`SCAN_FORMATS` with its sensor origins.

    E57: every scan registered by its pose, origins at the pose translations. LAS/LAZ: no
    origins. PLY/PCD/XYZ: :func:`jaxavoid.scan.io.read_cloud`; an organized PCD has its origin
    at the header's VIEWPOINT translation (default 0, 0, 0), an unorganized PCD only when its
    VIEWPOINT is not the default.

    ``origin`` (metres, file frame) overrides the file: a ``(3,)`` position (or one row) takes
    every point as station 0; ``(S, 3)`` with S > 1 replaces the S scan positions of an E57
    file of S scans (the points stay registered by the stored poses).

    Raises ScanError for an unknown suffix, a missing, empty or corrupt file, fewer than
    ``min_points`` valid points, or an invalid ``origin``.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in SCAN_FORMATS:
        raise ScanError(f"{p}: unknown point cloud format {suffix or '(no suffix)'!r}; "
                        f"expected one of {', '.join(SCAN_FORMATS)}")
    given = None if origin is None else _check_origin(p, origin)
    if suffix == ".e57":
        from .e57 import read_e57

        cloud = read_e57(p, min_points=min_points)
    elif suffix in (".las", ".laz"):
        from .las import read_las

        cloud = read_las(p, min_points=min_points)
    else:
        cloud = _read_o3d(p, min_points)
    return cloud if given is None else _with_origin(cloud, p, given, origin)
