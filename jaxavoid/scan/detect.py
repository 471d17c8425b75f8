"""Obstacle detection: points the room model does not explain, clustered into detections.

Points are ``(N, 3)`` arrays in the room frame (metres, floor z = 0, z up), e.g.
``ScanResult.points`` or a sensor frame mapped with ``ScanResult.to_room``. A point is
explained when it lies within ``margin`` of a prism, within ``floor_margin`` of the floor
(z = 0), or within ``margin`` of the room's top (``h_max + clearance``, the ceiling a scan was
fitted to) or above it. The rest is clustered with DBSCAN (open3d); a cluster with several
separate tops (people walking shoulder to shoulder) is split between them. Each cluster is one
:class:`Detection`, which is what track fitting takes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike

from ..errors import PerceptionError
from ..world.scenario import RoomSpec


@dataclasses.dataclass(frozen=True)
class Detection:
    """One unexplained cluster.

    Attributes:
      center: ``(3,)`` centre of its axis-aligned bounding box, metres.
      size: ``(3,)`` full side lengths of that box, metres.
      n_points: number of points in the cluster.
    """

    center: tuple
    size: tuple
    n_points: int

    @property
    def half(self) -> tuple:
        """``(3,)`` half side lengths, metres."""
        return tuple(s / 2 for s in self.size)

    @property
    def height(self) -> float:
        """Vertical size, metres."""
        return self.size[2]


def _points(points):
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise PerceptionError("points", p.shape, "must be an (N, 3) array")
    return p[np.isfinite(p).all(axis=1)]


def unexplained(points: ArrayLike, room: RoomSpec, *, margin: float = 0.1,
                floor_margin: float = 0.1, top: float | None = None) -> np.ndarray:
    """``(N,)`` bool, True for points farther than ``margin`` from every prism, higher than
    ``floor_margin`` and below ``top - margin`` (``top`` defaults to ``h_max + clearance``).
    """
    p = _points(points)
    top = room.h_max + room.clearance if top is None else top
    keep = (p[:, 2] > floor_margin) & (p[:, 2] < top - margin)
    for prism in room.prisms:
        c, h = np.asarray(prism.center), np.asarray(prism.half) + margin
        keep &= ~np.all(np.abs(p - c) <= h, axis=1)
    return keep


def split_tops(points: np.ndarray, *, eps: float, top_frac: float = 0.85,
               min_frac: float = 0.03) -> np.ndarray:
    """``(N,)`` sub-cluster labels of one cluster: one per separate top.

    The points above ``top_frac`` of the cluster's height are DBSCAN-clustered (``eps`` m);
    tops with at least ``min_frac`` of the points each claim the points nearest to them in x, y.
    """
    from .boxes import cluster

    z_top = points[:, 2].max()
    upper = np.flatnonzero(points[:, 2] >= top_frac * z_top)
    lab = cluster(points[upper], eps=eps, min_points=5)
    tops = [upper[lab == k] for k in range(lab.max() + 1 if lab.size else 0)]
    tops = [t for t in tops if t.size >= max(5, min_frac * points.shape[0])]
    if len(tops) < 2:
        return np.zeros(points.shape[0], np.int64)
    dist = np.stack([np.min(np.linalg.norm(points[:, None, :2] - points[None, t, :2], axis=2),
                            axis=1) for t in tops])
    return np.argmin(dist, axis=0)


def detect_obstacles(points: ArrayLike, room: RoomSpec, *, margin: float = 0.1,
                     floor_margin: float = 0.1, eps: float = 0.1, min_points: int = 30,
                     top: float | None = None, floor_snap: float = 0.0,
                     split: bool = True) -> list[Detection]:
    """Clusters of unexplained points (see :func:`unexplained`), largest first.

    ``eps`` is the DBSCAN radius (m) and ``min_points`` the smallest cluster kept; ``split``
    divides clusters with several tops (:func:`split_tops`). A cluster whose lowest point is
    within ``floor_snap`` of the floor is taken to stand on it (its box extends to z = 0).
    """
    from .boxes import cluster

    p = _points(points)
    for field, value, ok, reason in (
            ("margin", margin, margin >= 0, "must be >= 0 (metres)"),
            ("floor_margin", floor_margin, floor_margin >= 0, "must be >= 0 (metres)"),
            ("eps", eps, eps > 0, "must be > 0 (metres)"),
            ("min_points", min_points, min_points >= 1, "must be >= 1")):
        if not ok:
            raise PerceptionError(field, value, reason)
    q = p[unexplained(p, room, margin=margin, floor_margin=floor_margin, top=top)]
    labels = cluster(q, eps=eps, min_points=min(min_points, 10))
    parts = []
    for k in range(labels.max() + 1 if labels.size else 0):
        c = q[labels == k]
        if c.shape[0] < min_points:
            continue
        sub = split_tops(c, eps=eps) if split else np.zeros(c.shape[0], np.int64)
        parts += [c[sub == j] for j in range(sub.max() + 1)]
    out = []
    for c in parts:
        if c.shape[0] < min_points:
            continue
        lo, hi = c.min(axis=0), c.max(axis=0)
        if lo[2] < floor_snap:
            lo[2] = 0.0
        out.append(Detection(tuple(float(v) for v in (lo + hi) / 2),
                             tuple(float(v) for v in hi - lo), int(c.shape[0])))
    return sorted(out, key=lambda d: -d.n_points)
