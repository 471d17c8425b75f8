"""Scan to room: a point cloud becomes a :class:`~jaxavoid.world.scenario.RoomSpec` of prisms.

Steps: read, drop non-finite points, voxel downsample, remove outliers, estimate normals,
find the floor (largest plane below everything, RANSAC) and level (z up, floor z = 0), align
the dominant wall direction with x/y, find the ceiling (h_max = ceiling - clearance), turn
walls into thin prisms and DBSCAN clusters of the remaining points into boxes.
Units are metres.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScanError
from ..world.scenario import Prism, RoomSpec
from . import boxes, level, occupancy, prep, unseen, upright, walls
from .cloud import Cloud, read_scan
from .io import is_organized
from .occupancy import Occupancy
from .split import FreeGrid, split_cluster

FLOOR, CEILING, WALL_OR_OUTSIDE, NOISE = -1, -2, -3, -4
"""Point labels in :attr:`ScanResult.labels` (prism points carry their prism index)."""


@dataclasses.dataclass(frozen=True)
class ScanParams:
    """Settings of :func:`scan_to_room` (lengths in metres).

    Attributes:
      voxel: downsampling cube size. plane_dist: RANSAC/plane inlier distance.
      up: ``"auto"`` (camera ``"-y"`` first for organized PCD frames, else ``"z"`` first), a
        name in ``UP_PRIORS`` or a vector: the rough up direction in the scan frame.
      max_tilt_deg: largest angle between that prior and the true floor normal.
      h_max: top of the flight band; None takes ``ceiling - clearance`` (ScanError if the data
        show no ceiling). clearance: written to the room file.
      wall_thickness: thickness of wall prisms, placed behind the visible face.
      min_wall_length, min_wall_height, min_wall_top: a wall face is at least this long and
        tall and reaches this height (people and furniture do not); with a ceiling in the data
        it must also reach 90 % of the ceiling height.
      behind_frac: a wall has at most this many points behind it per point in front.
      max_normal_deg: wall points have normals within this angle of the wall's axis.
      normal_radius: normal estimation radius (None: 2.5 voxels).
      objects: False keeps only walls (the room model is floor, ceiling and walls, and unseen
        space is not modelled either: what is not a wall is left to obstacle detection).
      cluster_eps: DBSCAN radius (None: 2.5 voxels). min_cluster_points: smaller clusters drop.
      cell: occupancy grid cell of the box splitter. min_fill: split boxes filled less.
      min_seen_fill: with an occupancy grid, split boxes of which less than this share is
        not observed free (occupied or unknown).
      seed: RANSAC seed (results are deterministic for a given seed).
      unknown: model unseen space when the sensor origins are known: rays classify a voxel
        grid into free, occupied and unknown; object boxes grow over the unknown space behind
        them (by at most ``unknown_depth``), wall lines are closed across gaps no ray passed
        through (``min_gap`` and longer), and the rest of the unknown space inside the room
        becomes ``kind = "unknown"`` prisms. unknown_voxel: that grid's voxel. min_opening:
        narrower openings rays passed through in a wall gap are closed. min_pocket: unknown
        pockets thinner than this in free space are gaps between sparse rays, taken as free.
        A side of the room without any wall face ends in an unknown slab at the edge of the
        points.
      max_rays: rays cast at most (a seeded subset of the points, one per voxel and station
        first).
    """

    voxel: float = 0.05
    plane_dist: float = 0.04
    up: object = "auto"
    max_tilt_deg: float = 35.0
    h_max: float | None = None
    clearance: float = 0.3
    wall_thickness: float = 0.2
    min_wall_length: float = 1.0
    min_wall_height: float = 1.2
    min_wall_top: float = 2.0
    behind_frac: float = 0.05
    max_normal_deg: float = 20.0
    normal_radius: float | None = None
    objects: bool = True
    cluster_eps: float | None = None
    min_cluster_points: int = 20
    cell: float = 0.1
    min_fill: float = 0.65
    min_ceiling_height: float = 1.8
    outlier_neighbours: int = 12
    outlier_std: float = 2.5
    seed: int = 0
    unknown: bool = True
    unknown_voxel: float = 0.1
    unknown_depth: float = 1.5
    min_seen_fill: float = 0.9
    min_gap: float = 0.3
    min_opening: float = 0.6
    min_pocket: float = 0.3
    max_rays: int = 600_000

    @classmethod
    def depth_camera(cls, **overrides: Any) -> ScanParams:
        """Settings for a depth-camera frame: z forward, y down, noisy range-quantised depth."""
        base = dict(up="-y", voxel=0.04, plane_dist=0.08, normal_radius=0.2, behind_frac=0.25,
                    max_normal_deg=30.0, min_wall_length=0.8, min_wall_height=1.0,
                    cluster_eps=0.15)
        return cls(**{**base, **overrides})


@dataclasses.dataclass(frozen=True)
class ScanResult:
    """What :func:`scan_to_room` found.

    Attributes:
      room: the room (prisms: walls first, then objects), levelled frame, metres.
      transform: ``(4, 4)`` homogeneous map from the room frame back to the scan frame.
      points: ``(M, 3)`` downsampled, levelled points, metres.
      labels: ``(M,)`` prism index per point, or FLOOR/CEILING/WALL_OR_OUTSIDE/NOISE.
      ceiling: ceiling height found in the data (m), or None.
      n_walls: the first ``n_walls`` prisms of ``room`` close the room: the walls found,
        then (with an occupancy grid) the walls closing their gaps and the unknown slabs at
        the edge of the scan; objects follow, then the unknown prisms.
      up: unit up vector in the scan frame.
      timings: seconds per step.
      occupancy: free / occupied / unknown voxels in the room frame, or None when the sensor
        origins were not known (then unseen space is *not* modelled).
      origins: ``(S, 3)`` sensor positions in the room frame, metres (S may be 0).
      interior: ``(lo (3,), hi (3,))`` of the room's inside as modelled with an occupancy grid
        (walls, or the edge of what the scanner saw, close it), or None without one.
    """

    room: RoomSpec
    transform: np.ndarray
    points: np.ndarray
    labels: np.ndarray
    ceiling: float | None
    n_walls: int
    up: np.ndarray
    timings: dict
    occupancy: Occupancy | None = None
    origins: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    interior: tuple | None = None

    def to_scan(self, points: ArrayLike) -> np.ndarray:
        """``(N, 3)`` room-frame points mapped to the scan frame."""
        p = np.asarray(points, float)
        return level.rotate(p, self.transform[:3, :3]) + self.transform[:3, 3]

    def to_room(self, points: ArrayLike) -> np.ndarray:
        """``(N, 3)`` scan-frame points mapped to the room frame."""
        p = np.asarray(points, float)
        return level.rotate(p - self.transform[:3, 3], self.transform[:3, :3].T)


def _priors(params, path):
    up = level.check_up(params.up)
    if up is not None:
        return [up]
    order = ["-y", "z"] if path is not None and is_organized(path) else ["z", "-y"]
    return [np.asarray(level.UP_PRIORS[k], float) for k in order]


def _as_cloud(cloud, origin) -> tuple[Cloud, Path | None]:
    """The scan as a :class:`Cloud` (a file, a Cloud or an ``(N, 3)`` array) and its path."""
    if isinstance(cloud, (str, Path)):
        return read_scan(cloud, origin=origin), Path(cloud)
    if isinstance(cloud, Cloud) and origin is None:
        return cloud, None
    pts = np.asarray(cloud.points if isinstance(cloud, Cloud) else cloud, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ScanError(f"points must be an (N, 3) array, got shape {pts.shape}")
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.shape[0] < 10:
        raise ScanError(f"only {pts.shape[0]} finite points")
    if origin is None:
        return Cloud(pts, np.full(pts.shape[0], -1), np.zeros((0, 3))), None
    at = np.asarray(origin, dtype=float)
    if at.shape != (3,) or not np.all(np.isfinite(at)):
        raise ScanError(f"origin = {np.asarray(origin).tolist()!r}: must be one finite sensor "
                        "position (3,), metres")
    return Cloud(pts, np.zeros(pts.shape[0], np.int64), at.reshape(1, 3)), None


def scan_to_room(cloud: str | os.PathLike | ArrayLike | Cloud,
                 params: ScanParams | None = None, *, origin: ArrayLike | None = None,
                 **overrides: Any) -> ScanResult:
    """Fits a room to a scan: a file (see :data:`jaxavoid.scan.cloud.SCAN_FORMATS`), a
    :class:`Cloud` or an ``(N, 3)`` array, metres.

    ``origin`` is the sensor position ``(3,)`` in the scan's frame (an E57 file may take one
    row per scan), for clouds that do not carry it; with origins, unseen space is modelled
    (see :class:`ScanParams`), without them it is not and :attr:`ScanResult.occupancy` is
    None. Without ``params``, an organized PCD file (a depth-camera frame) gets
    :meth:`ScanParams.depth_camera`, anything else ``ScanParams()``; ``overrides`` replace
    fields. Raises ScanError when the file cannot be read or no floor (or, without
    ``h_max``, no ceiling) is found.
    """
    if params is None:
        camera = isinstance(cloud, (str, Path)) and is_organized(cloud)
        params = ScanParams.depth_camera() if camera else ScanParams()
    p = dataclasses.replace(params, **overrides)
    tick, timings = _clock()
    scan, path = _as_cloud(cloud, origin)
    tick("read")
    pts, _ = prep.voxel_downsample(scan.points, p.voxel)
    pts = pts[prep.outlier_mask(pts, neighbours=p.outlier_neighbours, std_ratio=p.outlier_std)]
    tick("downsample")
    nrm = prep.normals(pts, radius=p.normal_radius or 2.5 * p.voxel)
    tick("normals")
    P, N, rot, shift = _level(pts, nrm, p, path, scan.origins)
    tick("level")
    ceiling, h_max, top, labels = _ceiling(P, N, p)
    tick("ceiling")
    found, P, N, rot = _walls(P, N, rot, labels == NOISE, p, _min_wall_top(ceiling, p))
    prisms = []
    for w in found:
        lo, hi = w.box(p.wall_thickness, top)
        labels[(labels == NOISE) & _inside(P, lo, hi, 2 * p.plane_dist)] = len(prisms)
        side = ("-" if w.outward < 0 else "+") + "xy"[w.axis]
        prisms.append(_prism(f"wall {len(prisms) + 1} ({side})", lo, hi, "wall"))
    on_wall = walls.wall_mask(P, found, thickness=p.wall_thickness, margin=3 * p.plane_dist)
    labels[on_wall & (labels == NOISE)] = WALL_OR_OUTSIDE
    tick("walls")
    origins = level.rotate(scan.origins, rot) + shift
    occ = inside = free = None
    if p.unknown and p.objects and origins.shape[0] and np.any(scan.station >= 0):
        hits = level.rotate(scan.points[scan.station >= 0], rot) + shift
        band = (hits[:, 2] > -p.plane_dist) & (hits[:, 2] < top + p.plane_dist)
        inside = unseen.interior(found, hits[band], origins, top)
        occ = _occupancy(scan, hits, origins, inside, p)
        free = FreeGrid(occ.state == occupancy.FREE, occ.origin, occ.voxel)
        tick("free space")
        closing = unseen.close_walls(found, occ, inside, thickness=p.wall_thickness, top=top,
                                     min_gap=p.min_gap, min_opening=p.min_opening)
        for (lo, hi), kind in closing:
            name = (f"wall {len(prisms) + 1} (closes a gap)" if kind == "wall"
                    else f"unknown {len(prisms) + 1} (edge of the scan)")
            prisms.append(_prism(name, lo, hi, kind))
    n_walls = len(prisms)
    if p.objects:
        for k, (members, lo, hi) in enumerate(_objects(P, labels, ceiling, p, occ, free,
                                                        inside)):
            labels[members[_inside(P[members], lo, hi, 1e-9)]] = len(prisms)
            prisms.append(_prism(f"object {k + 1}", lo, hi, "object"))
    tick("objects")
    if occ is not None:
        prisms += _unseen_prisms(occ, inside, prisms, P[labels == NOISE], p)
        prisms = [dataclasses.replace(q, fill=_fill(free, q)) for q in prisms]
        tick("unknown")
    back = np.eye(4)
    back[:3, :3] = rot.T
    back[:3, 3] = -rot.T @ shift
    room = RoomSpec(h_max=h_max, clearance=float(p.clearance), prisms=tuple(prisms),
                    path=str(path) if path else "")
    up_scan = rot.T @ np.array([0.0, 0.0, 1.0])
    return ScanResult(room, back, P, labels, ceiling, n_walls, up_scan, timings, occ, origins,
                      inside)


def _clock():
    """``(tick(name), timings)``: ``tick`` stores the seconds since the last tick."""
    timings, last = {}, [time.perf_counter()]

    def tick(name):
        now = time.perf_counter()
        timings[name] = now - last[0]
        last[0] = now

    return tick, timings


def _ceiling(P, N, p: ScanParams):
    """``(ceiling or None, h_max, top, labels)``: floor, ceiling and outside points labelled."""
    ceiling = level.find_ceiling(P, N, dist=p.plane_dist, min_height=p.min_ceiling_height,
                                 voxel=p.voxel, seed=p.seed)
    if p.h_max is not None:
        h_max = float(p.h_max)
    elif ceiling is not None:
        h_max = ceiling - p.clearance
    else:
        raise ScanError("no ceiling found in the scan: give h_max (top of the flight band, m)")
    if h_max <= 0:
        raise ScanError(f"h_max = {h_max!r}: must be > 0 (ceiling at {ceiling!r} m)")
    top = ceiling if ceiling is not None else h_max + p.clearance
    labels = np.full(P.shape[0], NOISE)
    band = p.plane_dist
    labels[np.abs(P[:, 2]) < band] = FLOOR
    outside = P[:, 2] < -band
    if ceiling is not None:
        labels[np.abs(P[:, 2] - ceiling) < band] = CEILING
        outside |= P[:, 2] > ceiling + band
    labels[outside] = WALL_OR_OUTSIDE
    return ceiling, h_max, top, labels


def _min_wall_top(ceiling, p: ScanParams) -> float:
    """Walls reach the ceiling (up to 10 % of the height): a tall shelf does not."""
    if ceiling is None:
        return p.min_wall_top
    return max(p.min_wall_top, 0.9 * ceiling - 2 * p.plane_dist)


def _occupancy(scan: Cloud, hits, origins, inside, p: ScanParams) -> Occupancy:
    """Free / occupied / unknown voxels of the levelled ``hits`` (the scan's points with a
    known station), one ray per voxel and station (a dense scan's duplicates add nothing),
    on a grid around the room's ``inside`` with room for its walls."""
    station = scan.station[scan.station >= 0]
    pad = p.wall_thickness + 2 * p.unknown_voxel
    lo = np.minimum(inside[0], origins.min(axis=0)) - pad
    hi = np.maximum(inside[1], origins.max(axis=0)) + pad
    lo[2], hi[2] = 0.0, inside[1][2] + p.unknown_voxel
    first = occupancy.thin_rays(hits, station, lo, p.unknown_voxel)
    return occupancy.classify(hits[first], origins[station[first]], lo, hi, p.unknown_voxel,
                              max_rays=p.max_rays, seed=p.seed)


def _unseen_prisms(occ, inside, prisms, unexplained, p: ScanParams):
    """Object prisms over the hits of points no prism explains, then ``kind = "unknown"``
    prisms over the room's voxels no ray saw free and no prism holds."""
    held = [(np.subtract(q.center, q.half), np.add(q.center, q.half)) for q in prisms]
    small = unseen.unexplained_boxes(occ, inside, held, unexplained,
                                     floor_layer=max(2 * p.plane_dist, p.unknown_voxel))
    out = [_prism(f"points {k + 1} (no object)", lo, hi, "object")
           for k, (lo, hi) in enumerate(small)]
    found = unseen.unknown_boxes(occ, inside, held + small, min_pocket=p.min_pocket)
    first = len(prisms) + len(out) + 1
    return out + [_prism(f"unknown {first + k}", lo, hi, "unknown") for k, (lo, hi) in
                  enumerate(found)]


def _fill(grid: FreeGrid, prism: Prism) -> float:
    """Fraction of the prism's volume that no ray showed empty."""
    lo, hi = np.subtract(prism.center, prism.half), np.add(prism.center, prism.half)
    return round(grid.fill(lo, hi), 4)


def _level(pts, nrm, p: ScanParams, path, origins):
    """Levelled, wall-aligned ``(points, normals, rotation, shift)``; ScanError without floor.

    A camera frame (organized PCD) or a given ``up`` takes the first floor found along the
    priors; any other cloud is judged in every orientation (:func:`upright.choose_floor`,
    with the ``(S, 3)`` sensor ``origins`` when known)."""
    floor = None
    min_points = max(int(0.5 / p.voxel**2), 20)
    priors = _priors(p, path)
    camera = path is not None and is_organized(path)
    if level.check_up(p.up) is None and not camera:
        floor = upright.choose_floor(pts, nrm, origins, priors, dist=p.plane_dist,
                                     min_points=min_points, max_tilt_deg=p.max_tilt_deg,
                                     seed=p.seed)
    for up in priors if floor is None else ():
        floor = level.find_floor(pts, nrm, up, dist=p.plane_dist, max_tilt_deg=p.max_tilt_deg,
                                 min_points=min_points, seed=p.seed)
        if floor is not None:
            break
    if floor is None:
        raise ScanError("no floor found: no large plane with (almost) every point above it; "
                        "check the cloud or give the up direction (up='z', '-y', ...)")
    rot, dz = level.level_transform(floor)
    shift = np.array([0.0, 0.0, dz])
    P, N = level.rotate(pts, rot) + shift, level.rotate(nrm, rot)
    yaw = level.rot_z(-level.wall_angle(P, N, dist=p.plane_dist, seed=p.seed))
    return level.rotate(P, yaw), level.rotate(N, yaw), yaw @ rot, shift


def _walls(P, N, rot, rest, p: ScanParams, min_top: float):
    """Wall faces among the ``rest`` points, after refining the yaw on their fitted lines."""
    kw = dict(dist=p.plane_dist, voxel=p.voxel, min_length=p.min_wall_length,
              min_height=p.min_wall_height, min_top=min_top, behind_frac=p.behind_frac,
              max_normal_deg=p.max_normal_deg)
    found = walls.find_walls(P[rest], N[rest], **kw)
    delta = walls.refine_angle(found)
    if abs(delta) > 1e-5:
        turn = level.rot_z(-delta)
        P, N, rot = level.rotate(P, turn), level.rotate(N, turn), turn @ rot
        found = walls.find_walls(P[rest], N[rest], **kw)
    found = walls.merge_parallel(found, gap=3 * p.plane_dist)
    found = walls.join_corners(found, p.wall_thickness, join=max(0.5, 5 * p.voxel))
    return found, P, N, rot


def _objects(P, labels, ceiling, p: ScanParams, occ: Occupancy | None,
             grid: FreeGrid | None, inside):
    """``[(member indices, lo, hi), ...]``: boxes of the DBSCAN clusters of unlabelled points.

    With an occupancy grid a cluster is split on observed free space in 3D
    (:func:`split.split_cluster`) and each box grows over the unknown space behind it;
    without one, on the floor seen around it (:func:`boxes.cluster_boxes`).
    """
    idx = np.flatnonzero(labels == NOISE)
    if idx.size == 0:
        return []
    cl = boxes.cluster(P[idx], eps=p.cluster_eps or 2.5 * p.voxel, min_points=5)
    fmap = boxes.FloorMap.from_points(P[labels == FLOOR], p.cell)
    snap = max(0.15, 3 * p.plane_dist)
    ids, counts = np.unique(cl[cl >= 0], return_counts=True)
    out = []
    for c in ids[np.argsort(-counts, kind="stable")]:
        members = idx[cl == c]
        if members.size < p.min_cluster_points:
            continue
        if grid is None:
            found = boxes.cluster_boxes(P[members], cell=p.cell, floor_map=fmap,
                                        min_fill=p.min_fill, ceiling=ceiling, floor_snap=snap)
        else:
            found = [boxes.snap_box(P[members[g]], floor_snap=snap, ceiling=ceiling)
                     for g in split_cluster(P[members], grid, min_fill=p.min_seen_fill)]
        for lo, hi in found:
            lo, hi = _thicken(lo, hi, p.voxel)
            if occ is not None:
                lo, hi = _pad(lo, hi, p.voxel / 2, ceiling)
                grown = occupancy.grow_box(occ, lo, hi, max_depth=p.unknown_depth)
                # not out through the walls: behind them is unknown too
                lo = np.maximum(grown[0], np.minimum(lo, inside[0]))
                hi = np.minimum(grown[1], np.maximum(hi, inside[1]))
            out.append((members, lo, hi))
    return out


def _thicken(lo, hi, size):
    """Grows a box to at least ``size`` per side (no paper-thin prisms), keeping z >= 0."""
    pad = np.maximum(size - (hi - lo), 0.0) / 2
    lo, hi = lo - pad, hi + pad
    if lo[2] < 0:
        lo[2], hi[2] = 0.0, hi[2] - lo[2]
    return lo, hi


def _pad(lo, hi, margin, ceiling):
    """The box grown by ``margin`` m on every side, not below the floor nor above the ceiling:
    a scan samples an object's faces every few centimetres, so its points' extent falls
    short of the faces by up to half a voxel."""
    lo, hi = lo - margin, hi + margin
    lo[2] = max(lo[2], 0.0)
    if ceiling is not None:
        hi[2] = min(hi[2], ceiling)
    return lo, hi


def _inside(points, lo, hi, margin):
    return np.all((points >= lo - margin) & (points <= hi + margin), axis=1)


def _prism(name, lo, hi, kind):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return Prism(name=name, center=tuple(float(v) for v in (lo + hi) / 2),
                 half=tuple(float(v) for v in (hi - lo) / 2), kind=kind)
