"""Reading ASTM E57 scans (pye57 / libE57Format) into a registered :class:`~.cloud.Cloud`.

Each scan of an E57 file holds its points in the scanner's own frame (cartesian x/y/z or
spherical range/azimuth/elevation, metres and radians) and a pose (unit quaternion
``w, x, y, z`` and translation, metres) mapping them into the file's common frame:
``p_file = R @ p_scan + t``. A scan without a pose has the identity pose. The scanner of scan
``i`` stands at its pose translation.

The points are read in blocks with libE57's reader (not ``pye57.E57.read_scan``, which reads
everything at once and drops only the invalid flags of one coordinate system). A point is
dropped when any ``cartesianInvalidState`` / ``sphericalInvalidState`` it carries is non-zero,
or when its coordinates are not finite.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import ScanError
from .cloud import Cloud

_CARTESIAN = ("cartesianX", "cartesianY", "cartesianZ")
_SPHERICAL = ("sphericalRange", "sphericalAzimuth", "sphericalElevation")
_FLAGS = ("cartesianInvalidState", "sphericalInvalidState")
_BLOCK = 1 << 20
"""Points read per libE57 call."""


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of a quaternion ``(4,)`` ``(w, x, y, z)``, normalised first;
    raises ValueError for a zero or non-finite quaternion."""
    q = np.asarray(q, dtype=float).reshape(4)
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"rotation quaternion {q.tolist()} is zero or not finite")
    w, x, y, z = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _reason(exc: BaseException) -> str:
    """The first line of a libE57 message (the rest is debug context)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _to_xyz(block: np.ndarray, spherical: bool) -> np.ndarray:
    """``(n, 3)`` cartesian points of a block of x/y/z or range/azimuth/elevation rows."""
    if not spherical:
        return block
    r, az, el = block[:, 0], block[:, 1], block[:, 2]
    return np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az),
                            r * np.sin(el)])


def _scan_points(f, index: int, path: Path) -> np.ndarray:
    """``(n, 3)`` valid points of scan ``index`` in its own (scanner) frame."""
    header = f.get_header(index)
    fields = set(header.point_fields)
    if set(_CARTESIAN) <= fields:
        names, spherical = _CARTESIAN, False
    elif set(_SPHERICAL) <= fields:
        names, spherical = _SPHERICAL, True
    else:
        raise ScanError(f"{path}: scan {index} has neither cartesian nor spherical coordinates "
                        f"(point fields: {', '.join(sorted(fields))})")
    flags = [k for k in _FLAGS if k in fields]
    count = int(header.point_count)
    if count == 0:
        return np.zeros((0, 3))
    data, buffers = f.make_buffers(list(names) + flags, min(count, _BLOCK))
    reader = header.points.reader(buffers)
    out = []
    try:
        while True:
            n = int(reader.read())
            if n <= 0:
                break
            block = np.column_stack([data[k][:n] for k in names]).astype(float)
            keep = np.ones(n, bool)
            for k in flags:
                keep &= data[k][:n] == 0
            xyz = _to_xyz(block[keep], spherical)
            out.append(xyz[np.isfinite(xyz).all(axis=1)])
    finally:
        reader.close()
    return np.concatenate(out) if out else np.zeros((0, 3))


def _pose(f, index: int, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(R (3, 3), t (3,))`` of scan ``index`` (identity without a pose)."""
    header = f.get_header(index)
    t = np.asarray(header.translation, dtype=float).reshape(3)
    try:
        rot = quaternion_matrix(header.rotation)
    except ValueError as exc:
        raise ScanError(f"{path}: scan {index} pose: {exc}") from None
    if not np.all(np.isfinite(t)):
        raise ScanError(f"{path}: scan {index} pose translation {t.tolist()} is not finite")
    return rot, t


def _read_all(f, path: Path) -> tuple[list[np.ndarray], np.ndarray]:
    """Registered points of every scan and the ``(S, 3)`` scan positions."""
    scans = int(f.scan_count)
    if scans == 0:
        raise ScanError(f"{path}: the E57 file holds no scans (no data3D entries)")
    parts, origins = [], np.zeros((scans, 3))
    for i in range(scans):
        rot, t = _pose(f, i, path)
        local = _scan_points(f, i, path)
        parts.append(np.einsum("ij,nj->ni", rot, local) + t)
        origins[i] = t
    return parts, origins


def read_e57(path: str | os.PathLike, *, min_points: int = 10) -> Cloud:
    """Reads every scan of an E57 file, registered into the file's common frame (metres).

    Returns a :class:`Cloud` whose ``origins`` ``(S, 3)`` are the S scans' pose translations
    and whose ``station`` is each point's scan index. Invalid-flagged and non-finite points
    are dropped; spherical scans are converted to cartesian.

    Raises ScanError for a missing, empty, corrupt or non-E57 file, a file without scans, an
    unusable pose, or fewer than ``min_points`` valid points.
    """
    path = Path(path)
    if not path.is_file():
        raise ScanError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise ScanError(f"{path}: file is empty")
    import pye57

    error = pye57.libe57.E57Exception
    try:
        f = pye57.E57(str(path))
    except (error, OSError, ValueError, RuntimeError) as exc:
        raise ScanError(f"{path}: not a readable E57 file ({_reason(exc)})") from None
    try:
        parts, origins = _read_all(f, path)
    except ScanError:
        raise
    except (error, OSError, ValueError, TypeError, KeyError, IndexError, RuntimeError) as exc:
        raise ScanError(f"{path}: corrupt E57 file ({_reason(exc)})") from None
    finally:
        f.close()
    station = np.concatenate([np.full(len(p), i, np.int64) for i, p in enumerate(parts)])
    points = np.concatenate(parts)
    if points.shape[0] < min_points:
        raise ScanError(f"{path}: only {points.shape[0]} valid points (need {min_points})")
    return Cloud(points, station, origins, str(path))


def write_e57(cloud: Cloud, path: str | os.PathLike) -> None:
    """Writes a :class:`Cloud` as an E57 file of one scan per station (pye57).

    Each scan holds its station's points relative to the station (float32 coordinates, as
    pye57 writes them) and a pose with the station as translation and no rotation, so
    :func:`read_e57` gives back the points and the origins (stations without points are left
    out). Raises ScanError when some point has no station or the file cannot be written.
    """
    import pye57

    path = Path(path)
    if np.any(cloud.station < 0):
        raise ScanError(f"{path}: every point needs a station to be written as E57 "
                        f"({int(np.sum(cloud.station < 0))} have none)")
    try:
        with pye57.E57(str(path), mode="w") as f:
            for k, at in enumerate(cloud.origins):
                local = cloud.points[cloud.station == k] - at
                if len(local) == 0:
                    continue
                data = {"cartesianX": local[:, 0], "cartesianY": local[:, 1],
                        "cartesianZ": local[:, 2]}
                f.write_scan_raw(data, name=f"station {k + 1}",
                                 rotation=np.array([1.0, 0.0, 0.0, 0.0]),
                                 translation=np.asarray(at, float))
    except (OSError, RuntimeError, ValueError) as exc:
        raise ScanError(f"{path}: could not be written ({_reason(exc)})") from None
