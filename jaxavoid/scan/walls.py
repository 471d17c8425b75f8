"""Walls of a levelled, axis-aligned cloud: vertical planes with (almost) nothing behind them.

Points and normals are ``(N, 3)`` arrays in metres in a frame with the floor at z = 0 and the
walls aligned with x or y. A wall becomes a thin prism behind its visible face.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Wall:
    """One wall face.

    Attributes:
      axis: 0 for a face ``x = position``, 1 for ``y = position``.
      position: face coordinate, metres (mean over the face points).
      outward: +1 or -1, the side of the face outside the room (along ``axis``).
      lo, hi: extent of the face along the other horizontal axis, metres.
      angle: yaw of the face's fitted line from its axis, radians (refines the alignment).
      support: number of face points.
    """

    axis: int
    position: float
    outward: int
    lo: float
    hi: float
    angle: float
    support: int

    def box(self, thickness: float, top: float) -> tuple[np.ndarray, np.ndarray]:
        """``(lo (3,), hi (3,))`` corners of the wall prism, from z = 0 to ``top``."""
        lo, hi = np.zeros(3), np.zeros(3)
        a, b = self.axis, 1 - self.axis
        inner, outer = self.position, self.position + self.outward * thickness
        lo[a], hi[a] = min(inner, outer), max(inner, outer)
        lo[b], hi[b] = self.lo, self.hi
        hi[2] = top
        return lo, hi


def _segments(values, max_gap):
    """``[(lo, hi, mask), ...]`` runs of sorted ``values`` split where gaps exceed ``max_gap``."""
    order = np.argsort(values)
    v = values[order]
    cuts = np.flatnonzero(np.diff(v) > max_gap) + 1
    out = []
    for run in np.split(np.arange(v.size), cuts):
        mask = np.zeros(values.size, bool)
        mask[order[run]] = True
        out.append((float(v[run[0]]), float(v[run[-1]]), mask))
    return out


def _peak_plane(coord, cand, pos, dist, min_support):
    """Refines a histogram peak at ``pos`` to the mean of the candidates within ``dist``."""
    for _ in range(3):
        near = cand & (np.abs(coord - pos) < dist)
        if near.sum() < min_support:
            return None, None
        pos = float(np.mean(coord[near]))
    near = cand & (np.abs(coord - pos) < dist)
    return (pos, np.flatnonzero(near)) if near.sum() >= min_support else (None, None)


def _boundary_side(points, a, pos, run, z_span, dist, behind_frac):
    """+1/-1: the empty side of the plane ``x_a = pos`` over ``run`` and ``z_span``; 0 if
    both sides hold points (an object's face, not a wall)."""
    b = 1 - a
    inside = ((points[:, b] > run[0]) & (points[:, b] < run[1])
              & (points[:, 2] > z_span[0]) & (points[:, 2] < z_span[1]))
    sd = points[inside, a] - pos
    plus, minus = np.sum(sd > 3 * dist), np.sum(sd < -3 * dist)
    if min(plus, minus) > behind_frac * max(plus, minus, 1):
        return 0
    return 1 if plus < minus else -1


def find_walls(points: np.ndarray, normals: np.ndarray, *, dist: float, voxel: float,
               min_length: float = 1.0, min_height: float = 1.2, min_top: float = 2.0,
               max_gap: float = 0.5, behind_frac: float = 0.05,
               max_normal_deg: float = 20.0) -> list[Wall]:
    """Wall faces among ``points`` (floor and ceiling points already removed).

    A wall is a plane ``x = c`` or ``y = c`` whose points (normal within ``max_normal_deg``
    of the axis, within ``dist`` m of the plane) form a run at least ``min_length`` long,
    ``min_height`` tall and reaching ``min_top`` (gaps over ``max_gap`` split runs; a caller
    that knows the ceiling passes ``min_top`` just below it: walls end at the ceiling), with at
    most ``behind_frac`` as many points behind it as in front of it (beyond ``3 dist``, within
    its run and height span, so what shows over a partition or through a door does not count).
    Planes are tried from the fullest histogram bin (``dist`` wide) down.
    """
    walls = []
    min_support = max(int(0.2 * min_length * min_height / voxel**2), 20)
    for a in (0, 1):
        b = 1 - a
        coord = points[:, a]
        free = np.abs(normals[:, a]) > np.cos(np.deg2rad(max_normal_deg))
        if free.sum() < min_support:
            continue
        lo = coord[free].min()
        nbins = max(int(np.ceil((coord[free].max() - lo) / dist)), 1)
        hist, edges = np.histogram(coord[free], bins=nbins, range=(lo, lo + nbins * dist))
        for k in np.argsort(hist)[::-1]:
            if hist[k] < min_support:
                break
            pos, idx = _peak_plane(coord, free, (edges[k] + edges[k + 1]) / 2, dist, min_support)
            if pos is None:
                continue
            for s_lo, s_hi, mask in _segments(points[idx, b], max_gap):
                seg = idx[mask]
                free[seg] = False
                if s_hi - s_lo < min_length or seg.size < min_support:
                    continue
                z_span = np.quantile(points[seg, 2], [0.01, 0.99])
                if z_span[1] - z_span[0] < min_height or z_span[1] < min_top:
                    continue
                outward = _boundary_side(points, a, pos, (s_lo, s_hi), z_span, dist, behind_frac)
                if outward == 0:
                    continue
                slope = np.polyfit(points[seg, b], coord[seg], 1)[0]
                angle = float(np.arctan(slope)) * (1.0 if a == 1 else -1.0)
                walls.append(Wall(a, float(np.mean(coord[seg])), outward, s_lo, s_hi, angle,
                                  int(seg.size)))
    return walls


def refine_angle(walls: list[Wall]) -> float:
    """Support-weighted mean yaw error of the wall faces, radians (rotate by minus this)."""
    if not walls:
        return 0.0
    w = np.array([wl.support for wl in walls], float)
    return float(np.sum(w * [wl.angle for wl in walls]) / np.sum(w))


def merge_parallel(walls: list[Wall], gap: float) -> list[Wall]:
    """Merges faces on the same axis and side closer than ``gap`` m with overlapping runs.

    Range-quantised depth splits one wall into parallel sheets; the merged face lies at their
    support-weighted mean position and spans their union.
    """
    out = []
    for w in sorted(walls, key=lambda w: -w.support):
        for i, v in enumerate(out):
            if (v.axis == w.axis and v.outward == w.outward and abs(v.position - w.position) < gap
                    and w.lo < v.hi and v.lo < w.hi):
                n = v.support + w.support
                out[i] = dataclasses.replace(
                    v, position=(v.position * v.support + w.position * w.support) / n,
                    lo=min(v.lo, w.lo), hi=max(v.hi, w.hi), support=n)
                break
        else:
            out.append(w)
    return out


def join_corners(walls: list[Wall], thickness: float, join: float) -> list[Wall]:
    """Extends each wall's ends to the outer face of a perpendicular wall within ``join`` m."""
    out = []
    for w in walls:
        lo, hi = w.lo, w.hi
        for v in walls:
            reach = thickness + join
            if v.axis == w.axis or not v.lo - reach <= w.position <= v.hi + reach:
                continue
            outer = v.position + v.outward * thickness
            if v.outward < 0 and abs(lo - v.position) < join:
                lo = min(lo, outer)
            if v.outward > 0 and abs(hi - v.position) < join:
                hi = max(hi, outer)
        out.append(dataclasses.replace(w, lo=lo, hi=hi))
    return out


def wall_mask(points: np.ndarray, walls: list[Wall], *, thickness: float,
              margin: float) -> np.ndarray:
    """``(N,)`` bool, True for points on a wall face (within ``margin``) or behind it."""
    mask = np.zeros(points.shape[0], bool)
    for w in walls:
        a, b = w.axis, 1 - w.axis
        along = (points[:, b] >= w.lo - margin) & (points[:, b] <= w.hi + margin)
        beyond = (points[:, a] - w.position) * w.outward > -margin
        mask |= along & beyond
    return mask
