"""Reading and writing point clouds (PLY, PCD, XYZ) with open3d.

Every failure is a :class:`~jaxavoid.errors.ScanError` naming the file. Points come back as an
``(N, 3)`` float64 array in the file's frame (metres), non-finite points dropped.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScanError

FORMATS = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb")
"""File suffixes :func:`read_cloud` accepts."""


def _o3d():
    import open3d as o3d

    return o3d


def _read_pcd_fields(f) -> dict:
    """The ASCII header fields of an open PCD file (upper-case keys, raw string values), read
    up to the DATA line; the file is left at the start of the body."""
    fields = {}
    for _ in range(64):
        line = f.readline()
        if not line:
            break
        text = line.decode("ascii", errors="replace").strip()
        if not text or text.startswith("#"):
            continue
        key, _, value = text.partition(" ")
        fields[key.upper()] = value.strip()
        if key.upper() == "DATA":
            break
    return fields


def _pcd_header(path: Path) -> dict:
    """The ASCII header fields of a PCD file (upper-case keys, raw string values)."""
    with open(path, "rb") as f:
        return _read_pcd_fields(f)


_PLY_SIZES = {"char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2,
              "ushort": 2, "uint16": 2, "int": 4, "int32": 4, "uint": 4, "uint32": 4,
              "float": 4, "float32": 4, "double": 8, "float64": 8}


def _header_end(f, end: bytes, limit: int = 4096) -> list[str] | None:
    """Header lines up to and including the line starting with ``end`` (None: not found);
    the file is left at the start of the body."""
    lines = []
    for _ in range(limit):
        line = f.readline()
        if not line:
            return None
        text = line.decode("ascii", errors="replace").strip()
        lines.append(text)
        if text.upper().startswith(end.decode().upper()):
            return lines
    return None


def _body_lines(f) -> int:
    return sum(1 for line in f if line.strip())


def _declared_vs_body(path: Path, suffix: str) -> tuple[int, int] | None:
    """``(points the header declares, points the body can hold)`` of a PLY or PCD file, or
    None when the body's size cannot be told (list properties, compressed data)."""
    with open(path, "rb") as f:
        if suffix == ".ply":
            lines = _header_end(f, b"end_header")
            if lines is None:
                raise ScanError(f"{path}: corrupt PLY file (no end_header line)")
            fmt, count, record, sized = "ascii", 0, 0, True
            current = None
            for text in lines:
                words = text.split()
                if words[:1] == ["format"] and len(words) > 1:
                    fmt = words[1]
                elif words[:1] == ["element"] and len(words) == 3:
                    current = words[1]
                    if current == "vertex":
                        count = int(words[2])
                elif words[:1] == ["property"] and current == "vertex":
                    if words[1] == "list" or words[1] not in _PLY_SIZES:
                        sized = False
                    else:
                        record += _PLY_SIZES[words[1]]
            if fmt == "ascii":
                return count, _body_lines(f)
            if not sized or record == 0:
                return None
            body = path.stat().st_size - f.tell()
            return count, body // record
        fields = {k: v.split() for k, v in _read_pcd_fields(f).items()}
        if "DATA" not in fields:
            return None
        count = int(fields.get("POINTS", ["0"])[0])
        data = fields.get("DATA", ["ascii"])[0].lower()
        if data == "ascii":
            return count, _body_lines(f)
        if data != "binary":
            return None
        sizes = [int(v) for v in fields.get("SIZE", [])]
        counts = [int(v) for v in fields.get("COUNT", ["1"] * len(sizes))]
        record = sum(a * b for a, b in zip(sizes, counts, strict=False))
        if record == 0:
            return None
        return count, (path.stat().st_size - f.tell()) // record


def _check_body(path: Path, suffix: str) -> None:
    """Raises :class:`ScanError` for a PLY or PCD file whose body holds fewer points than its
    header declares (a truncated file: open3d would fill the rest with whatever memory held)."""
    try:
        sizes = _declared_vs_body(path, suffix)
    except (OSError, ValueError, IndexError):
        raise ScanError(f"{path}: corrupt {suffix[1:].upper()} file (unreadable header)") \
            from None
    if sizes is not None and sizes[1] < sizes[0]:
        raise ScanError(f"{path}: truncated {suffix[1:].upper()} file (the header declares "
                        f"{sizes[0]} points, the data holds {sizes[1]})")


def is_organized(path: str | os.PathLike) -> bool:
    """True when ``path`` is a PCD file with ``HEIGHT > 1`` (a depth-camera frame)."""
    path = Path(path)
    if path.suffix.lower() != ".pcd" or not path.is_file():
        return False
    try:
        return int(_pcd_header(path).get("HEIGHT", "1")) > 1
    except (OSError, ValueError):
        return False


def pcd_viewpoint(path: str | os.PathLike) -> np.ndarray | None:
    """The ``VIEWPOINT`` header field of a PCD file: ``(7,)`` float64 ``(tx, ty, tz, qw, qx,
    qy, qz)`` (sensor position in metres, orientation quaternion), or None when ``path`` is not
    a readable PCD file or its header has no VIEWPOINT line.

    Raises ScanError when the field is not 7 finite numbers.
    """
    path = Path(path)
    if path.suffix.lower() != ".pcd" or not path.is_file():
        return None
    try:
        text = _pcd_header(path).get("VIEWPOINT")
    except OSError:
        return None
    if text is None:
        return None
    try:
        values = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        values = np.zeros(0)
    if values.shape != (7,) or not np.all(np.isfinite(values)):
        raise ScanError(f"{path}: VIEWPOINT = {text!r}: expected 7 finite numbers "
                        "(tx ty tz qw qx qy qz)")
    return values


def _xyz_data_lines(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for line in f if line.strip() and not line.lstrip().startswith(b"#"))


def read_cloud(path: str | os.PathLike, *, min_points: int = 10) -> np.ndarray:
    """Reads a PLY, PCD or XYZ cloud: ``(N, 3)`` finite points, metres.

    Raises ScanError for a missing, empty, corrupt or unknown-format file, or one with fewer
    than ``min_points`` finite points.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ScanError(f"{path}: unknown point cloud format {suffix or '(no suffix)'!r}; "
                        f"expected one of {', '.join(FORMATS)}")
    if not path.is_file():
        raise ScanError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise ScanError(f"{path}: file is empty")
    if suffix == ".pcd":
        header = _pcd_header(path)
        if "DATA" not in header or "FIELDS" not in header:
            raise ScanError(f"{path}: not a valid PCD file (no FIELDS/DATA header)")
    if suffix in (".ply", ".pcd"):
        _check_body(path, suffix)
    o3d = _o3d()
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        cloud = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(cloud.points, dtype=float)
    if pts.shape[0] == 0:
        kind = suffix[1:].upper()
        raise ScanError(f"{path}: no points could be read (empty or corrupt {kind} file)")
    if suffix.startswith(".xyz"):
        lines = _xyz_data_lines(path)
        if lines != pts.shape[0]:
            raise ScanError(f"{path}: corrupt XYZ file ({lines - pts.shape[0]} of {lines} lines "
                            "are not numbers)")
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.shape[0] < min_points:
        raise ScanError(f"{path}: only {pts.shape[0]} finite points (need {min_points})")
    return pts


def write_cloud(points: ArrayLike, path: str | os.PathLike, *,
                precision: float | None = None) -> None:
    """Writes ``(N, 3)`` points (metres, stored as float32) as PLY (binary), PCD (LZF
    compressed) or XYZ (text); ``precision`` (m) rounds coordinates first (smaller PCD files).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".ply", ".pcd", ".xyz"):
        raise ScanError(f"{path}: cannot write format {suffix!r}; use .ply, .pcd or .xyz")
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if precision:
        pts = np.round(pts / precision) * precision
    o3d = _o3d()
    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts.astype(np.float32)))
    ok = o3d.t.io.write_point_cloud(str(path), cloud, write_ascii=suffix == ".xyz",
                                    compressed=suffix == ".pcd")
    if not ok:
        raise ScanError(f"{path}: could not be written")
