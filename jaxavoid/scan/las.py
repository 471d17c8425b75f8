"""Reading ASPRS LAS and LAZ (laszip-compressed, through the lazrs backend) point clouds.

Coordinates are the scaled values ``X * scale + offset`` as float64 metres (the file's frame);
LAS holds no sensor positions, so every point has station -1. The points are read in chunks
(:func:`laspy.open`), so a large file is never held twice as raw records.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from ..errors import ScanError
from .cloud import Cloud

_CHUNK = 1 << 20
"""Points per chunk."""


def _truncated(path: Path, declared: int, found: int) -> str:
    return (f"{path}: truncated {path.suffix[1:].upper() or 'LAS'} file (the header declares "
            f"{declared} points, the data holds {found})")


def _read_points(path: Path) -> tuple[np.ndarray, int]:
    """``((n, 3) scaled points read, points the header declares)``; laspy errors escape. An
    uncompressed file too short for its declared records raises ScanError unread."""
    import laspy

    # laspy logs read errors (short reads) at ERROR level besides raising or returning fewer
    # points; the ScanError says the same, so keep them off the user's stderr
    log = logging.getLogger("laspy")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        with laspy.open(str(path)) as reader:
            header = reader.header
            declared = int(header.point_count)
            if not header.are_points_compressed:
                room = (path.stat().st_size - header.offset_to_point_data) \
                    // header.point_format.size
                if room < declared:
                    raise ScanError(_truncated(path, declared, max(room, 0)))
            chunks = [np.column_stack([np.asarray(c.x, dtype=float),
                                       np.asarray(c.y, dtype=float),
                                       np.asarray(c.z, dtype=float)])
                      for c in reader.chunk_iterator(_CHUNK)]
    finally:
        log.setLevel(level)
    pts = np.concatenate(chunks) if chunks else np.zeros((0, 3))
    return pts, declared


def read_las(path: str | os.PathLike, *, min_points: int = 10) -> Cloud:
    """Reads a LAS or LAZ file: a :class:`Cloud` of ``(N, 3)`` finite points (metres), no
    origins.

    Raises ScanError for a missing, empty, corrupt or truncated file (fewer point records than
    the header declares), or one with fewer than ``min_points`` finite points.
    """
    path = Path(path)
    if not path.is_file():
        raise ScanError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise ScanError(f"{path}: file is empty")
    import laspy

    kind = path.suffix[1:].upper() or "LAS"
    try:
        pts, declared = _read_points(path)
    except ScanError:
        raise
    except (laspy.errors.LaspyException, OSError, ValueError, RuntimeError, EOFError,
            KeyError, IndexError, TypeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ScanError(f"{path}: corrupt or not a {kind} file ({reason})") from None
    if pts.shape[0] < declared:
        raise ScanError(_truncated(path, declared, pts.shape[0]))
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.shape[0] < min_points:
        raise ScanError(f"{path}: only {pts.shape[0]} finite points (need {min_points})")
    return Cloud(pts, np.full(pts.shape[0], -1, np.int64), np.zeros((0, 3)), str(path))
