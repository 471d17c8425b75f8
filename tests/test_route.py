"""Route planning (jaxavoid.route): exact clearance, near-shortest paths, clear errors."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import tomllib
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from jaxavoid.cli import main
from jaxavoid.errors import RouteError
from jaxavoid.world.route import astar, lattice, path_length, plan_route, segments_hit
from jaxavoid.world.scenario import Prism, RoomSpec, load_room

ROOMS = Path(__file__).resolve().parents[1] / "scenarios" / "rooms"


def _enters(a, b, lo, hi):
    """Independent exact test: does segment a-b enter the open box lo..hi? (clip per axis)"""
    t0, t1 = 0.0, 1.0
    for k in range(3):
        d = b[k] - a[k]
        if d == 0.0:
            if not lo[k] < a[k] < hi[k]:
                return False
            continue
        u, v = (lo[k] - a[k]) / d, (hi[k] - a[k]) / d
        t0, t1 = max(t0, min(u, v)), min(t1, max(u, v))
    return t0 < t1


def _assert_clear(route, room):
    for a, b in zip(route.waypoints[:-1], route.waypoints[1:]):
        assert 0.0 <= min(a[2], b[2]) and max(a[2], b[2]) <= room.h_max
        for p in room.prisms:
            c, h = np.asarray(p.center), np.asarray(p.half) + room.clearance
            assert not _enters(a, b, c - h, c + h), (p.name, a, b)


def _shortest_grid_length(grid, a, b):
    """Dijkstra (scipy) over the free 26-connected lattice between two lattice points."""
    free = ~grid.blocked
    index = -np.ones(free.shape, np.int64)
    index[free] = np.arange(free.sum())
    rows, cols, w = [], [], []
    shape = np.array(free.shape)
    for off in [(i, j, k) for i in (0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                if (i, j, k) > (0, 0, 0)]:
        off = np.array(off)
        src = [slice(max(0, -o), s - max(0, o)) for o, s in zip(off, shape)]
        dst = [slice(max(0, o), s - max(0, -o)) for o, s in zip(off, shape)]
        both = free[tuple(src)] & free[tuple(dst)]
        rows.append(index[tuple(src)][both])
        cols.append(index[tuple(dst)][both])
        w.append(np.full(both.sum(), grid.voxel * np.linalg.norm(off)))
    n = int(free.sum())
    graph = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n, n)).tocsr()
    ia = tuple(np.round((np.asarray(a) - grid.origin) / grid.voxel).astype(int))
    ib = tuple(np.round((np.asarray(b) - grid.origin) / grid.voxel).astype(int))
    dist = dijkstra(graph, directed=False, indices=index[ia])
    return float(dist[index[ib]])


CASES = [
    ("hall.toml", (1.0, 1.4, 1.2), (23.0, 11.0, 1.2)),
    ("hall.toml", (1.0, 6.0, 1.0), (23.0, 6.0, 2.0)),
    ("hall.toml", (8.6, 1.8, 0.4), (13.4, 10.2, 2.2)),
    ("mti.toml", (10.0, 10.0, 1.4), (15.0, 6.0, 1.4)),
    ("mti.toml", (5.0, 0.6, 1.0), (27.0, 16.0, 3.0)),
]


@pytest.mark.parametrize("room_file, start, goal", CASES)
def test_route_is_clear_and_near_shortest(room_file, start, goal):
    room = load_room(ROOMS / room_file)
    route = plan_route(room, start, goal, voxel=0.2, speed=1.5)
    np.testing.assert_allclose(route.waypoints[0], start)
    np.testing.assert_allclose(route.waypoints[-1], goal)
    _assert_clear(route, room)
    assert len(route.waypoints) <= 12
    shortest = _shortest_grid_length(lattice(room, 0.2), start, goal)
    assert route.length <= route.grid_length + 1e-9
    assert route.grid_length <= 1.05 * shortest + 1e-9
    assert route.length <= 1.10 * shortest
    np.testing.assert_allclose(route.leg_times * 1.5,
                               np.linalg.norm(np.diff(route.waypoints, axis=0), axis=1))
    assert route.total_time == pytest.approx(route.length / 1.5)


def test_unweighted_astar_is_the_shortest_lattice_path():
    room = load_room(ROOMS / "hall.toml")
    grid = lattice(room, 0.2)
    a, b = np.array([1.0, 1.4, 1.2]), np.array([23.0, 11.0, 1.2])
    ia, ib = (tuple(np.round((p - grid.origin) / 0.2).astype(int)) for p in (a, b))
    nodes = astar(grid, ia, ib, weight=1.0)
    assert nodes[0] == ia and nodes[-1] == ib
    length = path_length(grid.position(np.array(nodes)))
    assert length == pytest.approx(_shortest_grid_length(grid, a, b), abs=1e-9)


def test_fine_lattice_is_fast_enough():
    room = load_room(ROOMS / "hall.toml")
    t = time.perf_counter()
    route = plan_route(room, (0.5, 0.5, 0.5), (23.5, 11.5, 2.0), voxel=0.1)
    assert time.perf_counter() - t < 10.0
    _assert_clear(route, room)


def test_straight_line_when_clear():
    room = load_room(ROOMS / "mti.toml")
    route = plan_route(room, (2.0, 10.0, 1.5), (28.0, 10.2, 1.0))
    assert len(route.waypoints) == 2
    assert route.length == pytest.approx(np.hypot(26.0, np.hypot(0.2, 0.5)))


def _box(name, lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return Prism(name, tuple((lo + hi) / 2), tuple((hi - lo) / 2))


def test_errors():
    room = load_room(ROOMS / "hall.toml")
    with pytest.raises(RouteError, match="start .* inside prism 'column S1'"):
        plan_route(room, (3.1, 3.5, 1.0), (10, 6, 1))
    with pytest.raises(RouteError, match="goal .* inside prism 'reception desk' grown"):
        plan_route(room, (10, 6, 1), (21.0, 9.9, 1.0))  # within the 0.3 m clearance
    with pytest.raises(RouteError, match="flight band"):
        plan_route(room, (10, 6, 1), (12, 6, 2.6))
    with pytest.raises(RouteError, match="3 finite numbers"):
        plan_route(room, (10, 6), (12, 6, 1))
    with pytest.raises(RouteError, match="speed"):
        plan_route(room, (10, 6, 1), (12, 6, 1), speed=0)
    divided = RoomSpec(h_max=2.5, clearance=0.3, prisms=room.prisms + (
        _box("partition", [11.9, 0.0, 0.0], [12.1, 12.0, 2.8]),))
    t = time.perf_counter()
    with pytest.raises(RouteError, match="no route"):
        plan_route(divided, (2, 6, 1), (22, 6, 1), voxel=0.1)
    assert time.perf_counter() - t < 10.0


def test_segments_hit_touching_is_not_entering():
    lo, hi = np.array([[0.0, 0, 0]]), np.array([[1.0, 1, 1]])
    p0 = np.array([[-1.0, 0.5, 0.5], [-1, 1.0, 0.5], [-1, 1, 1], [0.5, 0.5, 0.5], [2, 2, 2]])
    p1 = np.array([[2.0, 0.5, 0.5], [2, 1.0, 0.5], [2, 1, 1], [0.5, 0.5, 0.5], [3, 3, 3]])
    assert segments_hit(p0, p1, lo, hi)[:, 0].tolist() == [True, False, False, True, False]


def test_cli_route(tmp_path, capsys):
    out = tmp_path / "route.toml"
    rc = main(["route", str(ROOMS / "hall.toml"), "--start", "1,1.4,1.2", "--goal", "23,11,1.2",
               "--speed", "2", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "waypoints" in text and "leg" in text
    data = tomllib.loads(out.read_text())["route"]
    assert len(data["tf_sched"]) == len(data["waypoints"]) - 1
    assert main(["route", str(ROOMS / "hall.toml"), "--start", "3,3.5,1", "--goal", "5,5,1"]) == 2
    assert "inside prism" in capsys.readouterr().err
