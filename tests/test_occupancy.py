"""Free / occupied / unknown space from sensor rays (jaxavoid.scan.occupancy), boxes over voxel
masks and the coverage of true boxes by prisms (jaxavoid.scan.cover).

The scanned room is a small warehouse built here: 12 x 10 m, four 0.2 m walls, a 4 m ceiling
and two parallel racks (6 m long, 0.8 m deep, 2.5 m tall) 2.5 m apart, scanned from a station
in front of the first rack (and, for some tests, a second one behind the second rack).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from jaxavoid.errors import ScanError
from jaxavoid.scan import cover, synthetic
from jaxavoid.scan.cover import cover_voxels, coverage_report
from jaxavoid.scan.occupancy import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    Occupancy,
    classify,
    cover_boxes,
    grow_box,
    thin_rays,
)
from jaxavoid.world.scenario import Prism, RoomSpec

VOXEL = 0.1
LO, HI = np.array([-0.45, -0.45, -0.05]), np.array([12.45, 10.45, 4.15])
"""Grid of the warehouse tests: its voxel planes lie 5 cm off the room's faces."""
FRONT, BACK = (6.0, 2.0, 1.5), (6.0, 9.2, 1.5)
RACK1, RACK2 = ((3.0, 4.0, 0.0), (9.0, 4.8, 2.5)), ((3.0, 7.3, 0.0), (9.0, 8.1, 2.5))


def _prism(name, lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return Prism(name, tuple((lo + hi) / 2), tuple((hi - lo) / 2))


def _warehouse() -> RoomSpec:
    walls = [((-0.2, -0.2, 0), (12.2, 0, 4)), ((-0.2, 10, 0), (12.2, 10.2, 4)),
             ((-0.2, 0, 0), (0, 10, 4)), ((12, 0, 0), (12.2, 10, 4))]
    prisms = [_prism(f"wall {k}", lo, hi) for k, (lo, hi) in enumerate(walls)]
    prisms += [_prism("rack 1", *RACK1), _prism("rack 2", *RACK2)]
    return RoomSpec(h_max=3.5, clearance=0.5, prisms=tuple(prisms))


@pytest.fixture(scope="module")
def scans():
    room = _warehouse()
    return room, [synthetic.terrestrial_scan(room, [s], step_deg=1.0, seed=k)
                  for k, s in enumerate((FRONT, BACK))]


@pytest.fixture(scope="module")
def front(scans):
    _, (a, _) = scans
    return classify(a.points, a.stations[0], LO, HI, VOXEL)


def _region(occ: Occupancy, lo, hi) -> np.ndarray:
    """Bool mask of the voxels whose centre lies strictly inside the box ``lo``..``hi``."""
    c = occ.centers(np.ones(occ.state.shape, bool)).reshape(*occ.state.shape, 3)
    return np.all((c > np.asarray(lo)) & (c < np.asarray(hi)), axis=-1)


def _fraction(occ, state, lo, hi):
    region = _region(occ, lo, hi)
    assert region.any()
    return float(np.mean(occ.state[region] == state))


# ---------------------------------------------------------------- classify


def test_grid_covers_the_bounds(front):
    assert front.state.dtype == np.uint8
    assert front.shape == (129, 109, 42)
    lo, hi = front.bounds()
    np.testing.assert_allclose(lo, LO)
    assert np.all(hi >= HI - 1e-9) and np.all(hi < HI + VOXEL)
    assert set(np.unique(front.state)) <= {UNKNOWN, FREE, OCCUPIED}


def test_hidden_aisle_is_unknown(front):
    # between the racks, below the line of sight over the first rack
    assert _fraction(front, UNKNOWN, (3.5, 5.0, 0.1), (8.5, 7.1, 2.0)) == 1.0


def test_open_floor_in_front_is_free(front):
    # the cone under the station (below its lowest elevation, -60 deg) is unseen
    assert _fraction(front, FREE, (1.0, 2.9, 0.2), (11.0, 3.8, 3.6)) == 1.0
    assert _fraction(front, FREE, (0.3, 0.3, 0.2), (11.7, 3.8, 3.6)) > 0.99


def test_visible_rack_face_is_occupied(front):
    assert _fraction(front, OCCUPIED, (3.3, 3.95, 0.2), (8.7, 4.05, 2.4)) == 1.0


def test_no_voxel_inside_a_true_box_is_free(scans, front):
    room, (a, b) = scans
    both = classify(np.vstack([a.points, b.points]),
                    np.repeat([FRONT, BACK], [len(a.points), len(b.points)], axis=0), LO, HI,
                    VOXEL)
    for occ in (front, both):
        for p in room.prisms:
            c, h = np.asarray(p.center), np.asarray(p.half)
            inner = _region(occ, c - h + VOXEL, c + h - VOXEL)
            assert not np.any(occ.state[inner] == FREE), p.name
        # rays hit the walls: the space behind them stays unknown
        outside = ~_region(occ, (-0.2, -0.2, -1), (12.2, 10.2, 5))
        assert not np.any(occ.state[outside] == FREE)


def test_second_station_shrinks_the_unknown(scans, front):
    _, (a, b) = scans
    both = classify(np.vstack([a.points, b.points]),
                    np.repeat([FRONT, BACK], [len(a.points), len(b.points)], axis=0), LO, HI,
                    VOXEL)
    assert both.volume(UNKNOWN) < 0.8 * front.volume(UNKNOWN)
    # the free space of each station is free in both (occupied may win where the other hit)
    assert np.all(both.state[front.state == FREE] != UNKNOWN)
    # behind the second rack, above the back station: unknown from the front, free from the back
    behind = (3.5, 8.3, 1.6), (8.5, 9.8, 2.4)
    assert _fraction(front, UNKNOWN, *behind) > 0.9
    assert _fraction(both, FREE, *behind) == 1.0


def test_traversal_is_exact_on_random_rays():
    """Every voxel a densely sampled segment visits is marked, and no other."""
    rng = np.random.default_rng(1)
    lo, hi, voxel, margin = np.zeros(3), np.array([3.0, 2.5, 2.0]), 0.25, 0.3
    origins, points = rng.uniform(-1, 4, (150, 3)), rng.uniform(-0.5, 3.5, (150, 3))
    occ = classify(points, origins, lo, hi, voxel, hit_margin=margin)
    ref = np.zeros(occ.shape, bool)
    for o, p in zip(origins, points, strict=True):
        end = 1 - margin / np.linalg.norm(p - o)
        if end > 0:
            x = o + np.linspace(0, end, 40001)[:, None] * (p - o)
            idx = occ.index(x)
            idx = idx[np.all((idx >= 0) & (idx < occ.shape), axis=1)]
            ref[tuple(idx.T)] = True
    hit = np.zeros(occ.shape, bool)
    idx = occ.index(points)
    hit[tuple(idx[np.all((idx >= 0) & (idx < occ.shape), axis=1)].T)] = True
    np.testing.assert_array_equal(occ.state == OCCUPIED, hit)
    np.testing.assert_array_equal(occ.state == FREE, ref & ~hit)


def test_hit_margin_keeps_the_space_before_the_hit_unseen():
    o, p = np.array([0.05, 0.05, 0.05]), np.array([[0.95, 0.05, 0.05]])
    lo, hi = np.zeros(3), np.array([1.0, 0.1, 0.1])
    line = classify(p, o, lo, hi, 0.1, hit_margin=0.22).state[:, 0, 0]
    assert line.tolist() == [FREE] * 8 + [UNKNOWN, OCCUPIED]
    line = classify(p, o, lo, hi, 0.1, hit_margin=0.0).state[:, 0, 0]
    assert line.tolist() == [FREE] * 9 + [OCCUPIED]
    # a station off the grid: the ray is clipped to it
    far = classify(p, (-5.0, 0.05, 0.05), lo, hi, 0.1).state[:, 0, 0]
    assert far.tolist() == [FREE] * 9 + [OCCUPIED]  # the default margin is one voxel


def test_deterministic_and_max_rays(scans):
    _, (a, _) = scans
    one = classify(a.points, FRONT, LO, HI, 0.2, max_rays=5000, seed=3)
    again = classify(a.points, FRONT, LO, HI, 0.2, max_rays=5000, seed=3)
    other = classify(a.points, FRONT, LO, HI, 0.2, max_rays=5000, seed=4)
    full = classify(a.points, FRONT, LO, HI, 0.2)
    np.testing.assert_array_equal(one.state, again.state)
    assert not np.array_equal(one.state, other.state)
    # every point still marks its voxel; fewer rays free less
    np.testing.assert_array_equal(one.state == OCCUPIED, full.state == OCCUPIED)
    assert one.count(FREE) < full.count(FREE)
    assert np.all(full.state[one.state == FREE] == FREE)


def test_thin_rays_keep_one_ray_per_voxel_and_station(scans, front):
    _, (a, b) = scans
    pts = np.vstack([a.points, b.points])
    station = np.repeat([0, 1], [len(a.points), len(b.points)])
    first = thin_rays(pts, station, LO, VOXEL)
    key = np.column_stack([station, np.floor((pts - LO) / VOXEL).astype(np.int64)])
    np.testing.assert_array_equal(first, np.sort(np.unique(key, axis=0, return_index=True)[1]))
    assert len(first) < 0.6 * len(pts)
    one = first[first < len(a.points)]
    thin = classify(a.points[one], FRONT, LO, HI, VOXEL)
    np.testing.assert_array_equal(thin.state == OCCUPIED, front.state == OCCUPIED)
    assert thin.volume(FREE) > 0.99 * front.volume(FREE)


def test_lookup_and_helpers(front):
    got = front.lookup([[6.0, 3.0, 1.0], [6.0, 6.0, 1.0], [6.0, 4.0, 1.0], [50.0, 0, 0]])
    assert got.tolist() == [FREE, UNKNOWN, OCCUPIED, UNKNOWN]
    assert front.volume(FREE) == pytest.approx(front.count(FREE) * VOXEL**3)
    mask = np.zeros(front.shape, bool)
    mask[0, 0, 0] = mask[2, 1, 3] = True
    np.testing.assert_allclose(front.centers(mask), LO + VOXEL * np.array([[0.5, 0.5, 0.5],
                                                                           [2.5, 1.5, 3.5]]))


# ---------------------------------------------------------------- cover_boxes


def _paint(boxes, shape):
    count = np.zeros(shape, int)
    for lo, hi in boxes:
        count[tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))] += 1
    return count


@settings(max_examples=60, deadline=None)
@given(st.tuples(*[st.integers(1, 5)] * 3).flatmap(
    lambda s: st.lists(st.booleans(), min_size=int(np.prod(s)), max_size=int(np.prod(s)))
    .map(lambda v: np.reshape(v, s))))
def test_cover_voxels_is_exact_on_random_masks(mask):
    boxes = cover_voxels(mask)
    assert boxes.shape[1:] == (2, 3)
    assert np.all(boxes[:, 1] > boxes[:, 0])
    count = _paint(boxes, mask.shape)
    np.testing.assert_array_equal(count, mask.astype(int))  # covered once, nothing else


def test_cover_boxes_in_metres():
    mask = np.zeros((6, 5, 4), bool)
    mask[1:4, 2:5, 0:3] = True
    origin = np.array([1.0, -2.0, 0.5])
    (box,) = cover_boxes(mask, origin, 0.2)
    np.testing.assert_allclose(box[0], origin + 0.2 * np.array([1, 2, 0]))
    np.testing.assert_allclose(box[1], origin + 0.2 * np.array([4, 5, 3]))
    assert cover_boxes(np.zeros((3, 3, 3), bool), origin, 0.2) == []


@pytest.mark.parametrize("plane", [(0, 1), (1, 0), (0, 2), (2, 0), (1, 2), (2, 1)])
def test_an_l_shape_takes_two_boxes(plane):
    a, b = plane
    mask = np.zeros((6, 6, 6), bool)
    long, short = [slice(None)] * 3, [slice(None)] * 3
    long[a], long[b] = slice(0, 5), slice(0, 2)
    short[a], short[b] = slice(0, 2), slice(0, 4)
    mask[tuple(long)] = mask[tuple(short)] = True
    boxes = cover_voxels(mask)
    assert len(boxes) == 2
    np.testing.assert_array_equal(_paint(boxes, mask.shape), mask)


def test_speckled_mask_is_covered_exactly():
    mask = np.random.default_rng(0).random((40, 30, 20)) < 0.3
    block = np.zeros_like(mask)
    block[5:25, 3:20, 2:15] = True
    mask |= block
    boxes = cover_voxels(mask)
    np.testing.assert_array_equal(_paint(boxes, mask.shape), mask)
    assert len(boxes) < (mask & ~block).sum()


# ---------------------------------------------------------------- grow_box


def _crate_grid():
    """FREE everywhere but a 0.5 x 1.0 x 0.8 m box (unknown, front face occupied)."""
    state = np.full((20, 30, 12), FREE, np.uint8)
    state[5:10, 10:20, 0:8] = UNKNOWN
    state[5:10, 10, 0:8] = OCCUPIED
    return Occupancy(state, np.array([-1.0, -1.0, 0.0]), 0.1)


def test_grow_box_reaches_the_true_depth():
    occ = _crate_grid()
    lo, hi = grow_box(occ, (-0.5, 0.0, 0.0), (0.0, 0.08, 0.8), max_depth=2.0)
    np.testing.assert_allclose(lo, [-0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(hi, [0.0, 1.0, 0.8], atol=1e-12)  # 0.08 grew to the back


def test_grow_box_is_bounded_by_depth_and_grid():
    occ = _crate_grid()
    lo, hi = grow_box(occ, (-0.5, 0.0, 0.0), (0.0, 0.08, 0.8), max_depth=0.3)
    np.testing.assert_allclose(hi, [0.0, 0.4, 0.8], atol=1e-12)
    np.testing.assert_allclose(lo, [-0.5, 0.0, 0.0], atol=1e-12)
    state = occ.state.copy()
    state[:] = UNKNOWN
    lo, hi = grow_box(Occupancy(state, occ.origin, occ.voxel), (-0.5, 0.0, 0.0),
                      (0.0, 0.08, 0.8), max_depth=100.0)
    np.testing.assert_allclose(lo, occ.bounds()[0])
    np.testing.assert_allclose(hi, occ.bounds()[1])
    lo, hi = grow_box(occ, (-0.5, 0.0, 0.0), (0.0, 0.08, 0.8), max_depth=0.0)
    np.testing.assert_allclose(hi, [0.0, 0.08, 0.8])


def test_grow_box_stops_at_free_voxels():
    occ = _crate_grid()
    occ.state[9, 15, 7] = FREE  # one free voxel in the slab at y = 0.5 m
    lo, hi = grow_box(occ, (-0.5, 0.0, 0.0), (0.0, 0.08, 0.8), max_depth=2.0)
    np.testing.assert_allclose(hi, [0.0, 0.5, 0.8], atol=1e-12)


def test_grow_box_on_a_scanned_crate():
    """A crate taller than the station, seen from the front only, grows to its back face,
    which the second station saw free space behind."""
    crate = ((3.5, 4.0, 0.0), (4.5, 5.0, 2.0))
    room = RoomSpec(h_max=3.5, clearance=0.5, prisms=(_prism("crate", *crate),
                    _prism("wall", (0, 9, 0), (8, 9.2, 4))))
    stations = [(4.0, 1.5, 1.5), (7.0, 7.5, 1.5)]
    scans = [synthetic.terrestrial_scan(room, [s], step_deg=1.0, seed=k)
             for k, s in enumerate(stations)]
    pts = np.vstack([s.points for s in scans])
    origins = np.repeat(stations, [len(s.points) for s in scans], axis=0)
    occ = classify(pts, origins, (-1.05, -1.05, -0.05), (9.05, 9.25, 4.1), VOXEL)
    seen = scans[0].points[scans[0].labels == 0]  # the crate's front face only
    assert np.ptp(seen[:, 1]) < 0.05
    lo, hi = grow_box(occ, seen.min(axis=0) - [0, 0.02, 0], seen.max(axis=0) + [0, 0.02, 0],
                      max_depth=3.0)
    np.testing.assert_allclose(lo, crate[0], atol=VOXEL + 0.02)
    np.testing.assert_allclose(hi, crate[1], atol=VOXEL + 0.02)


# ---------------------------------------------------------------- coverage_report


def test_coverage_report_exact_numbers():
    true = [((0, 0, 0), (1, 1, 1)), ((1.5, 0, 0), (2, 2, 1))]
    prisms = [((0, 0, 0), (0.5, 1, 1)), ((0, 0, 0), (0.5, 1, 1)),  # twice: counted once
              ((1.0, 0, 0), (1.5, 2, 1)),                           # 1 m^3 of free space
              ((1.5, 0, 0), (2, 1, 0.5)), ((5, 5, 5), (6, 6, 6)),   # outside the room
              ((0.5, 0, 0), (0.5, 1, 1))]                           # flat: covers nothing
    rep = coverage_report(true, prisms, (0, 0, 0), (2, 2, 2))
    assert rep.exact
    np.testing.assert_allclose(rep.uncovered, [0.5, 0.75])
    np.testing.assert_allclose(rep.true_volume, [1.0, 1.0])
    assert rep.free_volume == pytest.approx(6.0)
    assert rep.free_covered_volume == pytest.approx(1.0)
    assert rep.free_covered_fraction == pytest.approx(1 / 6)
    assert rep.worst_uncovered == pytest.approx(0.75)
    empty = coverage_report([], [], (0, 0, 0), (1, 1, 1))
    assert empty.uncovered.shape == (0,) and empty.worst_uncovered == 0.0
    assert empty.free_volume == pytest.approx(1.0) and empty.free_covered_fraction == 0.0


def test_coverage_report_snaps_to_cells_when_the_grid_is_large(monkeypatch):
    monkeypatch.setattr(cover, "MAX_CELLS", 1)
    rep = coverage_report([((0, 0, 0), (1, 1, 1))], [((0.01, 0, 0), (0.52, 1, 1))],
                          (0, 0, 0), (2, 2, 2), cell=0.05)
    assert not rep.exact
    np.testing.assert_allclose(rep.uncovered, [0.5])
    assert rep.free_volume == pytest.approx(7.0)


# ---------------------------------------------------------------- input errors


PTS = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0]])


@pytest.mark.parametrize("call, field", [
    (lambda: classify(np.zeros((3, 2)), (0, 0, 0), (0, 0, 0), (1, 1, 1), 0.1), "points"),
    (lambda: classify([[0, 0, np.nan]], (0, 0, 0), (0, 0, 0), (1, 1, 1), 0.1), "points[0]"),
    (lambda: classify(PTS, np.zeros((3, 3)), (0, 0, 0), (3, 3, 3), 0.1), "origins"),
    (lambda: classify(PTS, (0, np.inf, 0), (0, 0, 0), (3, 3, 3), 0.1), "origins"),
    (lambda: classify(PTS, (0, 0, 0), (0, 0), (3, 3, 3), 0.1), "lo"),
    (lambda: classify(PTS, (0, 0, 0), (0, 0, 0), (3, 0, 3), 0.1), "hi"),
    (lambda: classify(PTS, (0, 0, 0), (0, 0, 0), (3, 3, 3), 0.0), "voxel"),
    (lambda: classify(PTS, (0, 0, 0), (0, 0, 0), (3, 3, 3), float("nan")), "voxel"),
    (lambda: classify(PTS, (0, 0, 0), (0, 0, 0), (300, 300, 300), 0.01), "voxel"),
    (lambda: classify(PTS, (0, 0, 0), (0, 0, 0), (3, 3, 3), 0.1, hit_margin=-1), "hit_margin"),
    (lambda: classify(PTS, (0, 0, 0), (0, 0, 0), (3, 3, 3), 0.1, max_rays=0), "max_rays"),
    (lambda: classify(PTS, (0, 0, 0), (0, 0, 0), (3, 3, 3), 0.1, max_rays=2.5), "max_rays"),
    (lambda: thin_rays(PTS, [0, 1, 2], (0, 0, 0), 0.1), "station"),
    (lambda: thin_rays(PTS, [0.0, 1.0], (0, 0, 0), 0.1), "station"),
    (lambda: thin_rays(PTS, [0, 1], (0, 0, 0), 0), "voxel"),
    (lambda: grow_box(_crate_grid(), (0, 0, 0), (0, 1, 1), max_depth=1), "hi"),
    (lambda: grow_box(_crate_grid(), (0, 0, 0), (1, 1, 1), max_depth=-1), "max_depth"),
    (lambda: cover_boxes(np.zeros((3, 3)), (0, 0, 0), 0.1), "mask"),
    (lambda: cover_boxes(np.zeros((3, 3, 3)), (0, 0), 0.1), "origin"),
    (lambda: cover_boxes(np.zeros((3, 3, 3)), (0, 0, 0), -0.1), "voxel"),
    (lambda: coverage_report([((0, 0, 0), (1, 0, 1))], [], (0, 0, 0), (1, 1, 1)),
     "true_boxes[0]"),
    (lambda: coverage_report([], [((0, 0, 0),)], (0, 0, 0), (1, 1, 1)), "prisms[0]"),
    (lambda: coverage_report([], [((0, 0, 0), (1, -1, 1))], (0, 0, 0), (1, 1, 1)), "prisms[0]"),
    (lambda: coverage_report([], [(0, "a")], (0, 0, 0), (1, 1, 1)), "prisms[0]"),
    (lambda: coverage_report([], [], (0, 0, 0), (1, 1, 0)), "hi"),
    (lambda: coverage_report([], [], (0, 0), (1, 1, 1)), "lo"),
    (lambda: coverage_report([], [], (0, 0, 0), (1, 1, 1), cell=0), "cell"),
])
def test_bad_input_names_the_field(call, field):
    with pytest.raises(ScanError) as err:
        call()
    assert str(err.value).startswith(f"{field} = ")
