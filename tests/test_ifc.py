"""IFC building models to rooms: small models written here with ``ifcopenshell.api``.

The reference room (storey "Ground floor", elevation 3.5 m; room frame = storey frame):

* four walls 0.2 m thick, 3 m tall, outer 10 x 8 m; a closed door (opening x 2..2.9 in the
  south wall), an open door (opening x 6..6.9 in the north wall, ``IsOpen = True``);
* a column 0.4 x 0.4 m, a beam hanging at z 2.5..2.8, a table, a mezzanine slab;
* a floor slab (top at z = 0) and a ceiling slab (underside at z = 3);
* below it a storey "Basement" without walls, which the default storey choice passes over.
"""

from __future__ import annotations

import math

import ifcopenshell
import ifcopenshell.api.aggregate
import ifcopenshell.api.context
import ifcopenshell.api.feature
import ifcopenshell.api.geometry
import ifcopenshell.api.project
import ifcopenshell.api.pset
import ifcopenshell.api.root
import ifcopenshell.api.spatial
import ifcopenshell.api.unit
import numpy as np
import pytest

from jaxavoid.building import (
    box_volume,
    element_meshes,
    ifc_to_room,
    inside_boxes,
    world_to_room,
)
from jaxavoid.errors import ScanError
from jaxavoid.world.scenario import load_room, save_room

api = ifcopenshell.api
ELEVATION = 3.5
CM = 0.01


def rz(angle: float) -> np.ndarray:
    """4x4 rotation about z by ``angle`` (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    return m


def shift(x: float, y: float, z: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


class Building:
    """An IFC model under construction; lengths in metres whatever the file's unit.

    ``rotation`` (rad) turns the whole building about the world z axis.
    """

    def __init__(self, unit: str = "m", rotation: float = 0.0):
        self.model = m = api.project.create_file()
        self.rotation = rotation
        api.root.create_entity(m, ifc_class="IfcProject", name="Test project")
        prefix = "MILLI" if unit == "mm" else None
        length = api.unit.add_si_unit(m, unit_type="LENGTHUNIT", prefix=prefix)
        api.unit.assign_unit(m, units=[length])
        self.scale = 0.001 if unit == "mm" else 1.0
        model = api.context.add_context(m, context_type="Model")
        self.body = api.context.add_context(m, context_type="Model", context_identifier="Body",
                                            target_view="MODEL_VIEW", parent=model)
        site = api.root.create_entity(m, ifc_class="IfcSite", name="Site")
        self.building = api.root.create_entity(m, ifc_class="IfcBuilding", name="Building")
        api.aggregate.assign_object(m, products=[site], relating_object=m.by_type("IfcProject")[0])
        api.aggregate.assign_object(m, products=[self.building], relating_object=site)
        api.geometry.edit_object_placement(m, product=site)
        api.geometry.edit_object_placement(m, product=self.building)
        self.storeys = {}

    def storey(self, name: str, elevation: float):
        s = api.root.create_entity(self.model, ifc_class="IfcBuildingStorey", name=name)
        api.aggregate.assign_object(self.model, products=[s], relating_object=self.building)
        api.geometry.edit_object_placement(self.model, product=s, matrix=shift(0, 0, elevation))
        s.Elevation = elevation / self.scale
        self.storeys[name] = (s, elevation)
        return s

    def place(self, element, storey: str | None, corner, angle: float = 0.0) -> None:
        """Contains ``element`` in ``storey`` and places its origin at ``corner`` (storey
        frame, m), turned by ``angle`` (rad) about z."""
        s, elevation = self.storeys[storey] if storey else (None, 0.0)
        if s is not None:
            api.spatial.assign_container(self.model, products=[element], relating_structure=s)
        x, y, z = corner
        matrix = rz(self.rotation) @ shift(x, y, z + elevation) @ rz(angle)
        api.geometry.edit_object_placement(self.model, product=element, matrix=matrix)

    def box(self, ifc_class: str, name: str, storey: str | None, lo, size, angle: float = 0.0,
            style: str = "extrusion", predefined: str | None = None):
        """A box element from ``lo`` (storey frame, m) with sides ``size`` (m) along its own
        axes, turned by ``angle`` about ``lo``; ``style`` picks the representation."""
        m = self.model
        element = api.root.create_entity(m, ifc_class=ifc_class, name=name,
                                         predefined_type=predefined)
        sx, sy, sz = size
        origin = lo
        if style == "mesh":
            corners = [(x, y, z) for z in (0, sz) for y in (0, sy) for x in (0, sx)]
            quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2),
                     (1, 3, 7, 5)]
            rep = api.geometry.add_mesh_representation(m, context=self.body, vertices=[corners],
                                                       faces=[quads])
        elif style == "profile":  # a centred rectangle profile: the origin is the centre
            profile = m.createIfcRectangleProfileDef("AREA", None, None, sx / self.scale,
                                                     sy / self.scale)
            rep = api.geometry.add_profile_representation(m, context=self.body, profile=profile,
                                                          depth=sz)
            origin = (lo[0] + sx / 2, lo[1] + sy / 2, lo[2])
        else:
            rep = api.geometry.add_wall_representation(m, context=self.body, length=sx,
                                                       height=sz, thickness=sy)
        self.place(element, storey, origin, angle)
        api.geometry.assign_representation(m, product=element, representation=rep)
        return element

    def door(self, wall, storey: str, wall_lo, along: float, size, is_open: bool | None,
             name: str, angle: float = 0.0, ifc_class: str = "IfcDoor"):
        """An opening ``along`` metres into the wall from ``wall_lo`` (the wall's origin, turned
        by ``angle``), thicker than the wall, filled by a thin panel of ``size`` (a door, or
        another ``ifc_class``); ``is_open`` sets the ``IsOpen`` property (None: none)."""
        m = self.model
        opening = api.root.create_entity(m, ifc_class="IfcOpeningElement", name=f"{name} hole")
        api.feature.add_feature(m, feature=opening, element=wall)
        sx, sy, sz = size
        rep = api.geometry.add_wall_representation(m, context=self.body, length=sx,
                                                   height=sz, thickness=sy + 0.2)
        api.geometry.assign_representation(m, product=opening, representation=rep)
        _, elevation = self.storeys[storey]
        x, y, z = wall_lo
        local = rz(angle) @ shift(along, -0.1, 0)
        matrix = rz(self.rotation) @ shift(x, y, z + elevation) @ local
        api.geometry.edit_object_placement(m, product=opening, matrix=matrix)
        c, s = math.cos(angle), math.sin(angle)
        offset = sy / 2 - 0.025
        panel = (x + c * along - s * offset, y + s * along + c * offset, z)
        door = self.box(ifc_class, name, storey, panel, (sx, 0.05, sz), angle=angle)
        api.feature.add_filling(m, opening=opening, element=door)
        if is_open is not None:
            pset = api.pset.add_pset(m, product=door, name="Jaxavoid_Flight")
            api.pset.edit_pset(m, pset=pset, properties={"IsOpen": is_open})
        return door

    def write(self, path) -> str:
        self.model.write(str(path))
        return str(path)


def reference_building(unit: str = "m", rotation: float = 0.0) -> Building:
    """The reference room of the module docstring."""
    b = Building(unit, rotation)
    b.storey("Basement", ELEVATION - 3.2)
    b.storey("Ground floor", ELEVATION)
    b.storey("First floor", ELEVATION + 3.2)
    g = "Ground floor"
    b.box("IfcSlab", "Basement slab", "Basement", (0, 0, -0.2), (10, 8, 0.2), predefined="FLOOR")
    south = b.box("IfcWall", "South", g, (0, 0, 0), (10, 0.2, 3))
    north = b.box("IfcWall", "North", g, (0, 7.8, 0), (10, 0.2, 3))
    b.box("IfcWall", "West", g, (0, 0.2, 0), (0.2, 7.6, 3))
    b.box("IfcWallStandardCase", "East", g, (9.8, 0.2, 0), (0.2, 7.6, 3))
    b.door(south, g, (0, 0, 0), 2, (0.9, 0.2, 2.1), None, "Front door")
    b.door(north, g, (0, 7.8, 0), 6, (0.9, 0.2, 2.1), True, "Back door")
    b.box("IfcColumn", "C1", g, (4.8, 3.8, 0), (0.4, 0.4, 3), style="profile")
    b.box("IfcBeam", "B1", g, (0.2, 5, 2.5), (9.6, 0.3, 0.3))
    b.box("IfcFurniture", "Table", g, (6, 2, 0), (1.2, 0.8, 0.75), style="mesh")
    b.box("IfcSlab", "Mezzanine", g, (0.2, 5.5, 2.0), (2.8, 2.3, 0.2))
    b.box("IfcSlab", "Floor", g, (0, 0, -0.2), (10, 8, 0.2), predefined="FLOOR")
    b.box("IfcSlab", "Ceiling", "First floor", (0, 0, -0.2), (10, 8, 0.2), predefined="FLOOR")
    return b


EXPECTED = {  # kind -> sorted (lo, hi) boxes, storey frame, metres
    "wall": [((0, 0, 0), (2, 0.2, 3)), ((0, 0.2, 0), (0.2, 7.8, 3)),
             ((0, 7.8, 0), (6, 8, 3)), ((2, 0, 2.1), (2.9, 0.2, 3)),
             ((2.9, 0, 0), (10, 0.2, 3)), ((6, 7.8, 2.1), (6.9, 8, 3)),
             ((6.9, 7.8, 0), (10, 8, 3)), ((9.8, 0.2, 0), (10, 7.8, 3))],
    "door": [((2, 0, 0), (2.9, 0.2, 2.1))],
    "column": [((4.8, 3.8, 0), (5.2, 4.2, 3))],
    "beam": [((0.2, 5, 2.5), (9.8, 5.3, 2.8))],
    "furniture": [((6, 2, 0), (7.2, 2.8, 0.75))],
    "slab": [((0.2, 5.5, 2.0), (3.0, 7.8, 2.2))],
}


def boxes_by_kind(room) -> dict[str, np.ndarray]:
    out: dict[str, list] = {}
    for p in room.prisms:
        c, h = np.asarray(p.center), np.asarray(p.half)
        out.setdefault(p.kind, []).append((tuple(c - h), tuple(c + h)))
    return {k: np.asarray(sorted(v)) for k, v in out.items()}


def assert_reference(room) -> None:
    got = boxes_by_kind(room)
    assert set(got) == set(EXPECTED)
    for kind, boxes in EXPECTED.items():
        assert got[kind].shape == np.shape(boxes), kind
        np.testing.assert_allclose(got[kind], boxes, atol=CM, err_msg=kind)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = reference_building().write(tmp_path_factory.mktemp("ifc") / "reference.ifc")
    return path, ifc_to_room(path)


def test_reference_room_prisms_by_kind(reference):
    path, result = reference
    assert result.storey == "Ground floor"
    assert result.elevation == pytest.approx(ELEVATION)
    assert result.yaw == pytest.approx(0.0, abs=1e-9)
    assert_reference(result.room)
    assert result.ceiling == pytest.approx(3.0)
    assert result.room.h_max == pytest.approx(3.0 - 0.3)
    assert result.room.clearance == 0.3
    beam = boxes_by_kind(result.room)["beam"][0]
    assert beam[0][2] == pytest.approx(2.5, abs=CM)  # hangs: does not reach the floor
    names = [p.name for p in result.room.prisms]
    assert len(set(names)) == len(names)
    assert "column 1: C1" in names and "furniture 1: Table" in names


def test_reference_room_skips_the_floor_and_the_open_door(reference):
    _, result = reference
    skipped = {s.reason.split(" (")[0] for s in result.skipped}
    assert skipped == {"open door", "floor at the storey's floor level"}
    assert {s.ifc_class for s in result.skipped} == {"IfcDoor", "IfcSlab"}
    open_hole = np.array([[6.45, 7.9, 1.0]])  # centre of the open door's hole
    boxes = np.array([[np.subtract(p.center, p.half), np.add(p.center, p.half)]
                      for p in result.room.prisms])
    assert not inside_boxes(open_hole, boxes)[0]
    by_element = {e.ifc_class: e for e in result.elements}
    assert by_element["IfcColumn"].kind == "column"
    assert all(result.room.prisms[i].kind == e.kind for e in result.elements for i in e.prisms)


def test_room_file_round_trip(reference, tmp_path):
    _, result = reference
    save_room(result.room, tmp_path / "room.toml", header="from reference.ifc")
    back = load_room(tmp_path / "room.toml")
    assert back.h_max == result.room.h_max and back.clearance == result.room.clearance
    assert [(p.name, p.kind) for p in back.prisms] == [(p.name, p.kind)
                                                       for p in result.room.prisms]
    np.testing.assert_allclose([p.center + p.half for p in back.prisms],
                               [p.center + p.half for p in result.room.prisms])


def test_cli_scan_turns_an_ifc_model_into_a_room_file(reference, tmp_path, capsys):
    from jaxavoid.cli import main

    path, _ = reference
    out, fig = tmp_path / "room.toml", tmp_path / "room.png"
    assert main(["scan", str(path), "--out", str(out), "--figure", str(fig)]) == 0
    assert_reference(load_room(out))
    assert "storey 'Ground floor'" in capsys.readouterr().out
    assert fig.stat().st_size > 10000
    assert main(["scan", str(tmp_path / "missing.ifc")]) == 2
    assert "missing.ifc" in capsys.readouterr().err


def test_storey_by_name_and_given_h_max(reference):
    path, _ = reference
    result = ifc_to_room(path, storey="Ground floor", h_max=2.0, clearance=0.2)
    assert result.room.h_max == 2.0 and result.room.clearance == 0.2
    assert_reference(result.room)


def test_rotated_building_gives_the_same_room(tmp_path):
    turn = math.radians(30)
    path = reference_building(rotation=turn).write(tmp_path / "rotated.ifc")
    result = ifc_to_room(path)
    assert result.yaw == pytest.approx(turn, abs=1e-6)
    assert_reference(result.room)
    assert result.room.h_max == pytest.approx(2.7, abs=CM)
    corner = result.transform @ np.array([10.0, 8.0, 0.0, 1.0])
    expected = rz(turn) @ np.array([10.0, 8.0, ELEVATION, 1.0])
    np.testing.assert_allclose(corner, expected, atol=1e-6)


def test_millimetre_model_gives_metres(tmp_path):
    path = reference_building(unit="mm").write(tmp_path / "mm.ifc")
    result = ifc_to_room(path)
    assert result.elevation == pytest.approx(ELEVATION)
    assert result.room.h_max == pytest.approx(2.7)
    assert_reference(result.room)


def test_off_axis_wall_is_covered_by_several_boxes(tmp_path):
    b = Building()
    b.storey("L0", 0.0)
    b.box("IfcWall", "South", "L0", (0, 0, 0), (10, 0.2, 3))
    b.box("IfcWall", "North", "L0", (0, 7.8, 0), (10, 0.2, 3))
    b.box("IfcWall", "West", "L0", (0, 0.2, 0), (0.2, 7.6, 3))
    b.box("IfcWall", "East", "L0", (9.8, 0.2, 0), (0.2, 7.6, 3))
    turn = math.pi / 4
    diagonal = b.box("IfcWall", "Diagonal", "L0", (3, 2, 0), (4, 0.2, 3), angle=turn)
    b.door(diagonal, "L0", (3, 2, 0), 1.5, (0.9, 0.2, 2.1), True, "Diagonal door", angle=turn)
    path = b.write(tmp_path / "diagonal.ifc")
    result = ifc_to_room(path, h_max=2.5, max_boxes_per_element=6)
    assert result.yaw == pytest.approx(0.0, abs=1e-9)
    entry = next(e for e in result.elements if e.global_id == diagonal.GlobalId)
    assert 1 < len(entry.prisms) <= 6
    boxes = np.array([[np.subtract(result.room.prisms[i].center, result.room.prisms[i].half),
                       np.add(result.room.prisms[i].center, result.room.prisms[i].half)]
                      for i in entry.prisms])
    mesh = next(m for m in element_meshes(path) if m.global_id == diagonal.GlobalId)
    vertices = world_to_room(mesh.vertices, result.transform)
    assert inside_boxes(vertices, boxes, slack=1e-6).all()
    weights = np.random.default_rng(0).dirichlet(np.ones(3), size=(len(mesh.faces), 20))
    samples = np.einsum("fsk,fkd->fsd", weights, vertices[mesh.faces]).reshape(-1, 3)
    assert inside_boxes(samples, boxes, slack=1e-6).all()
    single = np.ptp(vertices, axis=0).prod()
    assert box_volume(boxes) < single
    hole = 1.95 * np.array([math.cos(turn), math.sin(turn)]) + 0.1 * np.array(
        [-math.sin(turn), math.cos(turn)])  # the open door's hole, 1 m up
    assert not inside_boxes([[3 + hole[0], 2 + hole[1], 1.0]], boxes)[0]
    walls = [e for e in result.elements if e.kind == "wall"]
    assert len(walls) == 5
    assert sum(len(e.prisms) for e in walls) == 4 + len(entry.prisms)


def test_closed_door_and_window_fill_their_holes_and_stairs_are_parts(tmp_path):
    b = Building()
    b.storey("L0", 1.0)
    wall = b.box("IfcWall", "South", "L0", (0, 0, 0), (10, 0.2, 3))
    b.door(wall, "L0", (0, 0, 0), 2, (0.9, 0.2, 2.1), False, "Closed door")
    b.door(wall, "L0", (0, 0, 1), 5, (1.0, 0.2, 1.0), None, "Window", ifc_class="IfcWindow")
    stair = api.root.create_entity(b.model, ifc_class="IfcStair", name="Stair")
    b.place(stair, "L0", (8, 5, 0))
    flight = api.root.create_entity(b.model, ifc_class="IfcStairFlight", name="Flight")
    api.aggregate.assign_object(b.model, products=[flight], relating_object=stair)
    rep = api.geometry.add_wall_representation(b.model, context=b.body, length=1, height=2,
                                               thickness=2)
    api.geometry.assign_representation(b.model, product=flight, representation=rep)
    api.geometry.edit_object_placement(b.model, product=flight, matrix=shift(8, 5, 1.0))
    result = ifc_to_room(b.write(tmp_path / "fillings.ifc"), h_max=2.5)
    got = boxes_by_kind(result.room)
    np.testing.assert_allclose(got["door"], [((2, 0, 0), (2.9, 0.2, 2.1))], atol=CM)
    np.testing.assert_allclose(got["object"], [((5, 0, 1), (6, 0.2, 2))], atol=CM)
    np.testing.assert_allclose(got["stair"], [((8, 5, 0), (9, 7, 2))], atol=CM)
    assert len(got["wall"]) == 6  # around a door and a window
    assert box_volume(np.concatenate([got["wall"], got["door"], got["object"]])) == (
        pytest.approx(10 * 0.2 * 3, abs=0.01))
    assert [(s.ifc_class, s.reason) for s in result.skipped] == [
        ("IfcStair", "no geometry (no representation)")]


def test_no_ceiling_needs_h_max(tmp_path):
    b = Building()
    b.storey("L0", 0.0)
    b.box("IfcWall", "South", "L0", (0, 0, 0), (10, 0.2, 3))
    path = b.write(tmp_path / "open_top.ifc")
    with pytest.raises(ScanError, match="open_top.ifc: .*no ceiling.*h_max"):
        ifc_to_room(path)
    assert len(ifc_to_room(path, h_max=2.0).room.prisms) == 1
    b.box("IfcSlab", "Roof", "L0", (0, 0, 2.8), (10, 8, 0.2), predefined="ROOF")
    result = ifc_to_room(b.write(tmp_path / "roofed.ifc"), clearance=0.25)
    assert result.ceiling == pytest.approx(2.8) and result.room.h_max == pytest.approx(2.55)
    assert [s.reason for s in result.skipped] == ["ceiling (underside at z = 2.800 m)"]


def test_missing_file(tmp_path):
    with pytest.raises(ScanError, match="nowhere.ifc: file not found"):
        ifc_to_room(tmp_path / "nowhere.ifc")


def test_garbage_file(tmp_path):
    path = tmp_path / "garbage.ifc"
    path.write_text("this is not an IFC file\n")
    with pytest.raises(ScanError, match="garbage.ifc: not a readable IFC file"):
        ifc_to_room(path)


def test_unknown_storey_lists_the_storeys(reference):
    path, _ = reference
    with pytest.raises(ScanError, match="no storey named 'Attic'.*'Basement', 'Ground floor'"):
        ifc_to_room(path, storey="Attic")


def test_model_without_walls_or_elements(tmp_path):
    b = Building()
    b.storey("Empty", 0.0)
    path = b.write(tmp_path / "empty.ifc")
    with pytest.raises(ScanError, match="empty.ifc: no storey contains walls"):
        ifc_to_room(path)
    with pytest.raises(ScanError, match="empty.ifc: storey 'Empty' contains no building"):
        ifc_to_room(path, storey="Empty")
    bare = Building()
    bare.model.remove(bare.model.by_type("IfcBuilding")[0])
    with pytest.raises(ScanError, match="bare.ifc: no building storeys"):
        ifc_to_room(bare.write(tmp_path / "bare.ifc"))


def test_bad_options(reference):
    path, _ = reference
    with pytest.raises(ScanError, match="max_boxes_per_element = 0"):
        ifc_to_room(path, max_boxes_per_element=0)
    with pytest.raises(ScanError, match="clearance = -1"):
        ifc_to_room(path, clearance=-1.0)
