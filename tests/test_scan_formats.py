"""Scan file formats with sensor origins (jaxavoid.scan.cloud, .e57, .las) and up-axis
candidates of clouds in any orientation (jaxavoid.scan.level.up_candidates)."""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np
import pye57
import pytest
from pye57 import libe57
from scipy.spatial.transform import Rotation

from jaxavoid.errors import ScanError
from jaxavoid.scan import io, level, prep, synthetic
from jaxavoid.scan.cloud import SCAN_FORMATS, Cloud, read_scan
from jaxavoid.scan.e57 import quaternion_matrix, read_e57
from jaxavoid.scan.las import read_las
from jaxavoid.world.scenario import load_room

ROOT = Path(__file__).resolve().parents[1]
PUMP = ROOT / "tests" / "data" / "e57" / "pumpAVisualReferenceImage.e57"


def _wxyz(rot: Rotation) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


def _write_cartesian_e57(path, scans):
    """``scans``: ``[(local points (n, 3), flags (n,) or None, quaternion wxyz, t)]``."""
    with pye57.E57(str(path), mode="w") as f:
        for i, (pts, flags, quat, t) in enumerate(scans):
            data = {"cartesianX": pts[:, 0], "cartesianY": pts[:, 1], "cartesianZ": pts[:, 2]}
            if flags is not None:
                data["cartesianInvalidState"] = flags.astype(np.int8)
            f.write_scan_raw(data, name=f"scan {i}", rotation=np.asarray(quat, float),
                             translation=np.asarray(t, float))


def _float(imf, value):
    return libe57.FloatNode(imf, float(value))


def _write_spherical_e57(path, rae, flags, quat, t):
    """One scan of range/azimuth/elevation only (pye57's writer does cartesian only)."""
    with pye57.E57(str(path), mode="w") as f:
        imf = f.image_file
        node = libe57.StructureNode(imf)
        node.set("guid", libe57.StringNode(imf, "{spherical-test}"))
        pose, rot, trans = (libe57.StructureNode(imf) for _ in range(3))
        for key, value in zip("wxyz", quat, strict=True):
            rot.set(key, _float(imf, value))
        for key, value in zip("xyz", t, strict=True):
            trans.set(key, _float(imf, value))
        pose.set("rotation", rot)
        pose.set("translation", trans)
        node.set("pose", pose)
        proto = libe57.StructureNode(imf)
        names = ("sphericalRange", "sphericalAzimuth", "sphericalElevation")
        for k, name in enumerate(names):
            lo, hi = float(rae[:, k].min()), float(rae[:, k].max())
            proto.set(name, libe57.FloatNode(imf, lo, libe57.E57_DOUBLE, lo, hi))
        proto.set("sphericalInvalidState", libe57.IntegerNode(imf, 0, 0, 2))
        points = libe57.CompressedVectorNode(imf, proto, libe57.VectorNode(imf, True))
        node.set("points", points)
        f.data3d.append(node)
        data = dict(zip(names, rae.T, strict=True))
        data["sphericalInvalidState"] = flags
        arrays, buffers = f.make_buffers(list(data), len(rae))
        for key, values in data.items():
            arrays[key][:] = values
        writer = points.writer(buffers)
        writer.write(len(rae))
        writer.close()


def _write_las(path, points, scale=0.001, offset=(100.0, 200.0, 0.0)):
    header = laspy.LasHeader(point_format=3, version="1.4")
    header.scales = np.full(3, scale)
    header.offsets = np.asarray(offset, float)
    las = laspy.LasData(header)
    las.x, las.y, las.z = points[:, 0], points[:, 1], points[:, 2]
    las.write(str(path))
    return np.column_stack([np.asarray(las.X) * scale, np.asarray(las.Y) * scale,
                            np.asarray(las.Z) * scale]) + offset


def _write_pcd(path, points, width, height, viewpoint=None):
    lines = ["VERSION .7", "FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 1",
             f"WIDTH {width}", f"HEIGHT {height}"]
    if viewpoint is not None:
        lines.append(f"VIEWPOINT {viewpoint}")
    lines += [f"POINTS {len(points)}", "DATA ascii"]
    body = [" ".join("nan" if np.isnan(v) else f"{v:.6f}" for v in p) for p in points]
    Path(path).write_text("\n".join(lines + body) + "\n")


# ---------------------------------------------------------------- E57


def test_scan_formats_lists_every_reader():
    assert {".e57", ".las", ".laz"} <= set(SCAN_FORMATS)
    assert set(io.FORMATS) <= set(SCAN_FORMATS)


def test_pump_e57_reads_with_its_origin():
    with pye57.E57(str(PUMP)) as f:
        flags = f.read_scan_raw(0)["cartesianInvalidState"]
        reference = f.read_scan(0, ignore_missing_fields=True)
    cloud = read_scan(PUMP)
    assert isinstance(cloud, Cloud)
    assert cloud.points.shape == (155201 - int(np.count_nonzero(flags)), 3)
    assert cloud.points.dtype == np.float64 and np.isfinite(cloud.points).all()
    assert cloud.station.dtype == np.int64 and np.all(cloud.station == 0)
    np.testing.assert_array_equal(cloud.origins, [[0.0, 0.0, 0.0]])  # identity pose
    assert cloud.path == str(PUMP)
    xyz = np.column_stack([reference[k] for k in ("cartesianX", "cartesianY", "cartesianZ")])
    np.testing.assert_allclose(cloud.points, xyz, atol=1e-12)


def test_quaternion_matrix_matches_scipy():
    rot = Rotation.random(5, random_state=3)
    for r in rot:
        np.testing.assert_allclose(quaternion_matrix(3.0 * _wxyz(r)), r.as_matrix(), atol=1e-12)
    with pytest.raises(ValueError, match="zero"):
        quaternion_matrix(np.zeros(4))


def test_two_scan_e57_registers_into_the_file_frame(tmp_path):
    rng = np.random.default_rng(1)
    rots = [Rotation.from_euler("zyx", [30, 10, -5], degrees=True),
            Rotation.from_euler("zyx", [-120, 0, 20], degrees=True)]
    trans = [np.array([1.0, 2.0, 1.5]), np.array([-4.0, 6.0, 1.2])]
    local = [rng.uniform(-5, 5, (400, 3)), rng.uniform(-5, 5, (300, 3))]
    flags = [np.zeros(400, np.int8), np.zeros(300, np.int8)]
    flags[0][:7] = 1  # direction only: no valid position
    flags[1][-5:] = 2
    path = tmp_path / "two.e57"
    # a non-unit quaternion (scaled by 2) still means the same rotation
    _write_cartesian_e57(path, [(local[0], flags[0], 2.0 * _wxyz(rots[0]), trans[0]),
                                (local[1], flags[1], _wxyz(rots[1]), trans[1])])
    cloud = read_e57(path)
    expect = [rots[k].apply(local[k][flags[k] == 0]) + trans[k] for k in range(2)]
    np.testing.assert_allclose(cloud.points, np.concatenate(expect), atol=2e-5)  # float32 file
    np.testing.assert_array_equal(np.bincount(cloud.station), [393, 295])
    assert np.all(np.diff(cloud.station) >= 0)
    np.testing.assert_allclose(cloud.origins, np.stack(trans), atol=1e-12)

    # the user's origins replace the scan positions; the points stay registered
    given = [[0.0, 0.0, 1.0], [5.0, 5.0, 1.0]]
    moved = read_scan(path, origin=given)
    np.testing.assert_array_equal(moved.origins, given)
    np.testing.assert_array_equal(moved.station, cloud.station)
    np.testing.assert_array_equal(moved.points, cloud.points)
    one = read_scan(path, origin=(1.0, 2.0, 3.0))
    assert np.all(one.station == 0) and one.origins.tolist() == [[1.0, 2.0, 3.0]]
    with pytest.raises(ScanError, match=r"two\.e57: origin = .*\(3, 3\).*2 scans"):
        read_scan(path, origin=np.ones((3, 3)))


def test_spherical_e57_is_converted(tmp_path):
    rng = np.random.default_rng(2)
    rae = np.column_stack([rng.uniform(1, 8, 500), rng.uniform(-np.pi, np.pi, 500),
                           rng.uniform(-1.0, 1.2, 500)])
    flags = np.zeros(500, np.int8)
    flags[::50] = 1
    rot, t = Rotation.from_euler("xyz", [5, -3, 70], degrees=True), np.array([3.0, -1.0, 1.6])
    path = tmp_path / "spherical.e57"
    _write_spherical_e57(path, rae, flags, _wxyz(rot), t)
    cloud = read_scan(path)
    r, az, el = rae[flags == 0].T
    local = np.column_stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az),
                             r * np.sin(el)])
    np.testing.assert_allclose(cloud.points, rot.apply(local) + t, atol=1e-9)
    np.testing.assert_allclose(cloud.origins, [t])
    # every point is at its measured range from the scanner
    np.testing.assert_allclose(np.linalg.norm(cloud.points - t, axis=1), r, atol=1e-9)


# ---------------------------------------------------------------- LAS / LAZ


@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_las_round_trip_to_the_scale(tmp_path, suffix):
    rng = np.random.default_rng(4)
    pts = rng.uniform(-20, 20, (3000, 3)) + [100.0, 200.0, 5.0]
    path = tmp_path / f"cloud{suffix}"
    stored = _write_las(path, pts)
    cloud = read_scan(path)
    assert cloud.points.dtype == np.float64
    np.testing.assert_allclose(cloud.points, stored, rtol=0, atol=1e-9)
    assert np.abs(cloud.points - pts).max() <= 0.0005 + 1e-9
    assert np.all(cloud.station == -1) and cloud.origins.shape == (0, 3)
    direct = read_las(path)
    np.testing.assert_array_equal(direct.points, cloud.points)
    given = read_scan(path, origin=[[100.0, 200.0, 1.5]])
    assert np.all(given.station == 0) and given.origins.tolist() == [[100.0, 200.0, 1.5]]
    with pytest.raises(ScanError, match=r"origin = .*\(2, 3\).*no scan positions"):
        read_scan(path, origin=[[0, 0, 0], [1, 1, 1]])


# ---------------------------------------------------------------- PCD / PLY origins


def test_organized_pcd_sits_at_its_viewpoint(tmp_path):
    rng = np.random.default_rng(5)
    pts = rng.uniform(-1, 1, (40, 3)) + [0, 0, 3]
    pts[3] = np.nan
    organized = tmp_path / "frame.pcd"
    _write_pcd(organized, pts, 8, 5, viewpoint="0.5 -0.2 1.25 1 0 0 0")
    cloud = read_scan(organized)
    assert cloud.points.shape == (39, 3)
    np.testing.assert_allclose(cloud.origins, [[0.5, -0.2, 1.25]])
    assert np.all(cloud.station == 0)
    np.testing.assert_allclose(io.pcd_viewpoint(organized), [0.5, -0.2, 1.25, 1, 0, 0, 0])

    default = tmp_path / "default.pcd"
    _write_pcd(default, pts, 8, 5)
    assert io.pcd_viewpoint(default) is None
    assert read_scan(default).origins.tolist() == [[0.0, 0.0, 0.0]]

    flat = tmp_path / "flat.pcd"
    _write_pcd(flat, pts, 40, 1, viewpoint="0 0 0 1 0 0 0")
    plain = read_scan(flat)
    assert plain.origins.shape == (0, 3) and np.all(plain.station == -1)
    _write_pcd(flat, pts, 40, 1, viewpoint="2 0 1 0.7071068 0 0 0.7071068")
    assert read_scan(flat).origins.tolist() == [[2.0, 0.0, 1.0]]
    overridden = read_scan(organized, origin=[9.0, 9.0, 9.0])
    assert overridden.origins.tolist() == [[9.0, 9.0, 9.0]]

    _write_pcd(flat, pts, 40, 1, viewpoint="0 0 zero")
    with pytest.raises(ScanError, match=r"flat\.pcd: VIEWPOINT = '0 0 zero'"):
        read_scan(flat)


def test_ply_has_no_origin(tmp_path):
    path = tmp_path / "cloud.ply"
    io.write_cloud(np.random.default_rng(6).uniform(0, 1, (50, 3)), path)
    cloud = read_scan(path)
    assert cloud.points.shape == (50, 3) and cloud.origins.shape == (0, 3)
    assert np.all(cloud.station == -1)


# ---------------------------------------------------------------- errors


@pytest.mark.parametrize("suffix", [".e57", ".las", ".laz", ".ply"])
def test_missing_file(tmp_path, suffix):
    path = tmp_path / f"missing{suffix}"
    with pytest.raises(ScanError, match=rf"missing\{suffix}: file not found"):
        read_scan(path)


@pytest.mark.parametrize("suffix", [".e57", ".las", ".laz"])
def test_empty_file(tmp_path, suffix):
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(ScanError, match=rf"empty\{suffix}: file is empty"):
        read_scan(path)


@pytest.mark.parametrize("suffix, reason", [(".e57", "not a readable E57 file"),
                                            (".las", "corrupt or not a LAS file"),
                                            (".laz", "corrupt or not a LAZ file")])
def test_garbage_bytes(tmp_path, suffix, reason):
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(np.random.default_rng(7).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(ScanError, match=rf"garbage\{suffix}: {reason} \(.+\)"):
        read_scan(path)


def test_truncated_and_corrupt_files(tmp_path):
    pts = np.random.default_rng(8).uniform(0, 10, (1000, 3))
    full = tmp_path / "full.las"
    _write_las(full, pts)
    with laspy.open(str(full)) as reader:
        start, size = reader.header.offset_to_point_data, reader.header.point_format.size
    data = full.read_bytes()
    mid = tmp_path / "mid.las"
    mid.write_bytes(data[:start + 500 * size + 7])
    with pytest.raises(ScanError, match=r"mid\.las: truncated LAS file .*1000 points.*500"):
        read_scan(mid)
    boundary = tmp_path / "boundary.las"  # laspy itself reads the 500 records silently
    boundary.write_bytes(data[:start + 500 * size])
    with pytest.raises(ScanError, match=r"boundary\.las: truncated LAS file .*1000 points.*500"):
        read_scan(boundary)
    laz = tmp_path / "full.laz"
    _write_las(laz, pts)
    cut = tmp_path / "cut.laz"
    cut.write_bytes(laz.read_bytes()[:laz.stat().st_size // 2])
    with pytest.raises(ScanError, match=r"cut\.laz: (corrupt|truncated)"):
        read_scan(cut)

    pump = PUMP.read_bytes()
    short = tmp_path / "short.e57"
    short.write_bytes(pump[:len(pump) // 2])
    with pytest.raises(ScanError, match=r"short\.e57: not a readable E57 file \(.*FileLength"):
        read_scan(short)
    flipped = bytearray(pump)
    flipped[len(pump) // 2:len(pump) // 2 + 16] = b"\xff" * 16
    bad = tmp_path / "bad.e57"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(ScanError, match=r"bad\.e57: corrupt E57 file \(checksum"):
        read_scan(bad)


def test_e57_without_scans_and_too_few_points(tmp_path):
    empty = tmp_path / "noscans.e57"
    with pye57.E57(str(empty), mode="w"):
        pass
    with pytest.raises(ScanError, match=r"noscans\.e57: the E57 file holds no scans"):
        read_scan(empty)
    few = tmp_path / "few.e57"
    _write_cartesian_e57(few, [(np.eye(3) * [1, 2, 3] + 0.5, None, [1, 0, 0, 0], [0, 0, 0])])
    with pytest.raises(ScanError, match=r"few\.e57: only 3 valid points \(need 10\)"):
        read_scan(few)
    assert read_scan(few, min_points=3).points.shape == (3, 3)
    small = tmp_path / "small.las"
    _write_las(small, np.ones((4, 3)))
    with pytest.raises(ScanError, match=r"small\.las: only 4 finite points \(need 10\)"):
        read_scan(small)


def test_unknown_suffix(tmp_path):
    path = tmp_path / "cloud.txt"
    path.write_text("1 2 3\n")
    with pytest.raises(ScanError, match=r"cloud\.txt: unknown point cloud format '\.txt'.*"
                                        r"\.e57, \.las, \.laz, \.ply"):
        read_scan(path)


@pytest.mark.parametrize("origin, reason", [
    ([0.0, np.nan, 1.0], r"\[0\.0, nan, 1\.0\]: sensor positions must be finite"),
    ([1.0, 2.0], r"\[1\.0, 2\.0\]: must be a \(3,\) or \(S, 3\) array.*shape \(2,\)"),
    (np.zeros((2, 2, 3)), r".*shape \(2, 2, 3\)"),
    (np.zeros((0, 3)), r".*shape \(0, 3\)"),
    ("up", r"'up': must be a \(3,\) or \(S, 3\) array"),
])
def test_bad_origin(tmp_path, origin, reason):
    path = tmp_path / "cloud.ply"
    io.write_cloud(np.random.default_rng(9).uniform(0, 1, (50, 3)), path)
    with pytest.raises(ScanError, match=rf"cloud\.ply: origin = {reason}"):
        read_scan(path, origin=origin)


def test_cloud_checks_its_shapes():
    with pytest.raises(ScanError, match="station indices"):
        Cloud(np.zeros((2, 3)), np.array([0, 1]), np.zeros((1, 3)))
    with pytest.raises(ScanError, match=r"station must have shape \(2,\)"):
        Cloud(np.zeros((2, 3)), np.array([0]), np.zeros((1, 3)))
    with pytest.raises(ScanError, match=r"origins must be an \(S, 3\) array"):
        Cloud(np.zeros((2, 3)), np.array([0, 0]), np.zeros((2, 2)))
    empty = Cloud(np.zeros((0, 3)), np.zeros(0), [])
    assert empty.origins.shape == (0, 3) and empty.station.dtype == np.int64


# ---------------------------------------------------------------- up candidates


@pytest.fixture(scope="module")
def hall_scan():
    room = load_room(ROOT / "scenarios" / "rooms" / "hall.toml")
    return synthetic.terrestrial_scan(room, synthetic.free_stations(room, 2), step_deg=1.0)


@pytest.mark.parametrize("seed", range(4))
def test_up_candidates_find_the_floor_of_a_rotated_scan(hall_scan, seed):
    rot = Rotation.random(random_state=seed).as_matrix()
    shift = np.random.default_rng(seed).uniform(-20, 20, 3)
    pts, _ = prep.voxel_downsample(hall_scan.points @ rot.T + shift, 0.1)
    nrm = prep.normals(pts, radius=0.3)
    cands = level.up_candidates(nrm)
    assert 1 <= len(cands) <= 6
    assert all(abs(np.linalg.norm(c) - 1) < 1e-12 for c in cands)
    true_up = rot[:, 2]
    angles = np.degrees(np.arccos(np.clip([c @ true_up for c in cands], -1, 1)))
    best = int(np.argmin(angles))
    assert angles[best] < 5.0
    floor = level.find_floor(pts, nrm, cands[best], dist=0.04, min_points=50)
    assert floor is not None
    assert np.degrees(np.arccos(min(floor.normal @ true_up, 1.0))) < 1.0
    assert abs(floor.offset + true_up @ shift) < 0.02  # the room's z = 0 plane
    # deterministic, and blind to the normals' signs
    flip = np.where(np.arange(len(nrm))[:, None] % 3 == 0, -nrm, nrm)
    again = level.up_candidates(flip)
    assert len(again) == len(cands)
    for a, b in zip(cands, again, strict=True):
        assert a @ b > np.cos(np.deg2rad(0.5))


def test_up_candidates_on_three_axes():
    rng = np.random.default_rng(10)
    axes = Rotation.random(random_state=11).as_matrix().T
    sizes = [3000, 2000, 1000]
    normals = np.concatenate([axes[k] + rng.normal(0, 0.03, (n, 3))
                              for k, n in enumerate(sizes)])
    normals *= rng.choice([-1.0, 1.0], (len(normals), 1))
    cands = level.up_candidates(normals)
    assert len(cands) == 6
    for k in range(3):
        assert abs(cands[2 * k] @ axes[k]) > np.cos(np.deg2rad(1.0))
        np.testing.assert_allclose(cands[2 * k + 1], -cands[2 * k])
    assert len(level.up_candidates(normals, count=3)) == 3
    assert level.up_candidates(np.zeros((0, 3))) == []
    with pytest.raises(ScanError, match="normals must be an"):
        level.up_candidates(np.zeros((5, 2)))
