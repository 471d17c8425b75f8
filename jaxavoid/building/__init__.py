"""IFC building models to room files: one storey's elements as axis-aligned prisms.

:func:`ifc_to_room` reads an ``.ifc`` file with ifcopenshell, picks a storey, triangulates its
elements (walls, columns, beams, slabs, doors, stairs, furniture, ...) in metres, turns the
world so the dominant walls run along x and y, and covers every element with axis-aligned
boxes; ``save_room(result.room, path)`` writes the room file. See :mod:`.room` for the rules
(storey frame, floor and ceiling, open and closed doors) and :mod:`.cover` for the boxes.
"""

from .cover import VOLUME_FACTOR, box_volume, cover_mesh, inside_boxes, mesh_volume
from .direction import dominant_angle, horizontal_direction
from .ifc import OPEN_PROPERTY, ElementMesh, StoreyModel, element_meshes, read_storey
from .room import (
    CEILING_COVER,
    ElementPrisms,
    IfcRoom,
    Skipped,
    ifc_to_room,
    room_transform,
    world_to_room,
)

__all__ = [
    "CEILING_COVER", "OPEN_PROPERTY", "VOLUME_FACTOR", "ElementMesh", "ElementPrisms",
    "IfcRoom", "Skipped", "StoreyModel", "box_volume", "cover_mesh", "dominant_angle",
    "element_meshes", "horizontal_direction", "ifc_to_room", "inside_boxes", "mesh_volume",
    "read_storey", "room_transform", "world_to_room",
]
