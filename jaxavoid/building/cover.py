"""Axis-aligned boxes whose union covers a triangle mesh, in the mesh's own coordinates.

Boxes are ``(K, 2, 3)`` arrays: ``boxes[k, 0]`` the lower corner and ``boxes[k, 1]`` the upper
corner of box ``k``, metres. Every cover is conservative: every point of every triangle (and,
for a closed mesh, every point inside it) lies in the union of the boxes.

* An element aligned with the axes within ``tolerance`` metres (its horizontal direction,
  see :func:`~jaxavoid.building.direction.horizontal_direction`, tilts its bounding box by at
  most that much) gets its bounding box.
* With ``exact=True`` an orthogonal mesh (every face normal to one of its own axes, e.g. a
  wall with door openings cut out) is first split, in its own orientation, into the exact
  boxes of its solid, so its holes stay free; each such box is then treated as above, or
  sliced as below with a share of the ``max_boxes`` budget.
* Any other element is sliced across its long horizontal axis into ``k`` pieces, each piece
  boxed; ``k`` is the smallest that keeps the boxes' total volume within
  :data:`VOLUME_FACTOR` of the mesh's volume, else (up to ``max_boxes``) the one with the
  least total volume.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .direction import QUARTER, horizontal_direction, rotate_z

VOLUME_FACTOR = 1.5
"""A sliced cover stops at the first ``k`` whose boxes' total volume is at most this many
times the element's volume."""
MAX_CELLS = 4096
"""Most grid cells an exact (orthogonal) decomposition may test; beyond it, one box."""
_CHUNK = 2_000_000


def bounds(points: ArrayLike) -> np.ndarray:
    """``(2, 3)`` lower and upper corners (m) of the bounding box of ``(N, 3)`` points."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    return np.stack([points.min(axis=0), points.max(axis=0)])


def box_volume(boxes: ArrayLike, floor: float = 0.0) -> float:
    """Total volume (m^3) of ``(K, 2, 3)`` boxes, each side taken as at least ``floor`` (m)."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 2, 3)
    return float(np.sum(np.prod(np.maximum(boxes[:, 1] - boxes[:, 0], floor), axis=1)))


def mesh_volume(vertices: ArrayLike, faces: ArrayLike) -> float:
    """Enclosed volume (m^3) of a closed triangle mesh (``(N, 3)`` m, ``(M, 3)`` indices)."""
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces, dtype=int)]
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    return float(abs(signed.sum()) / 6.0)


def box_corners(box: ArrayLike) -> np.ndarray:
    """``(8, 3)`` corners (m) of one ``(2, 3)`` box."""
    box = np.asarray(box, dtype=float)
    index = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return box[index, np.arange(3)]


def box_mesh(box: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(8, 3)`` vertices (m) and ``(12, 3)`` outward triangles of one ``(2, 3)`` box."""
    faces = np.array([[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
                      [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]])
    return box_corners(box), faces


def inside_boxes(points: ArrayLike, boxes: ArrayLike, slack: float = 1e-9) -> np.ndarray:
    """``(N,)`` bool: whether each of ``(N, 3)`` points (m) lies in at least one of
    ``(K, 2, 3)`` boxes, grown by ``slack`` metres."""
    points = np.asarray(points, dtype=float).reshape(-1, 1, 3)
    boxes = np.asarray(boxes, dtype=float).reshape(1, -1, 2, 3)
    inside = (points >= boxes[:, :, 0] - slack) & (points <= boxes[:, :, 1] + slack)
    return np.any(np.all(inside, axis=2), axis=1)


def cover_mesh(vertices: ArrayLike, faces: ArrayLike, *, max_boxes: int = 8,
               tolerance: float = 0.05, exact: bool = False,
               factor: float = VOLUME_FACTOR) -> np.ndarray:
    """``(K, 2, 3)`` axis-aligned boxes (``1 <= K <= max_boxes``) covering a triangle mesh.

    ``vertices`` ``(N, 3)`` (m) in the frame whose axes the boxes follow, ``faces`` ``(M, 3)``
    vertex indices. ``tolerance`` (m): how far the element's bounding box may stick out of
    its own oriented box for the element to count as aligned (one box). ``exact``: first
    split an orthogonal mesh, in its own orientation, into the exact boxes of its solid, so
    holes (door openings) stay free; an off-axis element's parts are then sliced in turn,
    sharing the ``max_boxes`` budget by length. See the module docstring for the rule.
    """
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    faces = np.asarray(faces, dtype=int).reshape(-1, 3)
    if len(faces) == 0:
        raise ValueError("cover_mesh needs a mesh with at least one triangle")
    used = vertices[np.unique(faces)]
    delta = horizontal_direction(vertices, faces)
    span = np.ptp(rotate_z(used, -delta), axis=0)
    aligned = max(span[0], span[1]) * abs(math.sin(delta)) <= tolerance
    parts = orthogonal_boxes(rotate_z(vertices, -delta), faces, max_boxes) if exact else None
    if parts is not None and len(parts) > 1:
        if aligned:
            return np.stack([bounds(rotate_z(box_corners(b), delta)) for b in parts])
        return _sliced_parts(parts, delta, max_boxes, tolerance, factor)
    if aligned:
        return bounds(used)[None]
    axis = delta if span[0] >= span[1] else delta + QUARTER
    return sliced_cover(vertices, faces, axis, max_boxes=max_boxes, tolerance=tolerance,
                        factor=factor)


def _sliced_parts(parts: np.ndarray, delta: float, max_boxes: int, tolerance: float,
                  factor: float) -> np.ndarray:
    """Sliced covers of boxes given in a frame turned by ``delta`` (rad): each gets one box
    plus a share, by its horizontal length, of the ``max_boxes - len(parts)`` left over."""
    spans = parts[:, 1] - parts[:, 0]
    longest = np.max(spans[:, :2], axis=1)
    extra = max(0, max_boxes - len(parts))
    budgets = 1 + np.floor(extra * longest / max(float(longest.sum()), 1e-300)).astype(int)
    out = []
    for part, budget, span in zip(parts, budgets, spans, strict=True):
        corners, box_faces = box_mesh(part)
        axis = delta if span[0] >= span[1] else delta + QUARTER
        out.append(sliced_cover(rotate_z(corners, delta), box_faces, axis,
                                max_boxes=int(budget), tolerance=tolerance, factor=factor))
    return np.concatenate(out)


def sliced_cover(vertices: ArrayLike, faces: ArrayLike, axis: float, *, max_boxes: int,
                 tolerance: float, factor: float = VOLUME_FACTOR) -> np.ndarray:
    """``(K, 2, 3)`` boxes of the mesh cut into ``K`` equal slices across direction ``axis``
    (rad, horizontal): ``K`` is the smallest in ``1..max_boxes`` whose boxes' total volume is
    at most ``factor`` times the mesh's volume (sides under ``tolerance`` m count as that),
    else the one with the least total volume (slicing a thick element can only add volume)."""
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    faces = np.asarray(faces, dtype=int).reshape(-1, 3)
    direction = np.array([math.cos(axis), math.sin(axis)])
    whole = bounds(vertices[np.unique(faces)])
    own = rotate_z(vertices[np.unique(faces)], -axis)
    reference = mesh_volume(vertices, faces)
    oriented = float(np.prod(np.maximum(np.ptp(own, axis=0), tolerance)))
    if reference < 1e-3 * oriented:
        reference = oriented
    best, least = whole[None], box_volume(whole[None], tolerance)
    for k in range(2, max(1, max_boxes) + 1):
        if least <= factor * reference:
            break
        boxes = slice_boxes(vertices, faces, direction, k)
        if box_volume(boxes, tolerance) < least:
            best, least = boxes, box_volume(boxes, tolerance)
    return best


def _edges(faces: np.ndarray) -> np.ndarray:
    pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(pairs, axis=1), axis=0)


def slice_boxes(vertices: ArrayLike, faces: ArrayLike, direction: ArrayLike,
                k: int) -> np.ndarray:
    """Boxes of the ``k`` equal slices of a mesh across the horizontal unit ``direction``.

    Each slice's box bounds the triangles clipped to the slice: the mesh vertices in it
    and the points where edges cross its two cutting planes. ``(K, 2, 3)`` m, ``K <= k``
    (an empty slice of a mesh with a gap gives no box).
    """
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    faces = np.asarray(faces, dtype=int).reshape(-1, 3)
    used = np.unique(faces)
    along = vertices[:, :2] @ np.asarray(direction, dtype=float)
    cuts = np.linspace(along[used].min(), along[used].max(), k + 1)
    edges = _edges(faces)
    pa, pb = vertices[edges[:, 0]], vertices[edges[:, 1]]
    sa, sb = along[edges[:, 0]], along[edges[:, 1]]
    crossings = []
    for cut in cuts:
        cross = (sa - cut) * (sb - cut) < 0
        t = (cut - sa[cross]) / (sb[cross] - sa[cross])
        crossings.append(pa[cross] + t[:, None] * (pb[cross] - pa[cross]))
    boxes = []
    for i in range(k):
        inside = used[(along[used] >= cuts[i]) & (along[used] <= cuts[i + 1])]
        points = np.concatenate([vertices[inside], crossings[i], crossings[i + 1]])
        if len(points):
            boxes.append(bounds(points))
    return np.stack(boxes)


def _clusters(values: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest value of each run of sorted ``values`` whose gaps are <= eps."""
    values = np.sort(values)
    breaks = np.flatnonzero(np.diff(values) > eps)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(values) - 1]])
    return values[starts], values[ends]


def winding_numbers(points: ArrayLike, vertices: ArrayLike, faces: ArrayLike) -> np.ndarray:
    """``(N,)`` generalised winding numbers of ``(N, 3)`` points (m) with respect to a
    triangle mesh (``(V, 3)`` m, ``(M, 3)`` indices): about +-1 inside a closed mesh, 0 out."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces, dtype=int)]
    out = np.zeros(len(points))
    step = max(1, _CHUNK // max(1, len(tri)))
    for start in range(0, len(points), step):
        p = points[start:start + step, None, None, :]
        a, b, c = (tri[None, :, i, :] - p[:, :, 0, :] for i in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
        numerator = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        denominator = (la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc
                       + np.einsum("ijk,ijk->ij", a, c) * lb + np.einsum("ijk,ijk->ij", b, c) * la)
        out[start:start + step] = np.sum(np.arctan2(numerator, denominator), axis=1) / (2 * np.pi)
    return out


def orthogonal_boxes(vertices: ArrayLike, faces: ArrayLike,
                     max_boxes: int) -> np.ndarray | None:
    """The exact boxes of a closed orthogonal mesh's solid, or None when the mesh is not
    orthogonal (a face not normal to an axis), too complex (over :data:`MAX_CELLS` grid
    cells) or encloses nothing.

    The distinct vertex coordinates of each axis cut the bounding box into a grid of cells,
    each wholly inside or outside; inside cells (winding number above 1/2) are merged
    greedily into boxes, and those merged pairwise (the pair adding least volume) down to
    ``max_boxes``. ``(K, 2, 3)`` m.
    """
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    faces = np.asarray(faces, dtype=int).reshape(-1, 3)
    used = vertices[np.unique(faces)]
    eps = 1e-6 * max(1.0, float(np.max(np.ptp(used, axis=0))))
    tri = vertices[faces]
    if not np.all(np.any(np.ptp(tri, axis=1) <= eps, axis=1)):
        return None
    grids = [_clusters(used[:, axis], eps) for axis in range(3)]
    shape = tuple(len(low) - 1 for low, _ in grids)
    if min(shape) < 1 or math.prod(shape) > MAX_CELLS:
        return None
    mids = [0.5 * (high[:-1] + low[1:]) for low, high in grids]
    centres = np.stack(np.meshgrid(*mids, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = (np.abs(winding_numbers(centres, vertices, faces)) > 0.5).reshape(shape)
    if not inside.any():
        return None
    boxes = []
    for (i0, i1), (j0, j1), (k0, k1) in merge_cells(inside):
        boxes.append([[grids[0][0][i0], grids[1][0][j0], grids[2][0][k0]],
                      [grids[0][1][i1 + 1], grids[1][1][j1 + 1], grids[2][1][k1 + 1]]])
    return merge_boxes(np.asarray(boxes, dtype=float), max_boxes)


def merge_cells(inside: np.ndarray) -> list[tuple[tuple[int, int], ...]]:
    """Greedy cover of the True cells of a 3-D bool grid by blocks of cells: each block is
    ``((i0, i1), (j0, j1), (k0, k1))``, inclusive index ranges, grown along x, then y, then z."""
    todo = np.array(inside, dtype=bool)
    nx, ny, nz = todo.shape
    blocks = []
    for k in range(nz):
        for j in range(ny):
            for i in range(nx):
                if not todo[i, j, k]:
                    continue
                i1, j1, k1 = i, j, k
                while i1 + 1 < nx and todo[i1 + 1, j, k]:
                    i1 += 1
                while j1 + 1 < ny and todo[i:i1 + 1, j1 + 1, k].all():
                    j1 += 1
                while k1 + 1 < nz and todo[i:i1 + 1, j:j1 + 1, k1 + 1].all():
                    k1 += 1
                todo[i:i1 + 1, j:j1 + 1, k:k1 + 1] = False
                blocks.append(((i, i1), (j, j1), (k, k1)))
    return blocks


def merge_boxes(boxes: ArrayLike, max_boxes: int) -> np.ndarray:
    """``(K, 2, 3)`` boxes merged pairwise into their joint bounding box, always the pair whose
    merge adds the least volume, until at most ``max_boxes`` remain (the union only grows)."""
    boxes = [np.asarray(b, dtype=float) for b in np.asarray(boxes, dtype=float).reshape(-1, 2, 3)]
    while len(boxes) > max(1, max_boxes):
        best = None
        for a in range(len(boxes)):
            for b in range(a + 1, len(boxes)):
                joint = np.stack([np.minimum(boxes[a][0], boxes[b][0]),
                                  np.maximum(boxes[a][1], boxes[b][1])])
                added = box_volume(joint) - box_volume(boxes[a]) - box_volume(boxes[b])
                if best is None or added < best[0]:
                    best = (added, a, b, joint)
        _, a, b, joint = best
        boxes = [box for i, box in enumerate(boxes) if i not in (a, b)] + [joint]
    return np.stack(boxes)
