"""Scan to room (jaxavoid.scan), synthetic scans (jaxavoid.synthetic), detection (jaxavoid.detect).

Acceptance on the scenario rooms: every true prism whose top is above FLIGHT_Z (0.5 m, below
the lowest flight altitude of the scenarios; the hall's 0.45 m benches are below it) is
recovered with IoU >= 0.8, h_max within 5 cm and no spurious prism above 0.1 m^3.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from jaxavoid.cli import main
from jaxavoid.errors import ScanError
from jaxavoid.scan import (
    FLOOR,
    box_iou,
    is_organized,
    read_cloud,
    scan_to_room,
    synthetic,
    write_cloud,
)
from jaxavoid.scan.detect import detect_obstacles, unexplained
from jaxavoid.world.scenario import Prism, RoomSpec, load_room

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ROOT / "scenarios" / "rooms"
SCANS = ROOT / "scenarios" / "scans"
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
FLIGHT_Z = 0.5
"""Prisms whose top is above this height (m) must be recovered."""

needs_real = pytest.mark.skipif(
    not (REAL / "office1.pcd").is_file(),
    reason=f"real depth-camera frames not found at {REAL} (../shared/data/real beside the "
    "checkout)",
)


def _box(prism):
    c, h = np.asarray(prism.center), np.asarray(prism.half)
    return c - h, c + h


def _prism(name, lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return Prism(name, tuple((lo + hi) / 2), tuple((hi - lo) / 2))


def _check_room(truth: RoomSpec, boxes, h_max):
    """IoU of each true prism with its best match; spurious boxes; h_max error."""
    ious, matched = {}, set()
    for p in truth.prisms:
        scores = [box_iou(_box(p), b) for b in boxes]
        k = int(np.argmax(scores))
        ious[p.name] = scores[k]
        if scores[k] > 0.3:
            matched.add(k)
    for p in truth.prisms:
        if _box(p)[1][2] > FLIGHT_Z:
            assert ious[p.name] >= 0.8, (p.name, ious)
    spurious = [np.prod(b[1] - b[0]) for k, b in enumerate(boxes) if k not in matched]
    assert all(v <= 0.1 for v in spurious), spurious
    assert abs(h_max - truth.h_max) <= 0.05
    return ious


# ---------------------------------------------------------------- reading


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz"])
def test_write_read_round_trip(tmp_path, suffix):
    pts = np.random.default_rng(0).uniform(-5, 5, (500, 3))
    path = tmp_path / f"cloud{suffix}"
    write_cloud(pts, path)
    back = read_cloud(path)
    assert back.shape == pts.shape
    np.testing.assert_allclose(back, pts, atol=1e-5)


def test_read_drops_nan(tmp_path):
    pts = np.random.default_rng(1).uniform(0, 1, (50, 3))
    path = tmp_path / "c.xyz"
    text = "\n".join(" ".join(f"{v:.6f}" for v in p) for p in pts) + "\nnan nan nan\n"
    path.write_text(text)
    assert read_cloud(path).shape == (50, 3)


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("empty.ply", b"", "empty"),
        ("bad.ply", b"this is not a ply file at all", "corrupt"),
        ("bad.pcd", b"\x00\x01garbage", "PCD"),
        ("bad.xyz", b"1 2 3\n4 5 6\nfoo bar baz\n", "corrupt XYZ"),
        ("cloud.las", b"LASF", "unknown point cloud format"),
        ("noext", b"1 2 3", "unknown point cloud format"),
    ],
)
def test_read_errors(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ScanError, match=message):
        read_cloud(path)


def test_read_truncated_pcd(tmp_path):
    if not (REAL / "office1.pcd").is_file():
        pytest.skip(f"real frames not found at {REAL}")
    path = tmp_path / "cut.pcd"
    path.write_bytes((REAL / "office1.pcd").read_bytes()[:5000])
    with pytest.raises(ScanError, match="corrupt"):
        read_cloud(path)


_PLY_HEAD = ("ply\nformat {fmt} 1.0\nelement vertex 50\nproperty float x\nproperty float y\n"
             "property float z\nend_header\n")


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian"])
@pytest.mark.parametrize("keep", [0, 20, 49])
def test_a_truncated_ply_is_refused_not_filled(tmp_path, fmt, keep):
    pts = np.random.default_rng(0).uniform(0, 5, (50, 3)).astype(np.float32)
    body = ("\n".join(" ".join(f"{v:.4f}" for v in p) for p in pts[:keep]) + "\n").encode() \
        if fmt == "ascii" else pts[:keep].tobytes()
    path = tmp_path / "cut.ply"
    path.write_bytes(_PLY_HEAD.format(fmt=fmt).encode() + (body if keep else b""))
    with pytest.raises(ScanError, match="truncated PLY file .*declares 50 points"):
        read_cloud(path)
    full = pts.tobytes() if fmt != "ascii" else ("\n".join(
        " ".join(f"{v:.4f}" for v in p) for p in pts) + "\n").encode()
    path.write_bytes(_PLY_HEAD.format(fmt=fmt).encode() + full)
    np.testing.assert_allclose(read_cloud(path), pts, atol=1e-4)


def test_a_pcd_header_without_points_is_refused(tmp_path):
    path = tmp_path / "head.pcd"
    path.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                    "WIDTH 30\nHEIGHT 1\nPOINTS 30\nDATA ascii\n")
    with pytest.raises(ScanError, match="truncated PCD file .*declares 30 points, .* holds 0"):
        read_cloud(path)


def test_read_missing_file(tmp_path):
    with pytest.raises(ScanError, match="not found"):
        read_cloud(tmp_path / "none.ply")


def test_scan_errors_without_floor_or_ceiling():
    rng = np.random.default_rng(2)
    wall = np.column_stack([rng.uniform(0, 5, 4000), np.zeros(4000), rng.uniform(0, 3, 4000)])
    with pytest.raises(ScanError, match="no floor"):
        scan_to_room(wall, up="z")
    floor = np.column_stack([rng.uniform(0, 5, 8000), rng.uniform(0, 5, 8000), np.zeros(8000)])
    with pytest.raises(ScanError, match="no ceiling"):
        scan_to_room(floor)
    assert scan_to_room(floor, h_max=2.0).room.h_max == 2.0
    with pytest.raises(ScanError, match="up"):
        scan_to_room(floor, up="sideways")


# ---------------------------------------------------------------- synthetic scanner


def _small_room():
    return RoomSpec(h_max=2.3, clearance=0.3, prisms=(
        _prism("wall s", [-0.2, -0.2, 0], [6.2, 0, 2.6]),
        _prism("wall n", [-0.2, 5, 0], [6.2, 5.2, 2.6]),
        _prism("wall w", [-0.2, 0, 0], [0, 5, 2.6]),
        _prism("wall e", [6, 0, 0], [6.2, 5, 2.6]),
        _prism("counter a", [1, 1, 0], [3, 1.6, 0.9]),
        _prism("counter b", [1, 1.6, 0], [1.6, 3.5, 0.9]),
        _prism("table", [4, 3, 0], [5, 4, 0.75]),
    ))


def test_terrestrial_scan_hits_surfaces_with_noise_and_occlusion():
    room = RoomSpec(h_max=2.2, clearance=0.3, prisms=(
        _prism("front", [2, -0.5, 0], [2.5, 0.5, 2]),
        _prism("hidden", [4, -0.2, 0], [4.4, 0.2, 1]),  # in the shadow of "front"
        _prism("side", [0, 3, 0], [1, 3.5, 1]),
    ))
    scan = synthetic.terrestrial_scan(room, [[0, 0, 1.0]], step_deg=0.5, noise=0.002)
    assert scan.points.shape[1] == 3 and scan.labels.shape == (len(scan.points),)
    labels = set(np.unique(scan.labels).tolist())
    assert {0, 2, synthetic.FLOOR, synthetic.CEILING} <= labels
    assert 1 not in labels  # occluded
    ceiling = scan.points[scan.labels == synthetic.CEILING, 2]
    assert abs(np.mean(ceiling) - 2.5) < 1e-3 and 0.001 < np.std(ceiling) < 0.004
    floor = scan.points[scan.labels == synthetic.FLOOR]
    assert np.all(np.abs(floor[:, 2]) < 0.02)


def test_mobile_scan_and_station_checks():
    room = _small_room()
    path = [[0.5, 0.5, 1.2], [5.5, 0.5, 1.2], [5.5, 4.5, 1.2]]
    scan = synthetic.mobile_scan(room, path, spacing=1.0, rays_per_station=2000, noise=0.01)
    assert len(scan.stations) == 10
    assert len(scan.points) > 0.95 * 2000 * 10
    with pytest.raises(ScanError, match="inside prism"):
        synthetic.terrestrial_scan(room, [[2, 1.3, 0.5]])
    stations = synthetic.free_stations(room, 3)
    assert stations.shape == (3, 3) and np.all(stations[:, 2] == 1.5)


# ---------------------------------------------------------------- scenario rooms


@pytest.mark.parametrize("name, room_file", [("hall_mls", "hall.toml"), ("mti_tls", "mti.toml")])
def test_shipped_scans_recover_scenario_rooms(name, room_file):
    path = SCANS / f"{name}.pcd"
    assert path.stat().st_size < 2.5e6
    truth = load_room(ROOMS / room_file)
    result = scan_to_room(path, voxel=0.08)
    assert result.n_walls == 4
    ious = _check_room(truth, [_box(p) for p in result.room.prisms], result.room.h_max)
    assert min(ious.values()) >= 0.8  # here even the low benches are recovered
    # the cloud is in the room frame already: the transform back is (nearly) the identity
    np.testing.assert_allclose(result.transform, np.eye(4), atol=2e-3)


def _make_scans():
    spec = importlib.util.spec_from_file_location("make_scans", SCANS / "make_scans.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_fresh_tls_scan_in_a_camera_frame_recovers_the_hall():
    """A fresh TLS scan of the hall, moved into a tilted y-down camera-like frame."""
    truth = load_room(ROOMS / "hall.toml")
    scan = _make_scans().hall_tls(step_deg=0.5)
    tilt, yaw = np.deg2rad(8.0), np.deg2rad(27.0)
    to_cam = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # room z up -> camera -y
    rx = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    t_true = np.eye(4)
    t_true[:3, :3] = rx @ to_cam @ rz
    t_true[:3, 3] = [3.0, 1.4, -7.0]
    pts = scan.points @ t_true[:3, :3].T + t_true[:3, 3]
    result = scan_to_room(pts, up="-y")
    back = np.linalg.inv(t_true) @ result.transform  # levelled frame -> room frame
    rot = back[:3, :3]
    assert np.abs(rot - np.round(rot)).max() < 2e-3  # a quarter-turn multiple about z
    assert abs(rot[2, 2] - 1) < 1e-6 and abs(back[2, 3]) < 0.01
    boxes = []
    for p in result.room.prisms:
        lo, hi = _box(p)
        corners = np.array([[[lo, hi][i >> k & 1][k] for k in range(3)] for i in range(8)])
        mapped = corners @ rot.T + back[:3, 3]
        boxes.append((mapped.min(axis=0), mapped.max(axis=0)))
    _check_room(truth, boxes, result.room.h_max)


def test_l_shaped_counter_is_split():
    room = _small_room()
    scan = synthetic.terrestrial_scan(room, [[4.5, 1.5, 1.5], [2.5, 4.2, 1.5]], step_deg=0.3)
    result = scan_to_room(scan.points)
    assert result.n_walls == 4
    objects = [_box(p) for p in result.room.prisms[result.n_walls:]]
    assert len(objects) == 3
    table = max(objects, key=lambda b: box_iou(b, _box(room.prisms[6])))
    assert box_iou(table, _box(room.prisms[6])) > 0.8
    counter = [b for b in objects if b is not table]
    # the two boxes tile the L: their volume matches, they barely overlap
    volume = sum(np.prod(b[1] - b[0]) for b in counter)
    true_volume = sum(np.prod(2 * np.asarray(p.half)) for p in room.prisms[4:6])
    assert abs(volume - true_volume) / true_volume < 0.15
    assert box_iou(*counter) < 0.05
    lo = np.min([b[0] for b in counter], axis=0)
    hi = np.max([b[1] for b in counter], axis=0)
    np.testing.assert_allclose(lo, [1, 1, 0], atol=0.1)
    np.testing.assert_allclose(hi, [3, 3.5, 0.9], atol=0.1)


def test_cli_scan_writes_room_and_figure(tmp_path, capsys):
    scan = synthetic.terrestrial_scan(_small_room(), [[4.5, 1.5, 1.5], [2.5, 4.2, 1.5]],
                                      step_deg=0.5)
    cloud = tmp_path / "small.ply"
    write_cloud(scan.points, cloud)
    out, fig = tmp_path / "room.toml", tmp_path / "room.png"
    assert main(["scan", str(cloud), "--out", str(out), "--figure", str(fig)]) == 0
    room = load_room(out)
    assert abs(room.h_max - 2.3) < 0.05 and len(room.prisms) >= 7
    assert "p_scan = T @ p_room" in out.read_text()
    assert fig.stat().st_size > 10000
    assert "4 walls" in capsys.readouterr().out
    assert main(["scan", str(tmp_path / "missing.ply")]) == 2
    assert "file not found" in capsys.readouterr().err


# ---------------------------------------------------------------- real frames


@needs_real
def test_office_frame_becomes_a_partial_room():
    path = REAL / "office1.pcd"
    assert is_organized(path)
    result = scan_to_room(path, h_max=2.5)
    floor = result.points[result.labels == FLOOR]
    assert len(floor) > 500
    assert abs(np.median(floor[:, 2])) < 0.03 and abs(np.mean(floor[:, 2])) < 0.03
    assert result.up @ [0, -1, 0] > 0.95  # camera frame: y down
    assert result.n_walls >= 1
    furniture = [p for p in result.room.prisms[result.n_walls:]
                 if p.center[2] - p.half[2] < 0.05 and 2 * p.half[2] > 0.3
                 and np.prod(2 * np.asarray(p.half)) > 0.05]
    assert len(furniture) >= 2
    # the back wall is about 5 m in front of the camera
    assert any(abs(p.center[1] - 5.1) < 0.3 and p.half[0] > 1.0
               for p in result.room.prisms[:result.n_walls])


@needs_real
def test_corridor_frame_has_five_people():
    result = scan_to_room(REAL / "five_people.pcd", h_max=2.5, objects=False)
    assert result.n_walls >= 2 and len(result.room.prisms) == result.n_walls
    detections = detect_obstacles(result.points, result.room, margin=0.2)
    people = [d for d in detections if 1.4 <= d.height <= 2.0 and max(d.size[:2]) < 1.0]
    assert len(people) == 5
    others = [d for d in detections if d not in people]
    assert all(d.height < 1.0 for d in others)
    xy = np.array([d.center[:2] for d in people])
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=2) + 10 * np.eye(5)
    assert gaps.min() > 0.3
    assert np.all((xy[:, 1] > 1.5) & (xy[:, 1] < 3.5))  # 2-3 m ahead of the camera


def test_detect_on_a_synthetic_room_with_people():
    room = _small_room()
    people = RoomSpec(2.3, 0.3, room.prisms + (
        _prism("person a", [3.5, 2.0, 0], [3.9, 2.3, 1.8]),
        _prism("person b", [2.5, 3.8, 0], [2.9, 4.1, 1.6]),
    ))
    scan = synthetic.terrestrial_scan(people, [[5.0, 1.0, 1.5], [1.0, 4.5, 1.5]], step_deg=0.4)
    found = detect_obstacles(scan.points, room, floor_snap=0.3)
    assert len(found) == 2
    for d, truth in zip(sorted(found, key=lambda d: d.center[1]), people.prisms[-2:]):
        assert np.linalg.norm(np.subtract(d.center[:2], truth.center[:2])) < 0.15
        assert abs(d.height - 2 * truth.half[2]) < 0.15
    assert not unexplained(scan.points[scan.labels < 7], room).any()


@pytest.mark.slow
def test_shipped_scans_are_reproducible(tmp_path):
    assert _make_scans().main(["--out", str(tmp_path)]) == 0
    for name in ("hall_mls.pcd", "mti_tls.pcd"):
        assert (tmp_path / name).read_bytes() == (SCANS / name).read_bytes(), name
