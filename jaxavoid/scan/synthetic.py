"""Synthetic laser scans of a room file: terrestrial (TLS) and mobile (MLS) scanners.

The room's prisms plus a floor plane (z = 0) and a ceiling plane are meshed and ray cast with
``open3d.t.geometry.RaycastingScene``; the first hit along each ray gives a point, so
occlusion is exact, and Gaussian noise is added along the ray (range noise). Units are metres
and degrees; points are ``(N, 3)`` float64 arrays in the room frame.

The ceiling defaults to ``room.h_max + room.clearance``: :func:`jaxavoid.scan.scan_to_room`
sets ``h_max = ceiling - clearance``, so a scan of a room file gives back its ``h_max``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScanError
from ..world.scenario import RoomSpec
from .cloud import Cloud

FLOOR, CEILING = -1, -2
"""Labels of floor and ceiling points (prism points carry their prism index)."""

_BOX_FACES = np.array(
    [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
     [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]
)


@dataclasses.dataclass(frozen=True)
class SyntheticScan:
    """A simulated scan.

    Attributes:
      points: ``(N, 3)`` points, metres, room frame.
      labels: ``(N,)`` int, prism index hit, or FLOOR (-1) / CEILING (-2).
      stations: ``(S, 3)`` scanner positions, metres.
      station: ``(N,)`` int, the row of ``stations`` each point was measured from.
    """

    points: np.ndarray
    labels: np.ndarray
    stations: np.ndarray
    station: np.ndarray

    def to_cloud(self) -> Cloud:
        """The scan as a :class:`~jaxavoid.scan.cloud.Cloud` with its sensor positions."""
        return Cloud(self.points, self.station, self.stations)


def room_bounds(room: RoomSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (3,), hi (3,))`` corners of the box enclosing every prism, metres."""
    c = np.reshape([p.center for p in room.prisms], (-1, 3))
    h = np.reshape([p.half for p in room.prisms], (-1, 3))
    if c.shape[0] == 0:
        raise ScanError("the room has no prisms: nothing bounds it")
    return (c - h).min(axis=0), (c + h).max(axis=0)


def room_mesh(room: RoomSpec, *, ceiling: float | None = None,
              margin: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangles of the prisms, floor (z = 0) and ceiling planes.

    Returns ``(vertices (V, 3) float32, triangles (T, 3) uint32, labels (T,) int)``; the floor
    and ceiling extend ``margin`` metres beyond the prisms.
    """
    ceiling = room.h_max + room.clearance if ceiling is None else float(ceiling)
    verts, tris, labels = [], [], []
    count = 0

    def add(v, t, label):
        nonlocal count
        verts.append(v)
        tris.append(t + count)
        labels.append(np.full(len(t), label))
        count += len(v)

    unit = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                     [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)
    for i, p in enumerate(room.prisms):
        add(np.asarray(p.center) + unit * np.asarray(p.half), _BOX_FACES, i)
    lo, hi = room_bounds(room)
    lo, hi = lo - margin, hi + margin
    for z, label in ((0.0, FLOOR), (ceiling, CEILING)):
        quad = np.array([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z],
                         [lo[0], hi[1], z]])
        add(quad, np.array([[0, 1, 2], [0, 2, 3]]), label)
    return (np.concatenate(verts).astype(np.float32), np.concatenate(tris).astype(np.uint32),
            np.concatenate(labels))


def _scene(room, ceiling):
    import open3d as o3d

    verts, tris, labels = room_mesh(room, ceiling=ceiling)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(tris))
    return scene, labels


def _cast(scene, tri_labels, origins, dirs, noise, max_range, rng):
    import open3d as o3d

    rays = np.hstack([origins, dirs]).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy().astype(float)
    prim = hit["primitive_ids"].numpy().astype(np.int64)
    ok = np.isfinite(t) & (t <= max_range)
    t = t[ok] + rng.normal(0.0, noise, ok.sum()) if noise > 0 else t[ok]
    pts = origins[ok] + dirs[ok] * t[:, None]
    return pts, tri_labels[prim[ok]]


def _check_stations(room, stations):
    for s in stations:
        for p in room.prisms:
            if np.all(np.abs(s - np.asarray(p.center)) < np.asarray(p.half)):
                raise ScanError(f"scanner station {s.tolist()} lies inside prism {p.name!r}")


def sphere_directions(h_step: float, v_step: float, v_min: float = -60.0,
                      v_max: float = 90.0) -> np.ndarray:
    """``(R, 3)`` unit ray directions on an azimuth x elevation grid (steps in degrees)."""
    az = np.deg2rad(np.arange(0.0, 360.0, h_step))
    el = np.deg2rad(np.arange(v_min, v_max + 1e-9, v_step))
    a, e = np.meshgrid(az, el, indexing="ij")
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)


def terrestrial_scan(room: RoomSpec, stations: ArrayLike, *, step_deg: float = 0.25,
                     noise: float = 0.003, max_range: float = 60.0, ceiling: float | None = None,
                     seed: int = 0) -> SyntheticScan:
    """Spherical scans from fixed ``stations`` ``(S, 3)`` (a TLS such as a Faro Focus).

    ``step_deg`` is the angular resolution in azimuth and elevation (elevation -60..90 deg),
    ``noise`` the range noise standard deviation in metres.
    """
    stations = np.atleast_2d(np.asarray(stations, dtype=float))
    _check_stations(room, stations)
    scene, tri_labels = _scene(room, ceiling)
    rng = np.random.default_rng(seed)
    dirs = sphere_directions(step_deg, step_deg)
    out = [_cast(scene, tri_labels, np.broadcast_to(s, dirs.shape), dirs, noise, max_range, rng)
           for s in stations]
    station = np.concatenate([np.full(len(o[0]), k) for k, o in enumerate(out)])
    return SyntheticScan(np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out]),
                         stations, station)


def path_stations(path: ArrayLike, spacing: float) -> np.ndarray:
    """``(S, 3)`` positions every ``spacing`` metres along a polyline ``(W, 3)``."""
    path = np.atleast_2d(np.asarray(path, dtype=float))
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    at = np.arange(0.0, s[-1] + 1e-9, spacing)
    return np.stack([np.interp(at, s, path[:, k]) for k in range(3)], axis=1)


def mobile_scan(room: RoomSpec, path: ArrayLike, *, spacing: float = 0.5,
                rays_per_station: int = 40000, noise: float = 0.01, max_range: float = 30.0,
                ceiling: float | None = None, seed: int = 0) -> SyntheticScan:
    """A mobile scanner (such as a ZEB-REVO) carried along ``path`` ``(W, 3)``.

    Every ``spacing`` metres the head fires ``rays_per_station`` rays in random directions
    (elevation -60..90 deg); ``noise`` is the range noise standard deviation in metres.
    """
    stations = path_stations(path, spacing)
    _check_stations(room, stations)
    scene, tri_labels = _scene(room, ceiling)
    rng = np.random.default_rng(seed)
    pts, labels, station = [], [], []
    for k, s in enumerate(stations):
        u = rng.uniform(np.sin(np.deg2rad(-60.0)), 1.0, rays_per_station)
        a = rng.uniform(0.0, 2 * np.pi, rays_per_station)
        r = np.sqrt(1.0 - u**2)
        dirs = np.stack([r * np.cos(a), r * np.sin(a), u], axis=1)
        p, lab = _cast(scene, tri_labels, np.broadcast_to(s, dirs.shape), dirs, noise,
                       max_range, rng)
        pts.append(p)
        labels.append(lab)
        station.append(np.full(len(p), k))
    return SyntheticScan(np.concatenate(pts), np.concatenate(labels), stations,
                         np.concatenate(station))


def free_stations(room: RoomSpec, count: int, *, height: float = 1.5, keep_out: float = 0.6,
                  grid: float = 0.5) -> np.ndarray:
    """``(count, 3)`` scanner positions spread evenly over the free floor.

    Candidates lie on a ``grid`` (m) inside the prisms' bounds, at least ``keep_out`` metres
    from every prism (in x and y); farthest-point seeds are moved by a few k-means steps.
    """
    lo, hi = room_bounds(room)
    xs = np.arange(lo[0] + keep_out, hi[0] - keep_out + 1e-9, grid)
    ys = np.arange(lo[1] + keep_out, hi[1] - keep_out + 1e-9, grid)
    cand = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    free = np.ones(len(cand), bool)
    for p in room.prisms:
        c, h = np.asarray(p.center), np.asarray(p.half)
        free &= ~np.all(np.abs(cand - c[:2]) < h[:2] + keep_out, axis=1)
    cand = cand[free]
    if len(cand) < count:
        raise ScanError(f"only {len(cand)} free scanner positions in the room (asked {count})")
    centre = (lo[:2] + hi[:2]) / 2
    chosen = [int(np.argmin(np.linalg.norm(cand - centre, axis=1)))]
    dist = np.linalg.norm(cand - cand[chosen[0]], axis=1)
    while len(chosen) < count:
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(cand - cand[chosen[-1]], axis=1))
    sites = cand[chosen]
    for _ in range(10):
        owner = np.argmin(np.linalg.norm(cand[:, None] - sites[None], axis=2), axis=1)
        means = np.array([cand[owner == k].mean(axis=0) for k in range(count)])
        sites = cand[np.argmin(np.linalg.norm(cand[:, None] - means[None], axis=2), axis=0)]
    return np.column_stack([sites, np.full(count, height)])
