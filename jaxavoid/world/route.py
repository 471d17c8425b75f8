"""Route planning through a room: 3D A* on a voxel lattice, then line-of-sight pruning.

The room's prisms are inflated by ``room.clearance`` (the boxes the UAV's centre must stay out
of); the flight band is ``0 <= z <= h_max``. Lattice nodes lie every ``voxel`` metres; a node
is blocked when it lies within ``voxel / 2`` (per axis) of an inflated box, so every step
between free neighbours (26-connected) misses every inflated box exactly. The A* path (octile
heuristic, exact in free space) is pruned to the farthest waypoints in line of sight, checked
segment against box exactly, and each leg gets ``length / speed`` seconds.
Positions are ``(3,)`` / ``(W, 3)`` arrays in metres.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from ..errors import RouteError
from .scenario import RoomSpec

SQRT2, SQRT3 = math.sqrt(2.0), math.sqrt(3.0)


def inflated_boxes(room: RoomSpec, extra: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (P, 3), hi (P, 3))`` corners of the prisms grown by ``clearance + extra`` m."""
    c = np.reshape([p.center for p in room.prisms], (-1, 3)).astype(float)
    h = np.reshape([p.half for p in room.prisms], (-1, 3)).astype(float) + room.clearance + extra
    return c - h, c + h


def segments_hit(p0: ArrayLike, p1: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> np.ndarray:
    """``(S, B)`` bool: segment s from ``p0[s]`` to ``p1[s]`` enters the open box b.

    ``p0, p1`` are ``(S, 3)``, ``lo, hi`` ``(B, 3)``; a segment that only touches a face, edge
    or corner does not enter. Exact slab test (float64).
    """
    p0 = np.asarray(p0, float)[:, None, :]
    d = np.asarray(p1, float)[:, None, :] - p0
    lo, hi = np.asarray(lo, float)[None], np.asarray(hi, float)[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - p0) / d, (hi - p0) / d
    flat = d == 0
    inside = (p0 > lo) & (p0 < hi)
    t_near = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    t_far = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    enter = np.maximum(t_near.max(axis=2), 0.0)
    leave = np.minimum(t_far.min(axis=2), 1.0)
    return enter < leave


def segment_clear(a: ArrayLike, b: ArrayLike, room: RoomSpec, extra: float = 0.0) -> bool:
    """True when the segment ``a``-``b`` enters no prism inflated by ``clearance + extra``."""
    if not room.prisms:
        return True
    lo, hi = inflated_boxes(room, extra)
    return not segments_hit(np.atleast_2d(a), np.atleast_2d(b), lo, hi).any()


@dataclasses.dataclass(frozen=True)
class Lattice:
    """Voxel lattice of a room: node (i, j, k) sits at ``origin + voxel * (i, j, k)``.

    Attributes:
      blocked: ``(nx, ny, nz)`` bool, True where the node is too close to an inflated prism.
      origin: ``(3,)`` position of node (0, 0, 0), metres. voxel: spacing, metres.
    """

    blocked: np.ndarray
    origin: np.ndarray
    voxel: float

    def position(self, ijk: ArrayLike) -> np.ndarray:
        """``(..., 3)`` positions (m) of integer node indices ``(..., 3)``."""
        return self.origin + self.voxel * np.asarray(ijk, float)


def room_extent(room: RoomSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (3,), hi (3,))``: the prisms' bounding box in x, y and the band 0..h_max in z."""
    if not room.prisms:
        raise RouteError("the room has no prisms: give bounds=(lo, hi) to plan in it")
    c = np.reshape([p.center for p in room.prisms], (-1, 3))
    h = np.reshape([p.half for p in room.prisms], (-1, 3))
    lo, hi = (c - h).min(axis=0), (c + h).max(axis=0)
    lo[2], hi[2] = 0.0, room.h_max
    return lo, hi


def lattice(room: RoomSpec, voxel: float,
            bounds: tuple[ArrayLike, ArrayLike] | None = None) -> Lattice:
    """The blocked-node grid of ``room`` at spacing ``voxel`` within ``bounds`` (lo, hi).

    Vectorised: each inflated prism blocks one index slab.
    """
    if not voxel > 0:
        raise RouteError(f"voxel = {voxel!r}: must be > 0")
    lo, hi = (np.asarray(b, float) for b in (bounds if bounds is not None else room_extent(room)))
    lo[2], hi[2] = max(lo[2], 0.0), min(hi[2], room.h_max)
    shape = np.floor((hi - lo) / voxel + 1e-9).astype(int) + 1
    if np.any(hi < lo):
        raise RouteError(f"empty planning volume {lo.tolist()}..{hi.tolist()}")
    blocked = np.zeros(tuple(shape), bool)
    if room.prisms:
        blo, bhi = inflated_boxes(room, voxel / 2 + 1e-9)
        first = np.ceil((blo - lo) / voxel - 1e-12).astype(int)
        last = np.floor((bhi - lo) / voxel + 1e-12).astype(int)
        first, last = np.clip(first, 0, shape), np.clip(last + 1, 0, shape)
        for f, t in zip(first, last):
            blocked[f[0]:t[0], f[1]:t[1], f[2]:t[2]] = True
    return Lattice(blocked, lo, float(voxel))


_OFFSETS = [o for o in itertools.product((-1, 0, 1), repeat=3) if o != (0, 0, 0)]


def _octile(d1, d2, d3):
    a, b, c = sorted((abs(d1), abs(d2), abs(d3)), reverse=True)
    return (a - b) + SQRT2 * (b - c) + SQRT3 * c


def astar(grid: Lattice, start: tuple, goal: tuple, *, weight: float = 1.0,
          on_slow: Callable[[], None] | None = None, slow_after: int = 20000) -> list[tuple]:
    """26-connected path of node indices from ``start`` to ``goal`` (tuples).

    Step costs are Euclidean (voxel * 1, sqrt 2, sqrt 3); the octile heuristic is exact in
    free space and ties go to the deeper node. ``weight`` > 1 inflates the heuristic (the path
    is then at most ``weight`` times the shortest). ``on_slow()`` is called once after
    ``slow_after`` expansions (e.g. to fail fast when no route exists). Raises RouteError when
    the goal is unreachable.
    """
    nx, ny, nz = grid.blocked.shape
    sy, sz = ny + 2, nz + 2  # padded with a blocked border: no bounds checks in the loop
    pad = np.ones((nx + 2, ny + 2, nz + 2), bool)
    pad[1:-1, 1:-1, 1:-1] = grid.blocked
    blocked = pad.ravel().tobytes()
    steps = [((di * sy + dj) * sz + dk, math.sqrt(di * di + dj * dj + dk * dk))
             for di, dj, dk in _OFFSETS]

    def flat(ijk):
        return ((ijk[0] + 1) * sy + ijk[1] + 1) * sz + ijk[2] + 1

    s, g_node = flat(start), flat(goal)
    gi, gj, gk = goal[0] + 1, goal[1] + 1, goal[2] + 1
    cost = {s: 0.0}
    parent = {s: -1}
    closed = bytearray(len(blocked))
    heap = [(0.0, 0.0, s)]
    pops = 0
    while heap:
        _, neg_g, n = heapq.heappop(heap)
        if closed[n]:
            continue
        if n == g_node:
            break
        closed[n] = 1
        pops += 1
        if pops == slow_after and on_slow is not None:
            on_slow()
        g = -neg_g
        for off, step in steps:
            m = n + off
            if blocked[m] or closed[m]:
                continue
            gm = g + step
            if gm < cost.get(m, math.inf):
                cost[m] = gm
                parent[m] = n
                i, rem = divmod(m, sy * sz)
                j, k = divmod(rem, sz)
                heapq.heappush(heap, (gm + weight * _octile(i - gi, j - gj, k - gk), -gm, m))
    else:
        raise RouteError("no route: the goal cannot be reached from the start")
    path = []
    n = g_node
    while n != -1:
        i, rem = divmod(n, sy * sz)
        j, k = divmod(rem, sz)
        path.append((i - 1, j - 1, k - 1))
        n = parent[n]
    return path[::-1]


def _check_point(name, p, room, lo, hi):
    p = np.asarray(p, float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise RouteError(f"{name} = {p.tolist()}: must be 3 finite numbers (x, y, z in m)")
    if np.any(p < lo - 1e-9) or np.any(p > hi + 1e-9):
        raise RouteError(f"{name} = {p.tolist()}: outside the planning volume "
                         f"{np.round(lo, 3).tolist()}..{np.round(hi, 3).tolist()} "
                         f"(z must lie in the flight band 0..h_max = {room.h_max})")
    if room.prisms:
        blo, bhi = inflated_boxes(room)
        inside = np.flatnonzero(np.all((p > blo) & (p < bhi), axis=1))
        if inside.size:
            prism = room.prisms[inside[0]]
            raise RouteError(f"{name} = {p.tolist()}: inside prism {prism.name!r} grown by the "
                             f"clearance {room.clearance} m")
    return p


def _connect(grid, p, room, name, reach=3):
    """The nearest free node in line of sight of ``p`` (within ``reach`` nodes per axis)."""
    base = np.round((p - grid.origin) / grid.voxel).astype(int)
    rng = np.arange(-reach, reach + 1)
    cand = base + np.stack(np.meshgrid(rng, rng, rng, indexing="ij"), -1).reshape(-1, 3)
    shape = np.array(grid.blocked.shape)
    cand = cand[np.all((cand >= 0) & (cand < shape), axis=1)]
    cand = cand[~grid.blocked[tuple(cand.T)]]
    if cand.size == 0:
        raise RouteError(f"{name} = {p.tolist()}: no free lattice node near it (too close to "
                         "obstacles for this voxel size; try a smaller voxel)")
    pos = grid.position(cand)
    order = np.argsort(np.linalg.norm(pos - p, axis=1), kind="stable")
    cand, pos = cand[order], pos[order]
    if room.prisms:
        lo, hi = inflated_boxes(room)
        clear = ~segments_hit(np.broadcast_to(p, pos.shape), pos, lo, hi).any(axis=1)
        cand, pos = cand[clear], pos[clear]
    if cand.size == 0:
        raise RouteError(f"{name} = {p.tolist()}: no free lattice node in line of sight")
    return tuple(int(v) for v in cand[0])


def prune(points: ArrayLike, room: RoomSpec, extra: float = 1e-9) -> np.ndarray:
    """Line-of-sight pruning: from each kept point jump to the farthest point of the
    ``(n, 3)`` path whose straight segment enters no inflated prism (exact test)."""
    points = np.asarray(points, float)
    if not room.prisms or len(points) <= 2:
        return points if room.prisms else points[[0, -1]]
    lo, hi = inflated_boxes(room, extra)
    keep, i = [0], 0
    while i < len(points) - 1:
        rest = points[i + 1:]
        clear = ~segments_hit(np.broadcast_to(points[i], rest.shape), rest, lo, hi).any(axis=1)
        i = i + 1 + int(np.flatnonzero(clear).max()) if clear.any() else i + 1
        keep.append(i)
    return points[keep]


@dataclasses.dataclass(frozen=True)
class PlannedRoute:
    """A planned route.

    Attributes:
      waypoints: ``(W, 3)`` waypoints from start to goal, metres.
      leg_times: ``(W - 1,)`` scheduled time of each leg, seconds (length / speed).
      length: route length, metres. grid_length: length of the unpruned lattice path, metres.
      speed: cruise speed, m/s. voxel: lattice spacing, metres.
    """

    waypoints: np.ndarray
    leg_times: np.ndarray
    length: float
    grid_length: float
    speed: float
    voxel: float

    @property
    def total_time(self) -> float:
        """Scheduled duration, seconds."""
        return float(np.sum(self.leg_times))

    def to_toml(self, header: str = "") -> str:
        """A ``[route]`` table (``waypoints``, ``tf_sched``) as scenario files read it."""
        lines = [f"# {line}" for line in header.splitlines()] if header else []
        wps = ", ".join("[" + ", ".join(f"{v:.4f}" for v in w) + "]" for w in self.waypoints)
        lines += ["[route]", f"waypoints = [{wps}]",
                  "tf_sched = [" + ", ".join(f"{t:.4f}" for t in self.leg_times) + "]", ""]
        return "\n".join(lines)


def path_length(points: ArrayLike) -> float:
    """Length of a polyline ``(n, 3)``, metres."""
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(points, float), axis=0), axis=1)))


def plan_route(room: RoomSpec, start: ArrayLike, goal: ArrayLike, *, voxel: float = 0.15,
               speed: float = 1.0, bounds: tuple[ArrayLike, ArrayLike] | None = None,
               weight: float = 1.05) -> PlannedRoute:
    """Plans a collision-free route from ``start`` to ``goal`` (``(3,)``, metres).

    ``bounds`` (lo, hi) limits the planning volume (default: the prisms' bounding box, z in
    0..h_max). ``weight`` is the A* heuristic weight: the lattice path is at most ``weight``
    times the shortest one (pruning only shortens it); 1 gives the shortest, slower.
    Raises RouteError when start or goal is outside it or inside an inflated prism, or when no
    route exists.
    """
    if not speed > 0:
        raise RouteError(f"speed = {speed!r}: must be > 0 (m/s)")
    grid = lattice(room, voxel, bounds)
    lo, hi = grid.origin, grid.position(np.array(grid.blocked.shape) - 1)
    a = _check_point("start", start, room, lo, hi)
    b = _check_point("goal", goal, room, lo, hi)
    if segment_clear(a, b, room, 1e-9):
        path = np.stack([a, b])
        grid_len = path_length(path)
    else:
        na, nb = _connect(grid, a, room, "start"), _connect(grid, b, room, "goal")
        nodes = astar(grid, na, nb, weight=weight, on_slow=lambda: _check_connected(grid, na, nb))
        nodes = grid.position(np.array(nodes))
        path = np.vstack([a, nodes, b])
        grid_len = path_length(path)
        path = prune(path, room)
    legs = np.linalg.norm(np.diff(path, axis=0), axis=1)
    return PlannedRoute(path, legs / speed, float(legs.sum()), grid_len, float(speed), float(voxel))


def _check_connected(grid, na, nb):
    """Fails fast (RouteError) when start and goal nodes lie in different free regions."""
    from scipy import ndimage

    labels, _ = ndimage.label(~grid.blocked, structure=np.ones((3, 3, 3), bool))
    if labels[na] != labels[nb]:
        raise RouteError("no route: start and goal lie in separate free regions of the room "
                         "(walls or obstacles with their clearance close every passage)")
