"""Reading IFC building models: storeys, their elements, and each element's world-space mesh.

Meshes come from ``ifcopenshell.geom`` with ``use-world-coords`` on: triangles in the IFC world
frame, in metres whatever the file's length unit (the geometry kernel converts; the storey
elevation, read from the file, is scaled here with ``ifcopenshell.util.unit``). Openings that
void an element (``IfcRelVoidsElement``) are already cut out of its mesh.

An element belongs to the storey that contains it, directly or through its aggregate
(``ifcopenshell.util.element.get_container``); elements only referenced by a storey do not.

Every failure on a bad file is a :class:`~jaxavoid.errors.ScanError` reading
``"<path>: <reason>"``; no ifcopenshell exception escapes.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScanError

OPEN_PROPERTY = "IsOpen"
"""The property that marks a door open: a door is open (free space) when some property set of
it or of its type holds ``IsOpen = True`` (an IfcBoolean) and none holds ``IsOpen = False``;
every other door, including one with no such property, is closed (an obstacle)."""
KINDS = (("IfcWall", "wall"), ("IfcCurtainWall", "wall"), ("IfcColumn", "column"),
         ("IfcBeam", "beam"), ("IfcDoor", "door"), ("IfcStairFlight", "stair"),
         ("IfcStair", "stair"), ("IfcRampFlight", "stair"), ("IfcRamp", "stair"),
         ("IfcFurnishingElement", "furniture"), ("IfcSlab", "slab"), ("IfcRoof", "slab"))
"""``(IFC class, prism kind)``, first match wins (subclasses match too, e.g.
IfcWallStandardCase and IfcFurniture). IfcCovering is a ``slab`` when its predefined type is
in :data:`PLATE_COVERINGS`, else an ``object``; any other IfcElement is an ``object``, unless
it is a part of an aggregate of another kind (a curtain wall's plates are ``wall``, a stair's
railing is ``stair``)."""
PLATE_COVERINGS = ("CEILING", "FLOORING", "ROOFING", "TOPPING")
IGNORED = ("IfcFeatureElement", "IfcVirtualElement")
"""IfcElement subclasses that are not obstacles (openings, projections, virtual elements);
IfcSpace, IfcSite, IfcAnnotation and other non-elements are never read."""
FILLERS = ("IfcDoor", "IfcWindow")
"""Classes whose element fills the opening it sits in when it is an obstacle."""


@dataclasses.dataclass(frozen=True, eq=False)
class Filling:
    """The opening a door or window fills and the element that opening voids.

    Attributes:
      opening_vertices, opening_faces: the opening's mesh, ``(N, 3)`` m (IFC world) and
        ``(M, 3)`` vertex indices.
      host_vertices, host_faces: the voided element's mesh (opening cut out), same layout.
    """

    opening_vertices: np.ndarray
    opening_faces: np.ndarray
    host_vertices: np.ndarray
    host_faces: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class ElementMesh:
    """One element's triangulated body.

    Attributes:
      global_id, ifc_class, name: the element's GlobalId, IFC class and Name (``""`` if none).
      kind: its prism kind (see :data:`KINDS`).
      vertices: ``(N, 3)`` float, metres, IFC world frame. faces: ``(M, 3)`` vertex indices.
      voided: whether openings are cut out of it (IfcRelVoidsElement).
      is_open: for a door, whether it is open (see :data:`OPEN_PROPERTY`); else False.
      filling: for a door or window in an opening, that opening and its host; else None.
    """

    global_id: str
    ifc_class: str
    name: str
    kind: str
    vertices: np.ndarray
    faces: np.ndarray
    voided: bool = False
    is_open: bool = False
    filling: Filling | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class StoreyModel:
    """What one storey of an IFC file holds.

    Attributes:
      path: the file. name, global_id: the storey's Name (or GlobalId) and GlobalId.
      elevation: the storey's floor level, metres, IFC world z.
      meshes: the storey's elements with a 3-D body, in file order.
      skipped: ``(GlobalId, IFC class, reason)`` of the storey's elements without one.
      plates: the slabs, roofs and horizontal coverings of the storeys above this one (or of
        no storey), which may bound its ceiling as well as its own.
    """

    path: str
    name: str
    global_id: str
    elevation: float
    meshes: tuple
    skipped: tuple
    plates: tuple


def _ifc():
    import ifcopenshell

    return ifcopenshell


def open_ifc(path: str | Path) -> Any:
    """The parsed ``ifcopenshell.file`` of ``path``; :class:`ScanError` when it is missing,
    unreadable or not IFC."""
    path = Path(path)
    if not path.exists():
        raise ScanError(f"{path}: file not found")
    if not path.is_file():
        raise ScanError(f"{path}: not a file")
    ifcopenshell = _ifc()
    try:
        return ifcopenshell.open(str(path))
    except Exception as e:  # ifcopenshell.Error, OSError, zip errors, ...: never let one out
        raise ScanError(f"{path}: not a readable IFC file ({e})") from None


def length_scale(model: Any) -> float:
    """Metres per project length unit of an ``ifcopenshell.file`` (0.001 for millimetres)."""
    import ifcopenshell.util.unit

    return float(ifcopenshell.util.unit.calculate_unit_scale(model))


def storey_label(storey: Any) -> str:
    """A storey's Name, or its GlobalId when it has none."""
    return storey.Name or storey.GlobalId


def storeys(model: Any) -> list[tuple[Any, float]]:
    """``(IfcBuildingStorey, elevation in metres)`` of a file, lowest first.

    The elevation is the z of the storey's world placement (where its elements are drawn),
    falling back to its ``Elevation`` attribute when it has no placement
    (``ifcopenshell.util.placement.get_storey_elevation``), times the length unit scale.
    """
    import ifcopenshell.util.placement

    scale = length_scale(model)
    found = [(s, float(ifcopenshell.util.placement.get_storey_elevation(s)) * scale)
             for s in model.by_type("IfcBuildingStorey")]
    return sorted(found, key=lambda item: item[1])


def _own_kind(element: Any) -> str | None:
    if not element.is_a("IfcElement") or any(element.is_a(c) for c in IGNORED):
        return None
    if element.is_a("IfcCovering"):
        kind = getattr(element, "PredefinedType", None)
        return "slab" if kind in PLATE_COVERINGS else "object"
    for ifc_class, kind in KINDS:
        if element.is_a(ifc_class):
            return kind
    return "object"


def element_kind(element: Any) -> str | None:
    """The prism kind of an IFC element (see :data:`KINDS`), None for an ignored class."""
    import ifcopenshell.util.element

    kind = _own_kind(element)
    if kind == "object":
        parent = ifcopenshell.util.element.get_aggregate(element)
        if parent is not None and _own_kind(parent) not in (None, "object"):
            return _own_kind(parent)
    return kind


def door_is_open(element: Any) -> bool:
    """Whether a door is open, by the rule of :data:`OPEN_PROPERTY` (closed by default)."""
    import ifcopenshell.util.element

    values = [props[OPEN_PROPERTY] for props in
              ifcopenshell.util.element.get_psets(element, psets_only=True).values()
              if OPEN_PROPERTY in props]
    return any(v is True for v in values) and not any(v is False for v in values)


def storey_elements(model: Any, storey: Any) -> list[Any]:
    """The IfcElements (not ignored, see :func:`element_kind`) that ``storey`` contains."""
    import ifcopenshell.util.element

    get_container = ifcopenshell.util.element.get_container
    return [e for e in model.by_type("IfcElement") if element_kind(e) is not None
            and get_container(e, ifc_class="IfcBuildingStorey") == storey]


def _has_walls(model: Any, storey: Any) -> bool:
    return any(element_kind(e) == "wall" for e in storey_elements(model, storey))


def pick_storey(model: Any, path: str | Path, name: str | None) -> tuple[Any, float]:
    """``(storey, elevation m)``: the storey whose Name (or GlobalId) is ``name``, or by
    default the lowest storey that contains walls. :class:`ScanError` when none fits."""
    found = storeys(model)
    if not found:
        raise ScanError(f"{path}: no building storeys (IfcBuildingStorey) in the model")
    labels = ", ".join(repr(storey_label(s)) for s, _ in found)
    if name is not None:
        for storey, elevation in found:
            if name in (storey.Name, storey.GlobalId):
                return storey, elevation
        raise ScanError(f"{path}: no storey named {name!r} (storeys: {labels})")
    for storey, elevation in found:
        if _has_walls(model, storey):
            return storey, elevation
    raise ScanError(f"{path}: no storey contains walls (storeys: {labels}); "
                    "name the storey to read with storey=...")


class MeshReader:
    """Triangulates elements of one file with one reused ``ifcopenshell.geom`` kernel."""

    def __init__(self, model: Any):
        import ifcopenshell.geom

        settings = ifcopenshell.geom.settings()
        settings.set("use-world-coords", True)
        if hasattr(ifcopenshell.geom, "kernel"):  # ifcopenshell >= 0.9: one reused kernel
            self.create_shape = ifcopenshell.geom.kernel(settings, model).create_shape
        else:
            self.create_shape = lambda element: ifcopenshell.geom.create_shape(settings, element)

    def mesh(self, element: Any) -> tuple[np.ndarray, np.ndarray] | str:
        """``(vertices (N, 3) m world, faces (M, 3))`` of an element, or why it has none."""
        import ifcopenshell.util.shape

        if getattr(element, "Representation", None) is None:
            return "no geometry (no representation)"
        try:
            shape = self.create_shape(element)
        except (RuntimeError, _ifc().Error) as e:
            return f"no geometry ({e})"
        geometry = getattr(shape, "geometry", None)
        if geometry is None:
            return "no geometry (no 3-D body)"
        vertices = np.asarray(ifcopenshell.util.shape.get_vertices(geometry), dtype=float)
        faces = np.asarray(ifcopenshell.util.shape.get_faces(geometry), dtype=int)
        if faces.size == 0 or not np.all(np.isfinite(vertices)):
            return "no geometry (no 3-D body triangles)"
        return vertices.reshape(-1, 3), faces.reshape(-1, 3)


def _filling(reader: MeshReader, element: Any) -> Filling | None:
    """The opening ``element`` fills and its host's meshes, None when either has none."""
    for rel in getattr(element, "FillsVoids", None) or ():
        opening = rel.RelatingOpeningElement
        for void in getattr(opening, "VoidsElements", None) or ():
            hole, host = reader.mesh(opening), reader.mesh(void.RelatingBuildingElement)
            if not isinstance(hole, str) and not isinstance(host, str):
                return Filling(hole[0], hole[1], host[0], host[1])
    return None


def _element_mesh(reader: MeshReader, element: Any) -> ElementMesh | str:
    kind = element_kind(element)
    filling = _filling(reader, element) if any(element.is_a(c) for c in FILLERS) else None
    mesh = reader.mesh(element)
    if isinstance(mesh, str):
        if filling is None:
            return mesh
        mesh = (np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    return ElementMesh(
        global_id=element.GlobalId, ifc_class=element.is_a(), name=element.Name or "",
        kind=kind, vertices=mesh[0], faces=mesh[1],
        voided=bool(getattr(element, "HasOpenings", None)),
        is_open=kind == "door" and door_is_open(element), filling=filling)


def _plates(model: Any, reader: MeshReader, storey: Any, elevation: float) -> tuple:
    """Meshes of the plate-like elements (kind ``slab``) of the storeys other than ``storey``
    at or above ``elevation`` (m), and of no storey."""
    import ifcopenshell.util.element

    levels = {s: z for s, z in storeys(model)}
    out = []
    for element in model.by_type("IfcElement"):
        if element_kind(element) != "slab":
            continue
        owner = ifcopenshell.util.element.get_container(element, ifc_class="IfcBuildingStorey")
        if owner == storey or (owner is not None and levels.get(owner, elevation) < elevation):
            continue
        mesh = _element_mesh(reader, element)
        if not isinstance(mesh, str):
            out.append(mesh)
    return tuple(out)


def read_storey(path: str | Path, storey: str | None = None) -> StoreyModel:
    """Reads one storey of an IFC file: its elements' world meshes (m) and what it skipped.

    ``storey``: a storey's Name or GlobalId; None picks the lowest storey with walls.
    :class:`ScanError` for a missing or unreadable file, no or unknown storey, or a storey
    without elements.
    """
    ifcopenshell = _ifc()
    model = open_ifc(path)
    try:
        chosen, elevation = pick_storey(model, path, storey)
        elements = storey_elements(model, chosen)
        label = storey_label(chosen)
        if not elements:
            raise ScanError(f"{path}: storey {label!r} contains no building elements")
        reader = MeshReader(model)
        meshes, skipped = [], []
        for element in elements:
            mesh = _element_mesh(reader, element)
            if isinstance(mesh, str):
                skipped.append((element.GlobalId, element.is_a(), mesh))
            else:
                meshes.append(mesh)
        plates = _plates(model, reader, chosen, elevation)
    except (ifcopenshell.Error, RuntimeError) as e:
        raise ScanError(f"{path}: cannot read the IFC model ({e})") from None
    if not meshes:
        raise ScanError(f"{path}: no element of storey {label!r} has 3-D geometry")
    return StoreyModel(path=str(path), name=label, global_id=chosen.GlobalId,
                       elevation=elevation, meshes=tuple(meshes), skipped=tuple(skipped),
                       plates=plates)


def element_meshes(path: str | Path, storey: str | None = None) -> tuple[ElementMesh, ...]:
    """The meshes (IFC world frame, metres) of one storey's elements; see :func:`read_storey`."""
    return read_storey(path, storey).meshes
