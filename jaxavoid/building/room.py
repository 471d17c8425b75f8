"""One storey of an IFC building model as a room of axis-aligned prisms.

The room frame: z up, z = 0 at the storey's floor level (its elevation, metres), x and y along
the building's dominant wall directions. ``yaw`` is the angle (rad, in ``[-pi/4, pi/4]``) of
the room's x axis in the IFC world frame: the length-weighted dominant direction, modulo 90
degrees, of the storey's walls (each wall's direction from the normals of its vertical
faces); 0 for a storey without walls. The room frame's origin lies below the world origin.

Elements become prisms by kind (see :data:`~jaxavoid.building.ifc.KINDS`), each covered by
:func:`~jaxavoid.building.cover.cover_mesh` (one box when aligned with the room axes; an
off-axis element is covered by up to ``max_boxes_per_element`` boxes; an element with openings
cut out, e.g. a wall with doors, is first split into the exact boxes of its solid in its own
orientation, so its holes stay free). Particular cases:

* Plates (slabs, roofs, floor/ceiling coverings): one whose top is within ``tolerance`` of the
  floor is the floor (skipped). One above the floor that covers at least
  :data:`CEILING_COVER` of the walls' footprint is a ceiling (skipped): the lowest ceiling
  underside, among this storey's plates and those of the storeys above, bounds the room and
  gives ``h_max = ceiling - clearance``. Any other plate (a mezzanine) is a ``slab`` prism.
* Beams and other hanging elements keep their true extent (they do not reach the floor).
* Doors: an open door (see :data:`~jaxavoid.building.ifc.OPEN_PROPERTY`) gives no prism,
  and the hole its opening cuts in the wall stays free. A closed door, and any window, is
  covered together with the part of its opening that lies inside the voided wall's box (both
  taken in the opening's own orientation), so it fills the hole.
* Elements entirely below the floor or above the ceiling are skipped, with the reason.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScanError
from ..world.scenario import Prism, RoomSpec
from .cover import bounds, box_mesh, cover_mesh
from .direction import dominant_angle, horizontal_direction, horizontal_extent, rotate_z
from .ifc import ElementMesh, Filling, StoreyModel, read_storey

CEILING_COVER = 0.5
"""Least fraction of the walls' horizontal bounding box (room frame) that a plate above the
floor must cover to count as a ceiling rather than a mezzanine."""


class ElementPrisms(NamedTuple):
    """An element that became prisms: GlobalId, IFC class, kind, indices into the prisms."""

    global_id: str
    ifc_class: str
    kind: str
    prisms: tuple


class Skipped(NamedTuple):
    """An element that gave no prism: GlobalId, IFC class and why."""

    global_id: str
    ifc_class: str
    reason: str


@dataclasses.dataclass(frozen=True)
class IfcRoom:
    """One storey of an IFC model as a room.

    Attributes:
      room: the :class:`~jaxavoid.world.scenario.RoomSpec`, in the room frame (metres).
      storey: the storey's name. elevation: its floor level, metres, IFC world z.
      yaw: rotation (rad) of the room frame's x axis about the world z axis.
      transform: ``(4, 4)`` homogeneous matrix from room-frame to IFC world coordinates (m).
      elements: one :class:`ElementPrisms` per element that gave prisms.
      skipped: one :class:`Skipped` per element that gave none (floor, ceiling, open door,
        no geometry, ...).
      ceiling: height (m, room frame) of the ceiling's underside; None when none was found.
    """

    room: RoomSpec
    storey: str
    elevation: float
    yaw: float
    transform: np.ndarray = dataclasses.field(compare=False)
    elements: tuple
    skipped: tuple
    ceiling: float | None = None


def room_transform(yaw: float, elevation: float) -> np.ndarray:
    """``(4, 4)`` room-frame -> world matrix: rotation ``yaw`` (rad) about z, then ``elevation``
    (m) up."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, elevation],
                     [0.0, 0.0, 0.0, 1.0]])


def world_to_room(points: ArrayLike, transform: ArrayLike) -> np.ndarray:
    """``(N, 3)`` IFC world points (m) in the room frame of ``transform`` (room -> world)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    inverse = np.linalg.inv(np.asarray(transform, dtype=float))
    return points @ inverse[:3, :3].T + inverse[:3, 3]


def room_yaw(walls: list[ElementMesh] | tuple) -> float:
    """The length-weighted dominant direction (rad, modulo 90 degrees) of wall meshes."""
    angles, lengths = [], []
    for wall in walls:
        angle = horizontal_direction(wall.vertices, wall.faces)
        angles.append(angle)
        lengths.append(max(horizontal_extent(wall.vertices[np.unique(wall.faces)], angle)))
    return dominant_angle(angles, lengths)


def _check_options(path, h_max, clearance, max_boxes, tolerance) -> None:
    def bad(name, value, reason):
        raise ScanError(f"{path}: {name} = {value!r}: {reason}")

    if h_max is not None and not (isinstance(h_max, (int, float)) and math.isfinite(h_max)
                                  and h_max > 0):
        bad("h_max", h_max, "must be a finite number > 0 (metres)")
    if not (isinstance(clearance, (int, float)) and math.isfinite(clearance) and clearance >= 0):
        bad("clearance", clearance, "must be a finite number >= 0 (metres)")
    if isinstance(max_boxes, bool) or not isinstance(max_boxes, int) or max_boxes < 1:
        bad("max_boxes_per_element", max_boxes, "must be an integer >= 1")
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance > 0):
        bad("tolerance", tolerance, "must be a finite number > 0 (metres)")


@dataclasses.dataclass(frozen=True)
class _Frame:
    """The room frame of one storey and what classifies its elements."""

    transform: np.ndarray
    footprint: np.ndarray  # (2, 2) xy bounds of the walls, room frame, m
    tolerance: float
    ceiling: float | None = None

    def points(self, vertices):
        return world_to_room(vertices, self.transform)

    def covers(self, vertices) -> bool:
        """Whether room-frame points span at least CEILING_COVER of the footprint."""
        if len(vertices) == 0:
            return False
        lo = np.maximum(vertices[:, :2].min(axis=0), self.footprint[0])
        hi = np.minimum(vertices[:, :2].max(axis=0), self.footprint[1])
        area = float(np.prod(np.maximum(hi - lo, 0.0)))
        full = float(np.prod(np.maximum(self.footprint[1] - self.footprint[0], 1e-9)))
        return area >= CEILING_COVER * full


def _footprint(meshes, transform) -> np.ndarray:
    """``(2, 2)`` xy bounds (m, room frame) of meshes; zeros when there are none."""
    points = [world_to_room(m.vertices, transform) for m in meshes if len(m.faces)]
    return bounds(np.concatenate(points))[:, :2] if points else np.zeros((2, 2))


def _ceiling(frame: _Frame, plates) -> float | None:
    """The lowest underside (m, room frame) of the plates above the floor that cover the
    walls' footprint; None when there is none."""
    heights = []
    for plate in plates:
        points = frame.points(plate.vertices)
        if len(points) and points[:, 2].min() > frame.tolerance and frame.covers(points):
            heights.append(float(points[:, 2].min()))
    return min(heights) if heights else None


def _with_filling(points, faces, filling: Filling, frame: _Frame):
    """A door's or window's room-frame mesh plus the box of its opening inside the wall."""
    hole = frame.points(filling.opening_vertices)
    host = frame.points(filling.host_vertices)[np.unique(filling.host_faces)]
    angle = horizontal_direction(hole, filling.opening_faces)
    hole_box = bounds(rotate_z(hole[np.unique(filling.opening_faces)], -angle))
    host_box = bounds(rotate_z(host, -angle))
    lo, hi = np.maximum(hole_box[0], host_box[0]), np.minimum(hole_box[1], host_box[1])
    if not np.all(hi > lo):
        return points, faces
    corners, box_faces = box_mesh(np.stack([lo, hi]))
    return (np.concatenate([points, rotate_z(corners, angle)]),
            np.concatenate([faces, box_faces + len(points)]))


def _classify(mesh: ElementMesh, points: np.ndarray, frame: _Frame) -> str | None:
    """Why an element gives no prism (room-frame ``points``), or None when it gives some."""
    if mesh.kind == "door" and mesh.is_open:
        return "open door (IsOpen = true): its opening is free space"
    if len(points) == 0:
        return None
    bottom, top = float(points[:, 2].min()), float(points[:, 2].max())
    tol = frame.tolerance
    if top <= tol:
        what = "floor at the storey's floor level" if mesh.kind == "slab" else (
            "below the storey's floor")
        return f"{what} (top at z = {top:.3f} m)"
    if mesh.kind == "slab" and bottom > tol and frame.covers(points) and (
            frame.ceiling is None or bottom <= frame.ceiling + tol):
        return f"ceiling (underside at z = {bottom:.3f} m)"
    if frame.ceiling is not None and bottom >= frame.ceiling - tol:
        return f"above the ceiling (bottom at z = {bottom:.3f} m)"
    return None


def _outward(box: np.ndarray) -> tuple[tuple, tuple]:
    """Centre and half sizes (m) of a box, its corners rounded outward to the micrometre."""
    lo = np.floor((box[0] + 1e-9) * 1e6) / 1e6
    hi = np.ceil((box[1] - 1e-9) * 1e6) / 1e6
    hi = np.maximum(hi, lo)
    centre = tuple(round(float(v), 7) for v in 0.5 * (lo + hi))
    half = tuple(round(float(v), 7) for v in 0.5 * (hi - lo))
    return centre, half


def _element_boxes(mesh: ElementMesh, frame: _Frame, max_boxes: int) -> np.ndarray | str:
    """The room-frame boxes ``(K, 2, 3)`` of one element, or why it gives none."""
    points = frame.points(mesh.vertices)
    reason = _classify(mesh, points, frame)
    if reason is not None:
        return reason
    faces = mesh.faces
    if mesh.filling is not None:
        points, faces = _with_filling(points, faces, mesh.filling, frame)
    if len(faces) == 0:
        return "no geometry (and no opening to fill)"
    return cover_mesh(points, faces, max_boxes=max_boxes, tolerance=frame.tolerance,
                      exact=mesh.voided)


def _prisms(data: StoreyModel, frame: _Frame, max_boxes: int):
    """Prisms, :class:`ElementPrisms` and :class:`Skipped` of a storey's elements."""
    prisms, elements, skipped = [], [], [Skipped(*s) for s in data.skipped]
    counts: dict[str, int] = {}
    for mesh in data.meshes:
        boxes = _element_boxes(mesh, frame, max_boxes)
        if isinstance(boxes, str):
            skipped.append(Skipped(mesh.global_id, mesh.ifc_class, boxes))
            continue
        first = len(prisms)
        for box in boxes:
            counts[mesh.kind] = counts.get(mesh.kind, 0) + 1
            centre, half = _outward(box)
            name = f"{mesh.kind} {counts[mesh.kind]}: {mesh.name or mesh.global_id}"
            prisms.append(Prism(name=name, center=centre, half=half, kind=mesh.kind))
        elements.append(ElementPrisms(mesh.global_id, mesh.ifc_class, mesh.kind,
                                      tuple(range(first, len(prisms)))))
    return prisms, elements, skipped


def ifc_to_room(path: str | Path, *, storey: str | None = None, h_max: float | None = None,
                clearance: float = 0.3, max_boxes_per_element: int = 8,
                tolerance: float = 0.05) -> IfcRoom:
    """Reads one storey of an IFC building model as a room of axis-aligned prisms.

    Args:
      path: the ``.ifc`` file.
      storey: the storey's Name (or GlobalId); None picks the lowest storey with walls.
      h_max: top of the flight band, metres above the storey floor; None takes the ceiling's
        underside minus ``clearance`` (see the module docstring).
      clearance: metres, the room's ``clearance`` (added to every prism's half sizes).
      max_boxes_per_element: most prisms one element may become.
      tolerance: metres: how far an element's box may exceed its true extent for it to count
        as aligned with the room axes; also the floor/ceiling level tolerance.

    Returns the :class:`IfcRoom`. Raises :class:`~jaxavoid.errors.ScanError` (``"<path>:
    <reason>"``) for a missing or unreadable file, no or unknown storey, a storey without
    elements or walls, bad options, or no ceiling when ``h_max`` is None.
    """
    _check_options(path, h_max, clearance, max_boxes_per_element, tolerance)
    data = read_storey(path, storey)
    walls = [m for m in data.meshes if m.kind == "wall" and len(m.faces)]
    yaw = room_yaw(walls)
    transform = room_transform(yaw, data.elevation)
    frame = _Frame(transform, _footprint(walls or data.meshes, transform), float(tolerance))
    plates = [m for m in data.meshes if m.kind == "slab"] + list(data.plates)
    frame = dataclasses.replace(frame, ceiling=_ceiling(frame, plates))
    if h_max is None:
        if frame.ceiling is None:
            raise ScanError(f"{path}: storey {data.name!r} has no ceiling (no slab, roof or "
                            "ceiling covering over its walls); give h_max (metres)")
        h_max = frame.ceiling - clearance
        if h_max <= 0:
            raise ScanError(f"{path}: the ceiling at z = {frame.ceiling:.3f} m minus the "
                            f"clearance {clearance} m leaves no room; give h_max (metres)")
    prisms, elements, skipped = _prisms(data, frame, max_boxes_per_element)
    room = RoomSpec(h_max=float(h_max), clearance=float(clearance), prisms=tuple(prisms),
                    path=str(path))
    return IfcRoom(room=room, storey=data.name, elevation=data.elevation, yaw=yaw,
                   transform=transform, elements=tuple(elements), skipped=tuple(skipped),
                   ceiling=frame.ceiling)
