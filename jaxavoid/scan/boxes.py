"""Objects: DBSCAN clusters of points turned into axis-aligned boxes, split where one box
would enclose much observed-empty space (e.g. an L-shaped counter).

Points are ``(N, 3)`` metres in a levelled, axis-aligned frame (floor z = 0). A box is a pair
``(lo (3,), hi (3,))`` of corners.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike


def cluster(points: ArrayLike, *, eps: float, min_points: int) -> np.ndarray:
    """``(N,)`` DBSCAN labels (open3d), -1 for noise."""
    from .prep import to_o3d

    if points.shape[0] == 0:
        return np.zeros(0, np.int64)
    return np.asarray(to_o3d(points).cluster_dbscan(eps, min_points), dtype=np.int64)


@dataclasses.dataclass(frozen=True)
class FloorMap:
    """Where the floor was observed: a 2D boolean grid of ``cell`` m squares from ``origin``."""

    seen: np.ndarray
    origin: np.ndarray
    cell: float

    @classmethod
    def from_points(cls, floor_points: np.ndarray, cell: float) -> FloorMap:
        """Cells holding at least one floor point (``(F, 3)`` or ``(F, 2)``)."""
        xy = np.asarray(floor_points, float)[:, :2]
        if xy.shape[0] == 0:
            return cls(np.zeros((1, 1), bool), np.zeros(2), cell)
        origin = np.floor(xy.min(axis=0) / cell) * cell
        ij = np.floor((xy - origin) / cell).astype(np.int64)
        seen = np.zeros(ij.max(axis=0) + 1, bool)
        seen[ij[:, 0], ij[:, 1]] = True
        return cls(seen, origin, cell)

    def lookup(self, i0: np.ndarray, j0: np.ndarray, shape: tuple) -> np.ndarray:
        """The ``shape`` block of cells starting at global cell ``(i0, j0)``."""
        out = np.zeros(shape, bool)
        oi, oj = int(round(self.origin[0] / self.cell)), int(round(self.origin[1] / self.cell))
        a0, b0 = i0 - oi, j0 - oj
        ia, ib = max(a0, 0), min(a0 + shape[0], self.seen.shape[0])
        ja, jb = max(b0, 0), min(b0 + shape[1], self.seen.shape[1])
        if ia < ib and ja < jb:
            out[ia - a0:ib - a0, ja - b0:jb - b0] = self.seen[ia:ib, ja:jb]
        return out


def box_iou(a: tuple, b: tuple) -> float:
    """Intersection over union of two boxes ``(lo, hi)``."""
    alo, ahi = map(np.asarray, a)
    blo, bhi = map(np.asarray, b)
    inter = np.prod(np.clip(np.minimum(ahi, bhi) - np.maximum(alo, blo), 0, None))
    union = np.prod(ahi - alo) + np.prod(bhi - blo) - inter
    return float(inter / union) if union > 0 else 0.0


class _Grid:
    """2.5D occupancy of one cluster: per xy cell, whether occupied, its top and bottom."""

    def __init__(self, points, cell, floor_map):
        self.cell = cell
        ij = np.floor(points[:, :2] / cell).astype(np.int64)
        self.i0, self.j0 = ij.min(axis=0)
        ij -= (self.i0, self.j0)
        shape = tuple(ij.max(axis=0) + 1)
        self.ij = ij
        self.top = np.full(shape, -np.inf)
        self.bottom = np.full(shape, np.inf)
        np.maximum.at(self.top, (ij[:, 0], ij[:, 1]), points[:, 2])
        np.minimum.at(self.bottom, (ij[:, 0], ij[:, 1]), points[:, 2])
        self.occ = np.isfinite(self.top)
        seen = floor_map.lookup(self.i0, self.j0, shape) if floor_map else np.zeros(shape, bool)
        self.empty = seen & ~self.occ

    def tight(self, r):
        """Rectangle ``r = (i0, i1, j0, j1)`` shrunk to its occupied cells (or None)."""
        occ = self.occ[r[0]:r[1], r[2]:r[3]]
        if not occ.any():
            return None
        ii, jj = np.flatnonzero(occ.any(axis=1)), np.flatnonzero(occ.any(axis=0))
        return (r[0] + ii[0], r[0] + ii[-1] + 1, r[2] + jj[0], r[2] + jj[-1] + 1)

    def volumes(self, r, floor_snap):
        """``(filled, empty)`` volumes (m^3) of the box over rectangle ``r``."""
        occ = self.occ[r[0]:r[1], r[2]:r[3]]
        top = self.top[r[0]:r[1], r[2]:r[3]][occ]
        zt = top.max()
        zb = self.bottom[r[0]:r[1], r[2]:r[3]][occ].min()
        zb = 0.0 if zb < floor_snap else zb
        area = self.cell**2
        filled = np.sum(top - zb) * area
        empty = np.sum(zt - top) * area
        empty += np.sum(self.empty[r[0]:r[1], r[2]:r[3]]) * (zt - zb) * area
        return max(filled, 1e-12), empty

    def fill(self, r, floor_snap):
        f, e = self.volumes(r, floor_snap)
        return f / (f + e)


def _split(grid, r, min_fill, floor_snap, min_cells, depth):
    fill = grid.fill(r, floor_snap)
    if fill >= min_fill or depth <= 0:
        return [r]
    best = None
    for axis in (0, 1):
        lo, hi = (r[0], r[1]) if axis == 0 else (r[2], r[3])
        for k in range(lo + min_cells, hi - min_cells + 1):
            left = (r[0], k, r[2], r[3]) if axis == 0 else (r[0], r[1], r[2], k)
            right = (k, r[1], r[2], r[3]) if axis == 0 else (r[0], r[1], k, r[3])
            parts = [grid.tight(left), grid.tight(right)]
            if any(p is None for p in parts):
                continue
            vols = [grid.volumes(p, floor_snap) for p in parts]
            f = sum(v[0] for v in vols)
            score = f / (f + sum(v[1] for v in vols))
            if best is None or score > best[0]:
                best = (score, parts)
    if best is None or best[0] < fill + 0.05:
        return [r]
    return [q for p in best[1] for q in _split(grid, p, min_fill, floor_snap, min_cells, depth - 1)]


def cluster_boxes(points: np.ndarray, *, cell: float = 0.1, floor_map: FloorMap | None = None,
                  min_fill: float = 0.65, floor_snap: float = 0.15, ceiling: float | None = None,
                  ceiling_snap: float = 0.15, min_cells: int = 2,
                  max_depth: int = 4) -> list[tuple[np.ndarray, np.ndarray]]:
    """Boxes ``[(lo (3,), hi (3,)), ...]`` covering one cluster's ``(N, 3)`` points.

    The cluster is rasterised on ``cell``-m columns (occupied where points fall; known empty
    where ``floor_map`` saw the floor). A box is split recursively along x or y at the cut
    that maximises the filled-volume ratio while that ratio is below ``min_fill``. Box
    bottoms within ``floor_snap`` of the floor drop to z = 0; tops within ``ceiling_snap``
    of the ``ceiling`` rise to it.
    """
    grid = _Grid(points, cell, floor_map)
    full = (0, grid.occ.shape[0], 0, grid.occ.shape[1])
    rects = _split(grid, full, min_fill, floor_snap, min_cells, max_depth)
    boxes = []
    for r in rects:
        inside = ((grid.ij[:, 0] >= r[0]) & (grid.ij[:, 0] < r[1])
                  & (grid.ij[:, 1] >= r[2]) & (grid.ij[:, 1] < r[3]))
        boxes.append(snap_box(points[inside], floor_snap=floor_snap, ceiling=ceiling,
                              ceiling_snap=ceiling_snap))
    return boxes


def snap_box(points: np.ndarray, *, floor_snap: float, ceiling: float | None,
             ceiling_snap: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (3,), hi (3,))`` around ``(N, 3)`` points; a bottom within ``floor_snap`` m of the
    floor drops to z = 0 and a top within ``ceiling_snap`` of the ``ceiling`` rises to it.
    Anything else keeps its true extent: a beam hanging from the ceiling is a box from its
    bottom up, not a column from the floor."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    if lo[2] < floor_snap:
        lo[2] = 0.0
    if ceiling is not None and hi[2] > ceiling - ceiling_snap:
        hi[2] = ceiling
    return lo, hi
