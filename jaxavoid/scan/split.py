"""Non-convex objects as several boxes: a k-d split of one cluster on observed free space.

A box around an arching pipe or an L-shaped counter encloses space that sensor rays passed
through. This module cuts such a box in two, again and again, along the plane (x, y or z, on
the voxel grid) that leaves the least observed-free volume inside the two halves, each half
shrunk to the points it holds. The union of the boxes always covers every point of the
cluster, because every point lies in exactly one half.

The *fill* of a box is the fraction of its volume that no ray showed empty: occupied or
unknown voxels count as filled, free voxels as empty. Points are ``(N, 3)`` metres in the
levelled room frame; a box is ``(lo (3,), hi (3,))``.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class FreeGrid:
    """Observed-free voxels: ``free (X, Y, Z)`` bool from corner ``origin (3,)``, cube ``voxel``
    metres. Its summed-volume table makes the free count of any voxel box O(1)."""

    free: np.ndarray
    origin: np.ndarray
    voxel: float

    def __post_init__(self):
        table = np.zeros(tuple(s + 1 for s in self.free.shape), np.int64)
        table[1:, 1:, 1:] = self.free.astype(np.int64).cumsum(0).cumsum(1).cumsum(2)
        object.__setattr__(self, "_table", table)

    def index(self, points: np.ndarray) -> np.ndarray:
        """``(N, 3)`` voxel indices of ``(N, 3)`` points, clipped to the grid."""
        ijk = np.floor((np.asarray(points, float) - self.origin) / self.voxel).astype(np.int64)
        return np.clip(ijk, 0, np.asarray(self.free.shape) - 1)

    def free_count(self, lo: np.ndarray, hi: np.ndarray) -> int:
        """Free voxels in the index box ``[lo, hi)`` (``(3,)`` int each)."""
        t, (a, b, c), (d, e, f) = self._table, lo, hi
        return int(t[d, e, f] - t[a, e, f] - t[d, b, f] - t[d, e, c]
                   + t[a, b, f] + t[a, e, c] + t[d, b, c] - t[a, b, c])

    def fill(self, lo: np.ndarray, hi: np.ndarray) -> float:
        """Fraction of the metric box ``(lo, hi)`` not observed free (voxels whose centre is
        inside; a box thinner than a voxel takes the voxel it lies in)."""
        a = np.ceil((np.asarray(lo, float) - self.origin) / self.voxel - 0.5).astype(np.int64)
        b = np.floor((np.asarray(hi, float) - self.origin) / self.voxel - 0.5).astype(np.int64)
        b = np.maximum(b + 1, a + 1)
        shape = np.asarray(self.free.shape)
        a, b = np.clip(a, 0, shape - 1), np.clip(b, 1, shape)
        total = int(np.prod(b - a))
        return 1.0 - self.free_count(a, b) / max(total, 1)


def _tight(ijk):
    return ijk.min(axis=0), ijk.max(axis=0) + 1


def _best_cut(grid, ijk, min_voxels):
    """``(free voxels left, mask of the lower half)`` of the cut that leaves the fewest
    observed-free voxels inside the two halves' boxes, or None. The absolute count, not the
    fill ratio, is what matters: a cut that shaves a thin, full slab off a box raises its
    ratio without removing any free space."""
    best = None
    for axis in range(3):
        order = np.argsort(ijk[:, axis], kind="stable")
        s = ijk[order]
        lo_min = np.minimum.accumulate(s, axis=0)
        lo_max = np.maximum.accumulate(s, axis=0)
        hi_min = np.minimum.accumulate(s[::-1], axis=0)[::-1]
        hi_max = np.maximum.accumulate(s[::-1], axis=0)[::-1]
        # cut after position k of the sorted order, only between distinct voxel planes
        ks = np.flatnonzero(np.diff(s[:, axis]) > 0)
        for k in ks:
            left = (lo_min[k], lo_max[k] + 1)
            right = (hi_min[k + 1], hi_max[k + 1] + 1)
            if min(left[1][axis] - left[0][axis], right[1][axis] - right[0][axis]) < min_voxels:
                continue
            free = grid.free_count(*left) + grid.free_count(*right)
            if best is None or free < best[0]:
                mask = np.zeros(len(ijk), bool)
                mask[order[:k + 1]] = True
                best = (free, mask)
    return best


def _split(grid, ijk, min_fill, min_voxels, depth):
    lo, hi = _tight(ijk)
    fill = 1.0 - grid.free_count(lo, hi) / int(np.prod(hi - lo))
    if fill >= min_fill or depth <= 0 or len(ijk) < 2:
        return [np.arange(len(ijk))]
    best = _best_cut(grid, ijk, min_voxels)
    if best is None or best[0] > grid.free_count(lo, hi):
        return [np.arange(len(ijk))]
    out = []
    for part in (np.flatnonzero(best[1]), np.flatnonzero(~best[1])):
        out += [part[q] for q in _split(grid, ijk[part], min_fill, min_voxels, depth - 1)]
    return out


def _merge(grid, ijk, groups, min_fill):
    """Merges pairs of groups while the box around a pair has a fill of at least
    ``min_fill`` (best pair first): cuts taken on ties leave needless pieces."""
    groups = list(groups)
    while len(groups) > 1:
        boxes = [_tight(ijk[g]) for g in groups]
        best = None
        for i in range(len(groups)):
            for j in range(i + 1, len(groups)):
                lo = np.minimum(boxes[i][0], boxes[j][0])
                hi = np.maximum(boxes[i][1], boxes[j][1])
                fill = 1.0 - grid.free_count(lo, hi) / int(np.prod(hi - lo))
                if fill >= min_fill and (best is None or fill > best[0]):
                    best = (fill, i, j)
        if best is None:
            break
        _, i, j = best
        groups[i] = np.concatenate([groups[i], groups[j]])
        del groups[j]
    return groups


def split_cluster(points: np.ndarray, grid: FreeGrid, *, min_fill: float = 0.65,
                  min_voxels: int = 2, max_depth: int = 6) -> list[np.ndarray]:
    """Groups of the cluster's ``(N, 3)`` points, one box each: index arrays into ``points``.

    A group's box (its points' extent) is cut while its fill is below ``min_fill``, down to
    ``max_depth`` levels, at the cut that leaves the fewest observed-free voxels in the two
    halves. A cut that removes no free space is taken too, because an arch needs two cuts
    before any goes (the first separates a leg or the top bar). No half is
    thinner than ``min_voxels`` voxels along the cut. Groups whose joint box is filled at
    least ``min_fill`` are merged again afterwards. Every point is in exactly one group.
    """
    points = np.asarray(points, float)
    if points.shape[0] == 0:
        return []
    ijk = grid.index(points)
    return _merge(grid, ijk, _split(grid, ijk, min_fill, min_voxels, max_depth), min_fill)
