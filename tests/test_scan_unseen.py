"""Room models that never call unseen space free (issue 14): occluded synthetic scans.

The warehouse (two 8 m racks 3 m apart, a machine, a column) is scanned from one station in
its south-west corner and from two stations in opposite corners; the school hall (pillars,
lockers, a low table, a beam 0.5 m below the ceiling) from two. The clouds are small (1 deg
steps) so the default run stays fast.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jaxavoid.scan import ScanParams, box_iou, scan_to_room, synthetic
from jaxavoid.scan.cover import coverage_report
from jaxavoid.scan.occupancy import FREE
from jaxavoid.world.scenario import load_room

ROOMS = Path(__file__).resolve().parents[1] / "scenarios" / "rooms"
PARAMS = ScanParams(voxel=0.08)
ONE = [[1.5, 2.0, 1.5]]
TWO = [[2.0, 2.0, 1.5], [14.0, 10.5, 1.5]]
HALL = [[3.0, 3.0, 1.5], [11.0, 7.0, 1.5]]


def _boxes(prisms):
    return [(np.subtract(p.center, p.half), np.add(p.center, p.half)) for p in prisms]


def _fit(room_name, stations, step_deg=0.7, **overrides):
    truth = load_room(ROOMS / f"{room_name}.toml")
    scan = synthetic.terrestrial_scan(truth, stations, step_deg=step_deg, noise=0.003, seed=1)
    return truth, scan_to_room(scan.to_cloud(), PARAMS, **overrides)


@pytest.fixture(scope="module")
def warehouse_one():
    return _fit("warehouse", ONE)


@pytest.fixture(scope="module")
def warehouse_two():
    return _fit("warehouse", TWO)


@pytest.fixture(scope="module")
def hall_two():
    return _fit("school_hall", HALL)


def _inside_lo_hi(truth):
    lo, hi = synthetic.room_bounds(truth)
    return lo + [0.2, 0.2, 0.0], hi - [0.2, 0.2, 0.0]


def _modelled(truth, result):
    """The true boxes clipped to the model's room (a scan that never saw the far end of the
    room models it up to the edge of what it saw, and closes it there)."""
    lo, hi = result.interior
    lo, hi = lo - 0.2, hi + 0.2  # the walls' and edge slabs' thickness
    out = []
    for a, b in _boxes(truth.prisms):
        a, b = np.maximum(a, lo), np.minimum(b, hi)
        out.append((a, b) if np.all(b > a) else None)
    return out


@pytest.mark.parametrize("case", ["warehouse_one", "warehouse_two", "hall_two"])
def test_no_true_box_is_left_outside_the_prisms(case, request):
    truth, result = request.getfixturevalue(case)
    lo, hi = _inside_lo_hi(truth)
    clipped = _modelled(truth, result)
    names = [p.name for p, box in zip(truth.prisms, clipped, strict=True) if box is not None]
    report = coverage_report([b for b in clipped if b is not None],
                             _boxes(result.room.prisms), lo, hi)
    worst = {n: round(float(u), 4) for n, u in zip(names, report.uncovered, strict=True)
             if u > 0.02}
    assert not worst, f"true boxes more than 2 % outside the prisms: {worst}"
    assert len(names) == len(truth.prisms)  # these stations see to every wall


def test_two_stations_cover_little_free_space(warehouse_one, warehouse_two):
    truth, one = warehouse_one
    _, two = warehouse_two
    lo, hi = _inside_lo_hi(truth)
    f1 = coverage_report(_boxes(truth.prisms), _boxes(one.room.prisms), lo, hi)
    f2 = coverage_report(_boxes(truth.prisms), _boxes(two.room.prisms), lo, hi)
    assert f2.free_covered_fraction <= 0.15, f2.free_covered_fraction
    assert f2.free_covered_fraction < f1.free_covered_fraction


def test_unseen_space_is_written_as_unknown_prisms(warehouse_one):
    truth, result = warehouse_one
    kinds = [p.kind for p in result.room.prisms]
    assert kinds.count("unknown") > 0
    # the aisle between the racks, low down, is hidden from the corner station
    aisle = np.array([7.0, 6.5, 1.0])
    held = [p for p in result.room.prisms
            if np.all(np.abs(aisle - np.asarray(p.center)) <= np.asarray(p.half))]
    assert held, "the hidden aisle is inside no prism"
    assert result.occupancy.state[tuple(result.occupancy.index(aisle[None])[0])] != FREE
    # the open floor in front of the station was seen: no prism there
    front = np.array([5.0, 3.0, 1.0])
    assert not any(np.all(np.abs(front - np.asarray(p.center)) < np.asarray(p.half))
                   for p in result.room.prisms)
    assert all(p.fill is not None and 0.0 <= p.fill <= 1.0 for p in result.room.prisms)


def test_a_rack_seen_from_the_front_is_deep_not_a_slab(warehouse_one):
    truth, result = warehouse_one
    rack = next(p for p in truth.prisms if p.name == "rack A")
    objects = [p for p in result.room.prisms if p.kind == "object"]
    best = max(objects, key=lambda p: box_iou(_boxes([rack])[0], _boxes([p])[0]))
    assert 2 * best.half[1] >= 0.9, best


@pytest.mark.parametrize("case", ["warehouse_one", "warehouse_two", "hall_two"])
def test_walls_are_closed(case, request):
    _, result = request.getfixturevalue(case)
    boxes = _boxes(result.room.prisms)
    lo, hi = result.interior
    ring = []  # just outside the modelled room, where its walls or edge slabs must be
    for z in np.arange(0.3, result.room.h_max, 0.5):
        for x in np.arange(lo[0] - 0.1, hi[0] + 0.1, 0.1):
            ring += [[x, lo[1] - 0.1, z], [x, hi[1] + 0.1, z]]
        for y in np.arange(lo[1] - 0.1, hi[1] + 0.1, 0.1):
            ring += [[lo[0] - 0.1, y, z], [hi[0] + 0.1, y, z]]
    ring = np.array(ring)
    held = np.zeros(len(ring), bool)
    for blo, bhi in boxes:
        held |= np.all((ring >= blo - 0.05) & (ring <= bhi + 0.05), axis=1)
    assert held.all(), f"{(~held).sum()} of {len(ring)} points on the walls' line are free: " \
                       f"{ring[~held][:5].round(2).tolist()}"


def test_a_hanging_beam_keeps_its_true_extent(hall_two):
    truth, result = hall_two
    beam = _boxes([next(p for p in truth.prisms if p.kind == "beam")])[0]
    best = max(_boxes([p for p in result.room.prisms if p.kind == "object"]),
               key=lambda b: box_iou(beam, b))
    assert box_iou(beam, best) > 0.6
    assert best[0][2] > 3.2, "the beam became a column from the floor"
    assert best[1][2] > result.room.h_max + 0.2, "the beam was cut at the flight band"


def test_an_object_above_the_flight_band_is_kept():
    from jaxavoid.world.scenario import Prism, RoomSpec

    hall = load_room(ROOMS / "school_hall.toml")
    duct = Prism("duct", (3.0, 5.0, 3.85), (1.5, 0.2, 0.1))  # 3.75-3.95 m, above h_max 3.7
    truth = RoomSpec(hall.h_max, hall.clearance, hall.prisms + (duct,))
    scan = synthetic.terrestrial_scan(truth, HALL, step_deg=0.7, noise=0.003, seed=4)
    result = scan_to_room(scan.to_cloud(), PARAMS)
    box = _boxes([duct])[0]
    best = max(_boxes([p for p in result.room.prisms if p.kind == "object"]),
               key=lambda b: box_iou(box, b))
    assert box_iou(box, best) > 0.5 and best[0][2] > result.room.h_max


def test_the_room_file_round_trips_with_kinds_and_fill(warehouse_one, tmp_path):
    from jaxavoid.world.scenario import load_room as load, save_room

    _, result = warehouse_one
    save_room(result.room, tmp_path / "room.toml")
    back = load(tmp_path / "room.toml")
    assert [p.kind for p in back.prisms] == [p.kind for p in result.room.prisms]
    assert back.without_unknown().prisms == tuple(p for p in back.prisms
                                                  if p.kind != "unknown")


def test_without_origins_nothing_unseen_is_modelled():
    truth = load_room(ROOMS / "warehouse.toml")
    scan = synthetic.terrestrial_scan(truth, ONE, step_deg=1.0, noise=0.003, seed=1)
    result = scan_to_room(scan.points, PARAMS)
    assert result.occupancy is None
    assert all(p.kind != "unknown" for p in result.room.prisms)
    with_origin = scan_to_room(scan.points, PARAMS, origin=ONE[0])
    assert with_origin.occupancy is not None
    assert any(p.kind == "unknown" for p in with_origin.room.prisms)


PUMP = Path(__file__).resolve().parent / "data" / "e57" / "pumpAVisualReferenceImage.e57"


def test_the_pump_e57_scan_reads_directly_and_its_pipe_is_inside_prisms(tmp_path, capsys):
    from jaxavoid.cli import main
    from jaxavoid.world.route import plan_route

    out, fig = tmp_path / "pump.toml", tmp_path / "pump.png"
    assert main(["scan", str(PUMP), "--h-max", "3.6", "--out", str(out),
                 "--figure", str(fig)]) == 0
    printed = capsys.readouterr().out
    assert "unknown" in printed and "warning" not in printed  # the E57 file holds the pose
    assert sum(p.kind == "unknown" for p in load_room(out).prisms) > 0
    assert fig.stat().st_size > 10000
    result = scan_to_room(PUMP, h_max=3.6)
    room = result.room  # the points and the prisms of one fit
    pipe = result.points[result.points[:, 2] > 2.9]  # the arching pipe over the pump
    held = np.zeros(len(pipe), bool)
    for lo, hi in _boxes([p for p in room.prisms if p.kind != "unknown"]):
        held |= np.all((pipe >= lo - 1e-6) & (pipe <= hi + 1e-6), axis=1)
    assert held.all(), f"{(~held).sum()} pipe points outside every object prism"
    # from one station the pump room is almost all unseen: route in the model with unseen
    # space taken as free, between the two observed-free points farthest apart; the route
    # keeps the clearance from every pipe point
    seen = room.without_unknown()
    start, goal = _far_pair(result.occupancy, seen)
    route = plan_route(seen, start, goal, voxel=0.1)
    w = np.asarray(route.waypoints)
    path = np.concatenate([w[i] + np.linspace(0, 1, 50)[:, None] * (w[i + 1] - w[i])
                           for i in range(len(w) - 1)])
    gap = np.linalg.norm(path[:, None] - pipe[None], axis=2).min()
    assert gap >= seen.clearance


def _far_pair(occ, room):
    """The two observed-free voxel centres farthest apart, clear of every prism by the
    clearance and a voxel, inside the flight band."""
    cells = occ.centers(occ.state == FREE)
    cells = cells[(cells[:, 2] > 0.4) & (cells[:, 2] < room.h_max - 0.2)]
    lo, hi = synthetic.room_bounds(room)  # the planning volume
    cells = cells[np.all((cells[:, :2] > lo[:2] + 0.2) & (cells[:, :2] < hi[:2] - 0.2), axis=1)]
    for lo, hi in _boxes(room.prisms):
        cells = cells[~np.all((cells > lo - room.clearance - 0.1)
                              & (cells < hi + room.clearance + 0.1), axis=1)]
    cells = cells[:: max(len(cells) // 1000, 1)]
    far = np.linalg.norm(cells[:, None] - cells[None], axis=2)
    i, j = np.unravel_index(np.argmax(far), far.shape)
    return cells[i], cells[j]


def test_a_las_scan_with_an_origin_becomes_the_expected_room(tmp_path):
    import laspy

    truth = load_room(ROOMS / "school_hall.toml")
    scan = synthetic.terrestrial_scan(truth, HALL[:1], step_deg=0.8, noise=0.003, seed=2)
    header = laspy.LasHeader(point_format=3, version="1.4")
    header.scales, header.offsets = [0.001] * 3, [0.0] * 3
    data = laspy.LasData(header)
    data.x, data.y, data.z = scan.points.T
    data.write(tmp_path / "hall.las")
    result = scan_to_room(tmp_path / "hall.las", PARAMS, origin=HALL[0])
    assert result.occupancy is not None
    found = _boxes([p for p in result.room.prisms if p.kind == "object"])
    for name in ("pillar west", "lockers", "low table"):
        box = _boxes([next(p for p in truth.prisms if p.name == name)])[0]
        assert max(box_iou(box, f) for f in found) > 0.5, name


def test_an_arch_is_split_into_boxes_that_leave_its_opening_free():
    from jaxavoid.world.scenario import Prism, RoomSpec

    walls = [p for p in load_room(ROOMS / "school_hall.toml").prisms if p.kind == "wall"]
    arch = [Prism("leg west", (6.15, 5.0, 1.25), (0.15, 0.25, 1.25)),
            Prism("leg east", (7.85, 5.0, 1.25), (0.15, 0.25, 1.25)),
            Prism("lintel", (7.0, 5.0, 2.65), (1.0, 0.25, 0.15))]
    truth = RoomSpec(3.7, 0.3, tuple(walls + arch))
    scan = synthetic.terrestrial_scan(truth, [[7.0, 2.0, 1.5], [7.0, 8.0, 1.5]], step_deg=0.6,
                                      noise=0.003, seed=3)
    result = scan_to_room(scan.to_cloud(), PARAMS)
    objects = [p for p in result.room.prisms if p.kind == "object"]
    assert len(objects) >= 3
    opening = np.array([7.0, 5.0, 1.2])  # under the lintel, between the legs
    assert not any(np.all(np.abs(opening - np.asarray(p.center)) < np.asarray(p.half))
                   for p in result.room.prisms)
    pts = scan.points[scan.labels >= len(walls)]
    held = np.zeros(len(pts), bool)
    for lo, hi in _boxes(objects):
        held |= np.all((pts >= lo - 0.02) & (pts <= hi + 0.02), axis=1)
    assert held.mean() > 0.999


@pytest.mark.parametrize("seed", range(3))
def test_a_rotated_scan_with_its_stations_is_levelled_the_right_way_up(seed):
    from scipy.spatial.transform import Rotation

    from jaxavoid.scan import Cloud

    truth = load_room(ROOMS / "school_hall.toml")
    scan = synthetic.terrestrial_scan(truth, HALL, step_deg=1.0, noise=0.003, seed=seed)
    turn = Rotation.random(random_state=seed + 10).as_matrix()
    cloud = Cloud(scan.points @ turn.T + [5.0, -3.0, 2.0], scan.station,
                  scan.stations @ turn.T + [5.0, -3.0, 2.0])
    result = scan_to_room(cloud, PARAMS)
    assert result.up @ (turn @ [0.0, 0.0, 1.0]) > np.cos(np.deg2rad(2.0))
    assert abs(result.room.h_max - truth.h_max) < 0.05
