"""Boxes over voxel masks, and how well a set of prisms covers a set of true boxes.

* :func:`cover_boxes` turns an ``(X, Y, Z)`` bool voxel mask into few axis-aligned boxes whose
  union is exactly the True voxels (e.g. the unknown space of a scan, see
  :mod:`jaxavoid.scan.occupancy`).
* :func:`coverage_report` measures a room model against the truth: the fraction of each true
  box left outside the prisms, and the true free space the prisms cover.

Units are metres; a box is a pair ``(lo (3,), hi (3,))`` of corners with ``lo < hi``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScanError

MAX_CELLS = 20_000_000
"""Cells of the exact (compressed) grid of :func:`coverage_report` before it snaps to ``cell``."""


def _grow(avail: np.ndarray, i: int, j: int, k: int) -> tuple[int, int, int]:
    """End indices ``(i1, j1, k1)`` of the box grown from voxel ``(i, j, k)``: first along x,
    then y, then z, over available voxels only."""
    run = avail[i:, j, k]
    i1 = i + (int(np.argmin(run)) if not run.all() else run.shape[0])
    rows = avail[i:i1, j:, k].all(axis=0)
    j1 = j + (int(np.argmin(rows)) if not rows.all() else rows.shape[0])
    slabs = avail[i:i1, j:j1, k:].all(axis=(0, 1))
    k1 = k + (int(np.argmin(slabs)) if not slabs.all() else slabs.shape[0])
    return i1, j1, k1


def _merge(boxes: list[list[int]]) -> list[list[int]]:
    """Merges boxes ``[i0, j0, k0, i1, j1, k1]`` that share a whole face, until none do."""
    changed = True
    while changed:
        changed = False
        for axis in range(3):
            groups: dict[tuple, list[list[int]]] = {}
            for b in boxes:
                key = tuple(b[a] for a in range(6) if a % 3 != axis)
                groups.setdefault(key, []).append(b)
            merged = []
            for group in groups.values():
                group.sort(key=lambda b: b[axis])
                cur = group[0]
                for b in group[1:]:
                    if b[axis] == cur[axis + 3]:
                        cur = cur.copy()
                        cur[axis + 3] = b[axis + 3]
                        changed = True
                    else:
                        merged.append(cur)
                        cur = b
                merged.append(cur)
            boxes = merged
    return sorted(boxes)


def _check_mask(mask) -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 3:
        raise ScanError(f"mask = array of shape {m.shape}: must be an (X, Y, Z) bool array")
    return m.astype(bool)


def cover_voxels(mask: ArrayLike) -> np.ndarray:
    """``(B, 2, 3)`` int64 voxel index boxes ``[lo, hi)`` whose union is exactly the True voxels
    of the ``(X, Y, Z)`` bool ``mask``; the boxes do not overlap.

    Greedy maximal boxes: from the first uncovered True voxel (in C order), a box grows along
    x, then y, then z over True voxels not yet covered; then boxes sharing a whole face merge.
    A solid block gives one box, an L-shaped prism two. Deterministic.
    """
    avail = _check_mask(mask).copy()
    flat = avail.reshape(-1)
    boxes, pos = [], 0
    while pos < flat.shape[0]:
        pos += int(np.argmax(flat[pos:]))
        if not flat[pos]:
            break
        i, j, k = np.unravel_index(pos, avail.shape)
        i1, j1, k1 = _grow(avail, int(i), int(j), int(k))
        avail[i:i1, j:j1, k:k1] = False
        boxes.append([int(i), int(j), int(k), i1, j1, k1])
    if not boxes:
        return np.zeros((0, 2, 3), np.int64)
    return np.asarray(_merge(boxes), np.int64).reshape(-1, 2, 3)


def cover_boxes(mask: ArrayLike, origin: ArrayLike,
                voxel: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Boxes ``(lo (3,), hi (3,))`` in metres whose union is exactly the True voxels of the
    ``(X, Y, Z)`` bool ``mask`` of a grid with voxel ``(0, 0, 0)`` at ``origin`` (``(3,)``, m)
    and voxel edge ``voxel`` (m). See :func:`cover_voxels`."""
    origin = np.asarray(origin, float)
    if origin.shape != (3,) or not np.all(np.isfinite(origin)):
        raise ScanError(f"origin = {origin.tolist()!r}: must be a finite 3-vector (m)")
    if not np.isfinite(voxel) or voxel <= 0:
        raise ScanError(f"voxel = {voxel!r}: must be finite and > 0 (m)")
    return [(origin + lo * voxel, origin + hi * voxel) for lo, hi in cover_voxels(mask)]


@dataclasses.dataclass(frozen=True)
class CoverageReport:
    """How prisms cover true boxes inside a room.

    Attributes:
      uncovered: ``(T,)`` fraction of each true box's volume that no prism covers.
      true_volume: ``(T,)`` volume of each true box, m^3 (as snapped when not ``exact``).
      free_volume: volume of the room bounds outside every true box, m^3.
      free_covered_volume: part of that free volume inside some prism, m^3.
      free_covered_fraction: ``free_covered_volume / free_volume`` (0 when nothing is free).
      exact: True when computed exactly by box arithmetic, False when the box coordinates
        were snapped to ``cell`` (too many distinct coordinates).
    """

    uncovered: np.ndarray
    true_volume: np.ndarray
    free_volume: float
    free_covered_volume: float
    free_covered_fraction: float
    exact: bool

    @property
    def worst_uncovered(self) -> float:
        """Largest of :attr:`uncovered` (0 without true boxes)."""
        return float(self.uncovered.max()) if self.uncovered.size else 0.0


def _boxes(field: str, boxes, *, flat: bool = False) -> np.ndarray:
    """``(B, 2, 3)`` float array of boxes given as ``(lo, hi)`` pairs, validated (``flat``:
    ``lo == hi`` is allowed)."""
    out = np.zeros((len(boxes), 2, 3))
    for n, box in enumerate(boxes):
        try:
            b = np.asarray([np.asarray(c, float) for c in box])
        except (TypeError, ValueError):
            raise ScanError(f"{field}[{n}] = {box!r}: must be a pair (lo, hi) of 3-vectors "
                            "(m)") from None
        bad = b.shape != (2, 3) or not np.all(np.isfinite(b))
        if bad or np.any(b[1] < b[0]) or (not flat and np.any(b[1] == b[0])):
            raise ScanError(f"{field}[{n}] = {b.tolist()!r}: must be a pair (lo, hi) of finite "
                            f"3-vectors with lo {'<=' if flat else '<'} hi (m)")
        out[n] = b
    return out


def _weighted(mask: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray) -> float:
    """Sum of the cell volumes ``dx[i] dy[j] dz[k]`` where the bool ``mask`` holds."""
    return float(sum(dx[i] * (dy @ (mask[i] @ dz)) for i in range(mask.shape[0])))


def _grid(all_boxes: np.ndarray, cell: float):
    """Per-axis cell boundaries holding every box coordinate, snapped to ``cell`` if needed."""
    coords = [np.unique(all_boxes[:, :, a]) for a in range(3)]
    if np.prod([len(c) - 1.0 for c in coords]) <= MAX_CELLS:
        return all_boxes, coords, True
    snapped = np.round(all_boxes / cell) * cell
    return snapped, [np.unique(snapped[:, :, a]) for a in range(3)], False


def _slices(box: np.ndarray, coords: list[np.ndarray]) -> tuple[slice, ...]:
    return tuple(slice(int(np.searchsorted(c, box[0, a])), int(np.searchsorted(c, box[1, a])))
                 for a, c in enumerate(coords))


def coverage_report(true_boxes: list, prisms: list, lo: ArrayLike, hi: ArrayLike, *,
                    cell: float = 0.05) -> CoverageReport:
    """How the ``prisms`` (a list of ``(lo, hi)``, m) cover the ``true_boxes`` (same form).

    ``lo``, ``hi`` (``(3,)``, m) bound the room whose free volume is the box minus the true
    boxes. The volumes are exact, on the grid of all the boxes' coordinates; when that grid
    would exceed :data:`MAX_CELLS` cells, the coordinates are first snapped to multiples of
    ``cell`` m (then ``exact`` is False and faces move by up to ``cell / 2``).

    Raises ScanError on a box that is not a finite ``(lo, hi)`` pair with ``lo < hi`` (a prism
    may be flat, ``lo <= hi``: it covers nothing).
    """
    true = _boxes("true_boxes", true_boxes)
    held = _boxes("prisms", prisms, flat=True)
    room = np.zeros((2, 3))
    for n, (name, v) in enumerate((("lo", lo), ("hi", hi))):
        room[n] = np.asarray(v, float) if np.shape(v) == (3,) else np.nan
        if not np.all(np.isfinite(room[n])):
            raise ScanError(f"{name} = {v!r}: must be a finite 3-vector (m)")
    if np.any(room[1] <= room[0]):
        raise ScanError(f"hi = {room[1].tolist()!r}: must exceed lo = {room[0].tolist()!r}")
    if not np.isfinite(cell) or cell <= 0:
        raise ScanError(f"cell = {cell!r}: must be finite and > 0 (m)")
    every, coords, exact = _grid(np.concatenate([true, held, room[None]]), cell)
    true, held, room = every[:len(true)], every[len(true):-1], every[-1]
    dx, dy, dz = (np.diff(c) for c in coords)
    shape = (len(dx), len(dy), len(dz))
    covered, inside = np.zeros(shape, bool), np.zeros(shape, bool)
    for box in held:
        covered[_slices(box, coords)] = True
    volumes, uncovered = np.prod(true[:, 1] - true[:, 0], axis=1), np.zeros(len(true))
    for n, box in enumerate(true):
        s = _slices(box, coords)
        inside[s] = True
        if volumes[n] > 0:
            uncovered[n] = _weighted(~covered[s], dx[s[0]], dy[s[1]], dz[s[2]]) / volumes[n]
    s = _slices(room, coords)
    free = ~inside[s]
    free_volume = _weighted(free, dx[s[0]], dy[s[1]], dz[s[2]])
    wrong = _weighted(free & covered[s], dx[s[0]], dy[s[1]], dz[s[2]])
    return CoverageReport(uncovered, volumes, free_volume, wrong,
                          wrong / free_volume if free_volume > 0 else 0.0, exact)
