"""Space the scanner never saw, in the room model: closed walls and ``unknown`` prisms.

Given the free / occupied / unknown classification of :mod:`jaxavoid.scan.occupancy`, this
module

- closes the gaps of each wall line (occlusion shadows, and the stretch from the last face
  seen to the room's corner) with wall prisms over the voxels of the wall's slab that no ray
  passed through, so a doorway that rays went through stays open;
- turns every voxel inside the room that is neither observed free nor inside a prism into
  ``kind = "unknown"`` prisms, exactly on the voxel grid.

Everything is in the levelled room frame (z up, floor z = 0), metres. A box is
``(lo (3,), hi (3,))``; walls are :class:`jaxavoid.scan.walls.Wall`.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .cover import cover_boxes
from .occupancy import FREE, OCCUPIED, UNKNOWN, Occupancy
from .walls import Wall


def interior(walls: list[Wall], points: np.ndarray, origins: np.ndarray,
             top: float) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (3,), hi (3,))`` of the room's inside: bounded by the outermost face on each side
    that has walls, else by the extent of the ``(N, 3)`` hit points and the ``(S, 3)`` sensor
    positions (the edge of what the scanner saw); from the floor to ``top``."""
    seen = np.concatenate([points[:, :2], origins[:, :2]])
    lo = np.append(seen.min(axis=0), 0.0)
    hi = np.append(seen.max(axis=0), top)
    for a in (0, 1):
        neg = [w.position for w in walls if w.axis == a and w.outward < 0]
        pos = [w.position for w in walls if w.axis == a and w.outward > 0]
        if neg:
            lo[a] = min(neg)
        if pos:
            hi[a] = max(pos)
    return lo, hi


def _side_gaps(side: list[Wall], start: float, end: float) -> list[tuple[float, float, float]]:
    """``[(from, to, position), ...]``: stretches of a wall line in ``[start, end]`` that no
    face on this side covers, each at the position of the nearest face."""
    runs = sorted(side, key=lambda w: w.lo)
    gaps, at, pos = [], start, runs[0].position
    for w in runs:
        if w.lo > at:
            gaps.append((at, w.lo, max(pos, w.position) if w.outward > 0
                         else min(pos, w.position)))
        at, pos = max(at, w.hi), w.position
    if at < end:
        gaps.append((at, end, pos))
    return gaps


def close_walls(walls: list[Wall], occ: Occupancy, inside: tuple[np.ndarray, np.ndarray], *,
                thickness: float, top: float, min_gap: float,
                min_opening: float) -> list[tuple[tuple[np.ndarray, np.ndarray], str]]:
    """``[(box, kind), ...]`` that close the room's boundary.

    On a side with walls, the gaps (longer than ``min_gap`` m) between its faces and out to
    the corners get ``"wall"`` boxes over the wall's slab (its thickness behind its line,
    ``0 <= z <= top``) except where rays passed through the slab: openings at least
    ``min_opening`` m wide and tall stay open, smaller free specks (rays grazing a shadow's
    edge) are closed. A side without any wall face ends at the edge of what the scanner saw
    (the ``inside`` bound): an ``"unknown"`` slab there closes it.
    """
    lo_in, hi_in = inside
    out = []
    for a in (0, 1):
        b = 1 - a
        for sign in (-1, 1):
            side = [w for w in walls if w.axis == a and w.outward == sign]
            edge = hi_in[a] if sign > 0 else lo_in[a]
            gaps = (_side_gaps(side, lo_in[b] - thickness, hi_in[b] + thickness) if side
                    else [(lo_in[b] - thickness, hi_in[b] + thickness, edge)])
            for g0, g1, pos in gaps:
                if g1 - g0 < min_gap:
                    continue
                lo, hi = np.zeros(3), np.zeros(3)
                lo[a], hi[a] = sorted((pos, pos + sign * thickness))
                lo[b], hi[b] = g0, g1
                hi[2] = top
                if side:
                    out += [(box, "wall") for box in _cover_not_free(occ, lo, hi, a,
                                                                     min_opening)]
                else:
                    out.append(((lo, hi), "unknown"))
    return out


def _index_box(occ: Occupancy, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Voxel index range ``[a, b)`` of the voxels meeting the metric box (at least one)."""
    a, b = occ.voxel_range(lo, hi)
    return a, np.minimum(np.maximum(b, a + 1), np.asarray(occ.state.shape))


def _cover_not_free(occ, lo, hi, across, min_opening):
    """Boxes over the slab ``lo..hi`` (thin along axis ``across``) where it is not open."""
    a, b = _index_box(occ, lo, hi)
    if np.any(b <= a):
        return []
    box = tuple(slice(i, j) for i, j in zip(a, b, strict=True))
    # a cell of the wall's plane is open when a ray crossed the slab there
    open_cells = np.any(occ.state[box] == FREE, axis=across, keepdims=True)
    size = max(int(round(min_opening / occ.voxel)), 1)
    structure = np.ones([1 if k == across else size for k in range(3)], bool)
    open_cells = ndimage.binary_opening(open_cells, structure=structure)
    mask = np.zeros(occ.state.shape, bool)
    flat = list(box)
    flat[across] = slice(a[across], a[across] + 1)
    mask[tuple(flat)] = ~open_cells
    found = cover_boxes(mask, occ.origin, occ.voxel)
    out = []
    for bl, bh in found:  # stretch each piece across the slab's own thickness
        bl, bh = np.maximum(bl, lo), np.minimum(bh, hi)
        bl[across], bh[across] = lo[across], hi[across]
        out.append((bl, bh))
    return out


def in_boxes(occ: Occupancy, boxes: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """``(X, Y, Z)`` bool: voxels wholly inside one of the boxes."""
    mask = np.zeros(occ.state.shape, bool)
    for lo, hi in boxes:
        a, b = occ.voxel_range(lo, hi, whole=True)
        if np.all(b > a):
            mask[tuple(slice(i, j) for i, j in zip(a, b, strict=True))] = True
    return mask


def _region(occ: Occupancy, inside: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    a, b = _index_box(occ, *inside)
    region = np.zeros(occ.state.shape, bool)
    region[tuple(slice(i, j) for i, j in zip(a, b, strict=True))] = True
    return region


def unexplained_boxes(occ: Occupancy, inside: tuple[np.ndarray, np.ndarray],
                      prisms: list[tuple[np.ndarray, np.ndarray]], points: np.ndarray, *,
                      floor_layer: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Boxes over the occupied voxels of ``(K, 3)`` points that no prism, wall, floor or
    ceiling explains (clusters too small to be objects), inside the room and at least
    ``floor_layer`` m above the floor: they were seen, so they are obstacles."""
    state = occ.state
    hit = np.zeros(state.shape, bool)
    if len(points):
        ijk = occ.index(points)
        ijk = ijk[np.all((ijk >= 0) & (ijk < np.asarray(state.shape)), axis=1)]
        hit[tuple(ijk.T)] = True
    z = occ.origin[2] + (np.arange(state.shape[2]) + 0.5) * occ.voxel
    mask = _region(occ, inside) & hit & (state == OCCUPIED) & (z >= floor_layer)[None, None, :]
    return cover_boxes(mask & ~in_boxes(occ, prisms), occ.origin, occ.voxel)


def unknown_boxes(occ: Occupancy, inside: tuple[np.ndarray, np.ndarray],
                  prisms: list[tuple[np.ndarray, np.ndarray]], *,
                  min_pocket: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Boxes over the room's (``inside``) voxels that no ray reached and no prism holds.

    Unknown pockets thinner than ``min_pocket`` m in every direction that lie in observed free
    space (the gaps between far, sparse rays) are taken as free: an object that size would
    have stopped the rays around it. The rest is covered on the voxel grid.
    """
    mask = _region(occ, inside) & (occ.state == UNKNOWN)
    size = max(int(round(min_pocket / occ.voxel)), 1)
    mask = ndimage.binary_opening(mask, structure=np.ones((size,) * 3, bool)) & mask
    return cover_boxes(mask & ~in_boxes(occ, prisms), occ.origin, occ.voxel)
