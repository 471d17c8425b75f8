"""Free, occupied and unknown space of a scanned room, from the sensor rays.

A scanner sees surfaces only. A voxel is FREE where a ray passed through it on its way from the
sensor to its hit point, OCCUPIED where a point was hit, and UNKNOWN otherwise: space nobody
looked into is never called free.

Everything is in the levelled room frame (z up), in metres. The grid is a box of cubic voxels
of edge ``voxel`` whose voxel ``(0, 0, 0)`` has its low corner at ``origin``; voxel
``(i, j, k)`` spans ``origin + voxel * [(i, j, k), (i + 1, j + 1, k + 1))``.

Ray casting is an exact voxel traversal (Amanatides & Woo), vectorised with numpy: rather than
stepping each ray voxel by voxel, every crossing of a voxel plane along each axis is generated
at once (``np.repeat`` over the rays), and the voxel entered at a crossing is read off the
crossing point. It is exact (to float32 rounding: a voxel a ray passes within micrometres of
may count as crossed), so no voxel a ray passes through is missed (sampling can skip the corner
of a voxel) and no voxel beside the ray is marked (coarse sampling can mark one), at the cost of
one small array row per voxel boundary crossed: about 1 s for 300 k rays of 8 m at 0.1 m on two
CPU cores. The free part of a ray stops ``hit_margin`` metres short of its hit, so a ray that
hits a wall never frees the voxels behind the hit, not even with range noise of a few
millimetres.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScanError
from .cover import cover_boxes, cover_voxels

__all__ = ["FREE", "OCCUPIED", "UNKNOWN", "Occupancy", "classify", "cover_boxes", "cover_voxels",
           "grid_shape", "grow_box", "thin_rays"]

UNKNOWN, FREE, OCCUPIED = 0, 1, 2
"""Voxel states of :attr:`Occupancy.state`."""

MAX_VOXELS = 400_000_000
"""Largest grid :func:`classify` builds (one byte per voxel)."""

CROSSINGS_PER_CHUNK = 1 << 22
"""Voxel-boundary crossings traversed per chunk of rays (bounds the memory to ~200 MB)."""


@dataclasses.dataclass(frozen=True)
class Occupancy:
    """A voxel grid of UNKNOWN / FREE / OCCUPIED space.

    Attributes:
      state: ``(X, Y, Z)`` uint8 array of UNKNOWN (0), FREE (1) or OCCUPIED (2).
      origin: ``(3,)`` low corner of voxel ``(0, 0, 0)``, metres.
      voxel: voxel edge, metres.
    """

    state: np.ndarray
    origin: np.ndarray
    voxel: float

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(X, Y, Z)`` voxel counts."""
        return tuple(int(n) for n in self.state.shape)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo (3,), hi (3,))`` corners of the grid, metres."""
        lo = np.asarray(self.origin, float)
        return lo, lo + self.voxel * np.asarray(self.state.shape, float)

    def index(self, points: ArrayLike) -> np.ndarray:
        """``(N, 3)`` int64 voxel indices of ``(N, 3)`` points (metres); may lie off the grid."""
        p = np.asarray(points, float).reshape(-1, 3)
        return np.floor((p - self.origin) / self.voxel).astype(np.int64)

    def voxel_range(self, lo: ArrayLike, hi: ArrayLike, *,
                    whole: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Index range ``[a, b)`` (``(3,)`` int64 each, clipped to the grid) of the voxels the
        box ``lo..hi`` (metres) meets, or with ``whole`` of those wholly inside it."""
        shape = np.asarray(self.state.shape)
        u0 = (np.asarray(lo, float) - self.origin) / self.voxel
        u1 = (np.asarray(hi, float) - self.origin) / self.voxel
        if whole:
            a, b = np.ceil(u0 - 1e-9), np.floor(u1 + 1e-9)
        else:
            a, b = np.floor(u0 + 1e-9), np.ceil(u1 - 1e-9)
        return (np.clip(a.astype(np.int64), 0, shape), np.clip(b.astype(np.int64), 0, shape))

    def lookup(self, points: ArrayLike) -> np.ndarray:
        """``(N,)`` uint8 state at ``(N, 3)`` points (metres); UNKNOWN off the grid."""
        idx = self.index(points)
        inside = np.all((idx >= 0) & (idx < np.asarray(self.state.shape)), axis=1)
        out = np.full(idx.shape[0], UNKNOWN, np.uint8)
        out[inside] = self.state[tuple(idx[inside].T)]
        return out

    def centers(self, mask: ArrayLike) -> np.ndarray:
        """``(K, 3)`` centres (metres) of the voxels where the ``(X, Y, Z)`` bool mask holds."""
        idx = np.argwhere(np.asarray(mask, bool))
        return self.origin + (idx + 0.5) * self.voxel

    def count(self, state: int) -> int:
        """Number of voxels in ``state``."""
        return int(np.count_nonzero(self.state == state))

    def volume(self, state: int) -> float:
        """Volume of the voxels in ``state``, m^3."""
        return self.count(state) * self.voxel**3


def _fail(field: str, value, reason: str):
    raise ScanError(f"{field} = {value!r}: {reason}")


def _summary(a: np.ndarray):
    return a.tolist() if a.size <= 6 else f"array of shape {a.shape}"


def _vector3(field: str, value) -> np.ndarray:
    try:
        v = np.asarray(value, float)
    except (TypeError, ValueError):
        _fail(field, value, "must be a 3-vector of numbers (m)")
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        _fail(field, _summary(v), "must be a finite 3-vector (m)")
    return v


def _points(field: str, value, n: int | None = None) -> np.ndarray:
    try:
        p = np.asarray(value, float)
    except (TypeError, ValueError):
        _fail(field, value, "must be an (N, 3) array of numbers (m)")
    if p.ndim != 2 or p.shape[1] != 3 or (n is not None and p.shape[0] != n):
        want = "(N, 3)" if n is None else f"(3,) or ({n}, 3)"
        _fail(field, f"array of shape {p.shape}", f"must have shape {want}")
    if not np.all(np.isfinite(p)):
        bad = int(np.argmax(~np.isfinite(p).all(axis=1)))
        _fail(f"{field}[{bad}]", p[bad].tolist(), "must be finite (m)")
    return p


def _positive(field: str, value, *, zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        _fail(field, value, "must be a number")
    if not np.isfinite(v) or v < 0 or (v == 0 and not zero):
        _fail(field, value, "must be finite and " + (">= 0" if zero else "> 0"))
    return v


def grid_shape(lo: ArrayLike, hi: ArrayLike, voxel: float) -> tuple[int, int, int]:
    """``(X, Y, Z)`` voxel counts of a grid from ``lo`` covering ``hi`` (metres, ``(3,)``)."""
    lo, hi = _vector3("lo", lo), _vector3("hi", hi)
    voxel = _positive("voxel", voxel)
    if np.any(hi <= lo):
        _fail("hi", hi.tolist(), f"must exceed lo = {lo.tolist()} on every axis")
    shape = np.maximum(np.ceil((hi - lo) / voxel - 1e-9), 1).astype(np.int64)
    if np.prod(shape.astype(float)) > MAX_VOXELS:
        _fail("voxel", voxel, f"gives {shape.tolist()} voxels, over {MAX_VOXELS} in all")
    return tuple(int(n) for n in shape)


def _clip(start, delta, shape):
    """Parameters ``(t0, t1)`` of the part of ``start + t delta``, t in [0, 1], in the grid."""
    t0 = np.zeros(start.shape[0])
    t1 = np.ones(start.shape[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        for a in range(3):
            d = delta[:, a]
            ta = (0.0 - start[:, a]) / d
            tb = (shape[a] - start[:, a]) / d
            lo_t, hi_t = np.minimum(ta, tb), np.maximum(ta, tb)
            flat = d == 0
            inside = (start[:, a] >= 0) & (start[:, a] <= shape[a])
            lo_t[flat] = np.where(inside[flat], -np.inf, np.inf)
            hi_t[flat] = np.where(inside[flat], np.inf, -np.inf)
            t0 = np.maximum(t0, lo_t)
            t1 = np.minimum(t1, hi_t)
    return t0, t1


def _segments(points, origins, grid_origin, voxel, shape, margin):
    """Free segments in voxel units: ``(a (R, 3), b (R, 3), ia (R, 3), ib (R, 3))``."""
    delta = (points - origins) / voxel
    length = np.linalg.norm(delta, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_free = np.where(length > 0, 1.0 - (margin / voxel) / length, 0.0)
    start = (origins - grid_origin) / voxel
    t0, t1 = _clip(start, delta, shape)
    t1 = np.minimum(t1, t_free)
    keep = t1 > t0
    start, delta, t0, t1 = start[keep], delta[keep], t0[keep], t1[keep]
    a = start + t0[:, None] * delta
    b = start + t1[:, None] * delta
    top = np.asarray(shape) - 1
    ia = np.clip(np.floor(a), 0, top).astype(np.int64)
    ib = np.clip(np.floor(b), 0, top).astype(np.int64)
    return a, b, ia, ib


def _crossings(a, b, ia, ib, axis, strides, top):
    """Flat indices of the voxels entered across the planes normal to ``axis``.

    Crossing ``j`` (from 0) of a ray is at ``t = t_first + j dt`` along ``a -> b``; the other
    coordinates there are ``c0 + j c1``, so each crossing costs a few gathers of per-ray values.
    """
    step = np.sign(ib[:, axis] - ia[:, axis])
    n = np.abs(ib[:, axis] - ia[:, axis])
    total = int(n.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    ray = np.repeat(np.arange(n.shape[0], dtype=np.int32), n)
    j = np.arange(total, dtype=np.int32) - np.repeat((np.cumsum(n) - n).astype(np.int32), n)
    jf = j.astype(np.float32)
    span = b[:, axis] - a[:, axis]
    with np.errstate(divide="ignore", invalid="ignore"):
        first_plane = ia[:, axis] + (step > 0)
        t_first = np.where(n > 0, (first_plane - a[:, axis]) / span, 0.0)
        dt = np.where(n > 0, step / span, 0.0)
    flat = ((ia[:, axis] + step) * strides[axis]).astype(np.int32)
    flat = flat[ray] + j * (step * strides[axis]).astype(np.int32)[ray]
    for other in range(3):
        if other == axis:
            continue
        d = b[:, other] - a[:, other]
        c0 = (a[:, other] + t_first * d).astype(np.float32)[ray]
        c1 = (dt * d).astype(np.float32)[ray]
        c1 *= jf
        c1 += c0
        x = np.floor(c1, out=c1).astype(np.int32)
        flat += np.clip(x, 0, top[other], out=x) * np.int32(strides[other])
    return flat


def _traverse(free, a, b, ia, ib, strides, shape):
    """Marks in the flat bool ``free`` every voxel the segments ``a -> b`` pass through."""
    top = np.asarray(shape) - 1
    free[ia @ strides] = True
    for axis in range(3):
        free[_crossings(a, b, ia, ib, axis, strides, top)] = True


def _cast(free, points, origins, grid_origin, voxel, shape, margin):
    a, b, ia, ib = _segments(points, origins, grid_origin, voxel, shape, margin)
    strides = np.array([shape[1] * shape[2], shape[2], 1], np.int64)
    load = np.cumsum(np.abs(ib - ia).sum(axis=1))
    cuts = np.searchsorted(load, np.arange(CROSSINGS_PER_CHUNK, load[-1] if load.size else 0,
                                           CROSSINGS_PER_CHUNK))
    for s, e in zip(np.r_[0, cuts], np.r_[cuts, a.shape[0]], strict=True):
        if e > s:
            _traverse(free, a[s:e], b[s:e], ia[s:e], ib[s:e], strides, shape)


def _rays(points, origins, max_rays, seed):
    origins = np.asarray(origins, float)
    if origins.ndim == 1:
        origins = _vector3("origins", origins)[None]
        origins = np.broadcast_to(origins, points.shape)
    else:
        origins = _points("origins", origins, points.shape[0])
    if max_rays is not None:
        if not isinstance(max_rays, int | np.integer) or isinstance(max_rays, bool) or max_rays < 1:
            _fail("max_rays", max_rays, "must be a positive integer or None")
        if points.shape[0] > max_rays:
            pick = np.sort(np.random.default_rng(seed).choice(points.shape[0], int(max_rays),
                                                              replace=False))
            return points[pick], origins[pick]
    return points, origins


def thin_rays(points: ArrayLike, station: ArrayLike, origin: ArrayLike,
              voxel: float) -> np.ndarray:
    """``(K,)`` sorted int64 indices of the first of the ``(N, 3)`` points (metres) in each
    (station, voxel) pair: one ray per voxel hit and station, which frees nearly the same
    space as all the rays of a dense scan at a fraction of the cost.

    ``station`` is ``(N,)`` int, the station (or sensor pose) of each point; voxels are cubes
    of edge ``voxel`` metres on the lattice through ``origin`` (``(3,)``, metres). One 1-D
    ``np.unique`` over packed keys (0.15 s for 1.2 M points; ``np.unique(axis=0)`` takes 3 s).
    """
    pts = _points("points", points)
    sid = np.asarray(station)
    if sid.shape != (pts.shape[0],) or not np.issubdtype(sid.dtype, np.integer):
        _fail("station", f"array of shape {sid.shape} and dtype {sid.dtype}",
              f"must be an ({pts.shape[0]},) int array")
    idx = np.floor((pts - _vector3("origin", origin)) / _positive("voxel", voxel))
    if pts.shape[0] == 0:
        return np.zeros(0, np.int64)
    idx = (idx - idx.min(axis=0)).astype(np.int64)
    dims = idx.max(axis=0) + 1
    key = ((sid.astype(np.int64) - sid.min()) * dims[0] + idx[:, 0]) * dims[1] + idx[:, 1]
    _, first = np.unique(key * dims[2] + idx[:, 2], return_index=True)
    return np.sort(first)


def classify(points: ArrayLike, origins: ArrayLike, lo: ArrayLike, hi: ArrayLike, voxel: float,
             *, hit_margin: float | None = None, max_rays: int | None = None,
             seed: int = 0) -> Occupancy:
    """Voxel grid of the box ``lo``..``hi`` classified from sensor rays.

    Args:
      points: ``(N, 3)`` hit points, metres.
      origins: ``(N, 3)`` sensor position of each ray, or ``(3,)`` for one station, metres.
        A ray whose origin is off the grid is clipped to it.
      lo, hi: ``(3,)`` corners of the grid's extent, metres; the grid starts at ``lo`` and
        has ``ceil((hi - lo) / voxel)`` voxels per axis.
      voxel: voxel edge, metres.
      hit_margin: the last ``hit_margin`` metres of each ray before its hit are not marked
        free (default: one voxel), so range noise does not free the space behind a surface.
      max_rays: cast at most this many rays, a random subset drawn with ``seed`` (every point
        still marks its voxel OCCUPIED).
      seed: seed of that subset.

    Returns:
      The :class:`Occupancy`: voxels holding a point are OCCUPIED, other voxels that a ray
      crossed are FREE, the rest UNKNOWN. The same input gives the same output.

    Raises:
      ScanError: naming the field, on a wrong shape, a non-finite value, ``voxel <= 0``,
        ``hit_margin < 0``, ``lo >= hi`` on some axis or a grid over :data:`MAX_VOXELS`.
    """
    pts = _points("points", points)
    shape = grid_shape(lo, hi, voxel)
    grid_origin, voxel = np.asarray(lo, float), float(voxel)
    margin = voxel if hit_margin is None else _positive("hit_margin", hit_margin, zero=True)
    ray_pts, ray_origins = _rays(pts, origins, max_rays, seed)
    free = np.zeros(int(np.prod(shape)), bool)
    _cast(free, ray_pts, ray_origins, grid_origin, voxel, shape, margin)
    state = free.astype(np.uint8).reshape(shape)
    idx = np.floor((pts - grid_origin) / voxel).astype(np.int64)
    hit = idx[np.all((idx >= 0) & (idx < np.asarray(shape)), axis=1)]
    state[tuple(hit.T)] = OCCUPIED
    return Occupancy(state, grid_origin, voxel)


def _box_index(occ, lo, hi):
    """Voxel index ranges ``[i0, i1)`` of a box (metres) on the grid: ``outer`` the voxels it
    overlaps, ``inner`` those wholly inside it (or, on an axis where there is none, the voxel
    holding its middle)."""
    shape = np.asarray(occ.state.shape)
    n0, n1 = occ.voxel_range(lo, hi, whole=True)
    u0, u1 = (lo - occ.origin) / occ.voxel, (hi - occ.origin) / occ.voxel
    mid = np.floor((u0 + u1) / 2).astype(np.int64)
    thin = n1 <= n0
    n0, n1 = np.where(thin, mid, n0), np.where(thin, mid + 1, n1)
    return occ.voxel_range(lo, hi), (np.clip(n0, 0, shape), np.clip(n1, 0, shape))


def _slab(state, i0, i1, axis, layer):
    """The one-voxel layer ``layer`` along ``axis`` of the index box ``[i0, i1)``."""
    sl = [slice(int(i0[a]), int(i1[a])) for a in range(3)]
    sl[axis] = slice(layer, layer + 1)
    return state[tuple(sl)]


def grow_box(occ: Occupancy, lo: ArrayLike, hi: ArrayLike, *,
             max_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """An object's box ``lo``..``hi`` (``(3,)`` metres) grown across the unseen space behind it.

    Along each face direction in turn (-x, +x, -y, +y, -z, +z), the box grows by whole voxel
    slabs while the next slab beyond its face holds no FREE voxel, by at most ``max_depth``
    metres and never beyond the grid. A slab spans the face over the voxels wholly inside the
    box as grown so far (a voxel cut by the box's edge also holds space beside the box, which
    rays may have seen free; a box thinner than a voxel uses the voxel at its middle). A grown
    face lies on a voxel plane; a face that did not grow stays where it was.

    Returns ``(lo (3,), hi (3,))`` in metres. Raises ScanError on ``lo >= hi`` or a bad
    ``max_depth``.
    """
    lo, hi = _vector3("lo", lo), _vector3("hi", hi)
    if np.any(hi <= lo):
        _fail("hi", hi.tolist(), f"must exceed lo = {lo.tolist()} on every axis")
    depth = _positive("max_depth", max_depth, zero=True)
    steps = int(np.floor(depth / occ.voxel + 1e-9))
    (o0, o1), (i0, i1) = _box_index(occ, lo, hi)
    if np.any(i1 <= i0):
        return lo, hi
    new_lo, new_hi = lo.copy(), hi.copy()
    for axis in range(3):
        for side in (0, 1):
            n, at = 0, (o0 if side == 0 else o1)[axis]
            while n < steps and 0 < at + side <= occ.state.shape[axis] and not (
                    _slab(occ.state, i0, i1, axis, at - 1 + side) == FREE).any():
                at += 1 if side else -1
                n += 1
            if n and side == 0:
                i0[axis], new_lo[axis] = at, occ.origin[axis] + at * occ.voxel
            elif n:
                i1[axis], new_hi[axis] = at, occ.origin[axis] + at * occ.voxel
    return new_lo, new_hi
