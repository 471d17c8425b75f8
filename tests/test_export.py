"""Trajectory CSV and QGroundControl .plan export (jaxavoid.export)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from jaxavoid.output import export
from jaxavoid.world.path import Path, concat, hover, straight

HOME = (42.1699, -8.6874)


def _route_path():
    a, b, c = [2.0, 6.0, 1.2], [5.0, 6.0, 1.2], [17.0, 6.0, 1.2]
    return concat([straight(a, b, 0.0, 3.0), hover(b, 3.0, 2.0),
                   Path([5.0, 7.0, 9.0, 11.0], [b, [9.0, 7.0, 1.2], [13.0, 7.0, 1.2], c])])


def test_plan_is_qgroundcontrol_json_with_one_item_per_waypoint(tmp_path):
    path = _route_path()
    wp, holds = export.mission_waypoints(path)
    assert len(wp) == 5  # start, WP2 (hover merged), two avoidance nodes, WP3
    assert holds.tolist() == [0.0, 2.0, 0.0, 0.0, 0.0]
    doc = export.plan_document(wp, home_lat=HOME[0], home_lon=HOME[1], holds=holds,
                               fence=[[0, 0], [24, 0], [24, 12], [0, 12]])
    file = tmp_path / "m.plan"
    export.write_plan(doc, file)
    plan = json.loads(file.read_text())
    assert plan["fileType"] == "Plan" and plan["version"] == 1
    assert plan["groundStation"] == "QGroundControl"
    assert {"geoFence", "rallyPoints", "mission"} <= set(plan)
    assert plan["geoFence"]["polygons"][0]["inclusion"] is True
    assert len(plan["geoFence"]["polygons"][0]["polygon"]) == 4
    assert plan["rallyPoints"]["points"] == []
    mission = plan["mission"]
    assert mission["firmwareType"] == 12 and mission["vehicleType"] == 2
    assert mission["plannedHomePosition"][:2] == list(HOME)
    items = mission["items"]
    assert len(items) == len(wp)
    for i, (item, p) in enumerate(zip(items, wp)):
        assert item["type"] == "SimpleItem" and item["command"] == 16 and item["frame"] == 3
        assert item["doJumpId"] == i + 1 and item["autoContinue"] is True
        params = item["params"]
        assert len(params) == 7 and params[2] == 0 and params[3] is None  # yaw NaN -> null
        assert params[0] == holds[i] and params[1] == 0.2
        assert params[6] == pytest.approx(p[2]) and item["Altitude"] == pytest.approx(p[2])
        assert abs(params[4] - HOME[0]) < 1e-3 and abs(params[5] - HOME[1]) < 1e-3
    assert "NaN" not in file.read_text()


def test_flat_earth_conversion():
    lat0, lon0 = HOME
    g = export.local_to_geodetic([[0, 0, 0], [0, 100, 3], [100, 0, 0]], lat0, lon0)
    assert g[0, :2] == pytest.approx([lat0, lon0])
    # metres per degree at 42 deg: ~111 076 (north), ~82 800 (east)
    assert (g[1, 0] - lat0) * 111_076.0 == pytest.approx(100.0, rel=2e-3)
    assert g[1, 2] == 3.0
    m_east = 111_320.0 * math.cos(math.radians(lat0))
    assert (g[2, 1] - lon0) * m_east == pytest.approx(100.0, rel=3e-3)
    # heading 90: the room's x axis points north
    r = export.local_to_geodetic([[100, 0, 0]], lat0, lon0, heading_deg=90.0)
    assert r[0, 0] == pytest.approx(g[1, 0], abs=1e-9) and r[0, 1] == pytest.approx(lon0)


def test_ardupilot_and_bad_inputs():
    doc = export.plan_document([[0, 0, 1]], home_lat=0.0, home_lon=0.0, firmware="ardupilot")
    assert doc["mission"]["firmwareType"] == 3
    with pytest.raises(export.ExportError, match="firmware"):
        export.plan_document([[0, 0, 1]], home_lat=0.0, home_lon=0.0, firmware="inav")
    with pytest.raises(export.ExportError, match="home_lat"):
        export.plan_document([[0, 0, 1]], home_lat=95.0, home_lon=0.0)
    with pytest.raises(export.ExportError, match="waypoints"):
        export.plan_document(np.zeros((0, 3)), home_lat=0.0, home_lon=0.0)


def test_csv_columns_and_velocities(tmp_path):
    path = _route_path()
    file = tmp_path / "t.csv"
    n = export.write_csv(path, file, dt=0.1)
    with open(file) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s"]  # units
    data = np.array(rows[1:], float)
    assert len(data) == n and data[0, 0] == 0.0 and data[-1, 0] == pytest.approx(11.0)
    first = data[data[:, 0] < 2.95]
    assert first[:, 4:] == pytest.approx(np.tile([1.0, 0.0, 0.0], (len(first), 1)))
    hov = data[(data[:, 0] > 3.05) & (data[:, 0] < 4.95)]
    assert np.all(hov[:, 4:] == 0.0)
    # positions integrate the velocities
    assert data[-1, 1:4] == pytest.approx([17.0, 6.0, 1.2])
    nodes = export.trajectory_rows(path, dt=None)
    assert nodes.shape == (len(np.unique(path.times)), 7)


def test_plan_of_a_flown_mission_has_one_item_per_flown_node(tmp_path):
    from jaxavoid.mission.runner import MissionOptions, run_mission
    from jaxavoid.world.scenario import load_scenario

    r = run_mission(load_scenario("hall_static"), MissionOptions(nstep=40))
    doc = export.result_plan(r, home_lat=HOME[0], home_lon=HOME[1])
    wp, holds = export.mission_waypoints(r.path)
    assert len(doc["mission"]["items"]) == len(wp)
    # route WP1 (hover before departure), WP2 (hover window), nstep - 2 avoidance nodes, WP3
    assert len(wp) == 2 + (40 - 2) + 1
    assert holds[0] == pytest.approx(2.0) and holds[1] == pytest.approx(2.0)
    avoid = export.result_plan(r, home_lat=HOME[0], home_lon=HOME[1], avoidance_only=True)
    assert len(avoid["mission"]["items"]) == 40
    json.dumps(doc, allow_nan=False)
