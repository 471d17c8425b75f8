"""The figure a person checks before flying a scanned room model (matplotlib 2D, Agg backend).

Two panels, both in the levelled room frame, metres, equal aspect:

* **top view** (x-y): the occupancy grid projected over the flight band ``0 <= z <= band``
  (a column is OCCUPIED if any of its voxels in the band is, else UNKNOWN if any is, else FREE),
  the prisms as rectangles coloured by kind (``unknown`` prisms dashed) and labelled with their
  kind and fill ratio, the sensor stations;
* **side view** (x-z): the grid projected over all y the same way, the prisms as x-z rectangles,
  the floor (z = 0) and the flight band's top ``h_max`` (dashed).

:func:`occupancy_views` gives the two projected grids of state codes (the images drawn);
:func:`room_model_figure` builds the figure; :func:`plot_room_model` writes it as a PNG.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ScanError
from ..output.files import save_figure
from ..world.scenario import PRISM_KINDS, RoomSpec
from .occupancy import FREE, OCCUPIED, UNKNOWN, Occupancy

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

STATE_COLOURS = {FREE: "#f7f7f7", UNKNOWN: "#f9c784", OCCUPIED: "#3a3a3a"}
"""Colour (``#rrggbb``) of each projected occupancy state in both panels."""

STATE_NAMES = {FREE: "free", UNKNOWN: "unknown (unseen)", OCCUPIED: "occupied"}
"""Legend text of each occupancy state."""

KIND_COLOURS = {
    "object": "#1f77b4",
    "wall": "#7b3294",
    "unknown": "#d95f02",
    "column": "#2ca02c",
    "slab": "#8c564b",
    "beam": "#d62728",
    "door": "#17becf",
    "stair": "#bcbd22",
    "furniture": "#e377c2",
}
"""Outline colour (``#rrggbb``) of the prisms of each kind of :data:`PRISM_KINDS`."""

MAX_POINTS = 20_000
"""Most scan points drawn (a random subsample of the rest)."""

MAX_LABELS = 40
"""Most prisms labelled in the top view (the largest footprints first)."""

MIN_LABEL_FRACTION = 0.01
"""A prism whose footprint is narrower than this fraction of the top view's width in both x
and y is not labelled."""

FACE_ALPHA = 0.18
"""Opacity of a prism's fill."""

DPI = 110
"""Resolution of the PNG, dots per inch."""

PANEL_WIDTH_IN = 8.0
"""Width of each panel's data area, inches (the heights follow the room's proportions)."""

_TOL = 1e-6  # fraction of a voxel below which an overlap with the band counts as none


def _fail(field: str, value: object, reason: str) -> ScanError:
    return ScanError(f"{field} = {value!r}: {reason}")


def _check_band(band: float) -> float:
    try:
        b = float(band)
    except (TypeError, ValueError):
        raise _fail("band", band, "must be a positive number of metres") from None
    if not (math.isfinite(b) and b > 0):
        raise _fail("band", band, "must be a positive, finite number of metres")
    return b


def _check_occupancy(occupancy: Occupancy) -> None:
    state = np.asarray(occupancy.state)
    if state.ndim != 3:
        raise _fail("occupancy.state", f"array of shape {state.shape}",
                    "must be an (X, Y, Z) array of voxel states")
    voxel = float(occupancy.voxel)
    if not (math.isfinite(voxel) and voxel > 0):
        raise _fail("occupancy.voxel", occupancy.voxel, "must be a positive number of metres")
    if np.asarray(occupancy.origin, float).shape != (3,):
        raise _fail("occupancy.origin", occupancy.origin, "must be a (3,) vector of metres")


def band_weights(occupancy: Occupancy, band: float | None) -> np.ndarray:
    """``(Z,)`` fraction in [0, 1] of each voxel layer's height that lies in ``0 <= z <= band``.

    ``band`` is in metres; None means every layer counts whole (weights all 1).
    """
    _check_occupancy(occupancy)
    nz = np.asarray(occupancy.state).shape[2]
    if band is None:
        return np.ones(nz)
    b = _check_band(band)
    v = float(occupancy.voxel)
    bottom = float(np.asarray(occupancy.origin, float)[2]) + v * np.arange(nz)
    overlap = np.minimum(bottom + v, b) - np.maximum(bottom, 0.0)
    return np.where(overlap > _TOL * v, np.clip(overlap / v, 0.0, 1.0), 0.0)


def _project(state: np.ndarray, axis: int) -> np.ndarray:
    """State codes of ``state`` projected along ``axis``: OCCUPIED wins, then UNKNOWN."""
    out = np.full(state.shape[:axis] + state.shape[axis + 1:], FREE, np.uint8)
    if state.shape[axis] == 0:
        out[...] = UNKNOWN
        return out
    out[np.any(state == UNKNOWN, axis=axis)] = UNKNOWN
    out[np.any(state == OCCUPIED, axis=axis)] = OCCUPIED
    return out


def occupancy_views(occupancy: Occupancy, band: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The two projected grids of voxel state codes drawn by :func:`room_model_figure`.

    Args:
      occupancy: the voxel grid (``state`` of shape ``(X, Y, Z)``).
      band: top of the flight band, metres; the top view uses the voxel layers that overlap
        ``0 <= z <= band`` (None: every layer).

    Returns:
      ``(top, side)``: ``top`` an ``(X, Y)`` uint8 array, ``side`` an ``(X, Z)`` uint8 array of
      UNKNOWN / FREE / OCCUPIED. A column is OCCUPIED if any of its voxels is, else UNKNOWN if
      any is, else FREE; ``top`` projects the band's layers along z (all UNKNOWN when no layer
      overlaps the band: the grid says nothing there), ``side`` every voxel along y.
    """
    state = np.asarray(occupancy.state)
    layers = band_weights(occupancy, band) > 0
    return _project(state[:, :, layers], 2), _project(state, 1)


def band_volumes(occupancy: Occupancy, band: float) -> tuple[float, float]:
    """``(unknown, total)`` volume, m^3, of the grid's voxels inside ``0 <= z <= band`` (metres).

    Voxel layers cut by the band count in proportion to the part inside it.
    """
    w = band_weights(occupancy, band)
    state = np.asarray(occupancy.state)
    cell = float(occupancy.voxel) ** 3
    unknown = np.count_nonzero(state == UNKNOWN, axis=(0, 1)) @ w * cell
    total = state.shape[0] * state.shape[1] * float(w.sum()) * cell
    return float(unknown), float(total)


def _prism_boxes(room: RoomSpec) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(lo (P, 3), hi (P, 3), kinds)`` of the room's prisms, metres."""
    if not room.prisms:
        return np.zeros((0, 3)), np.zeros((0, 3)), []
    c = np.array([np.asarray(p.center, float) for p in room.prisms]).reshape(-1, 3)
    h = np.abs(np.array([np.asarray(p.half, float) for p in room.prisms]).reshape(-1, 3))
    return c - h, c + h, [p.kind if p.kind in KIND_COLOURS else "object" for p in room.prisms]


def _cloud(field: str, value: ArrayLike | None) -> np.ndarray | None:
    if value is None:
        return None
    a = np.asarray(value, float)
    if field == "origins" and a.shape == (3,):
        a = a[None]
    if a.ndim != 2 or a.shape[1] != 3:
        raise _fail(field, f"array of shape {a.shape}", "must be an (N, 3) array of metres")
    return a[np.all(np.isfinite(a), axis=1)]


def _subsample(points: np.ndarray, seed: int = 0) -> np.ndarray:
    if points.shape[0] <= MAX_POINTS:
        return points
    keep = np.random.default_rng(seed).choice(points.shape[0], MAX_POINTS, replace=False)
    return points[np.sort(keep)]


def _limits(lo: np.ndarray, hi: np.ndarray, occupancy: Occupancy | None,
            points: np.ndarray | None, origins: np.ndarray | None,
            z_marks: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (3,), hi (3,))`` of what is drawn, metres, with a small margin."""
    boxes = [lo, hi]
    if occupancy is not None:
        boxes += [b[None] for b in occupancy.bounds()]
    if origins is not None:
        boxes.append(origins)
    if points is not None and points.shape[0]:
        boxes.append(np.percentile(points, [0.5, 99.5], axis=0))
    allpts = np.concatenate([np.reshape(b, (-1, 3)) for b in boxes])
    if not allpts.shape[0]:
        allpts = np.array([[-1.0, -1.0, 0.0], [1.0, 1.0, 0.0]])
    a, b = allpts.min(axis=0), allpts.max(axis=0)
    a[2], b[2] = min(a[2], *z_marks), max(b[2], *z_marks)
    pad = np.maximum(0.02 * (b - a).max(), 0.05)
    return a - pad, b + pad


def _state_image(ax: Axes, codes: np.ndarray, extent: tuple[float, ...]) -> None:
    """Draws an ``(A, B)`` grid of state codes over ``extent`` (first index along x)."""
    palette = np.zeros((3, 3))
    for state, colour in STATE_COLOURS.items():
        palette[state] = [int(colour[i:i + 2], 16) / 255 for i in (1, 3, 5)]
    rgb = palette[np.asarray(codes, np.intp).T]
    ax.imshow(rgb, origin="lower", extent=extent, interpolation="nearest", zorder=0,
              aspect="equal")


def _rgba(colour: str, alpha: float) -> tuple[float, float, float, float]:
    return tuple(int(colour[i:i + 2], 16) / 255 for i in (1, 3, 5)) + (alpha,)


def _draw_prisms(ax: Axes, lo: np.ndarray, hi: np.ndarray, kinds: list[str],
                 dims: tuple[int, int]) -> None:
    """The prisms' ``dims`` faces as one PatchCollection (``unknown`` prisms dashed)."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    if not kinds:
        return
    i, j = dims
    rects = [Rectangle((a[i], a[j]), b[i] - a[i], b[j] - a[j]) for a, b in zip(lo, hi)]
    coll = PatchCollection(
        rects, match_original=False, zorder=2,
        facecolors=[_rgba(KIND_COLOURS[k], FACE_ALPHA) for k in kinds],
        edgecolors=[_rgba(KIND_COLOURS[k], 1.0) for k in kinds],
        linewidths=1.0, linestyles=["--" if k == "unknown" else "-" for k in kinds])
    ax.add_collection(coll)


def _label_text(kind: str, fill: float | None) -> str:
    return kind if fill is None else f"{kind} {float(fill):.2f}"


def _label_prisms(ax: Axes, room: RoomSpec, lo: np.ndarray, hi: np.ndarray,
                  width: float) -> int:
    """Labels the largest footprints of the top view; returns how many prisms are unlabelled."""
    if not room.prisms:
        return 0
    size = hi[:, :2] - lo[:, :2]
    big = np.flatnonzero(size.max(axis=1) >= MIN_LABEL_FRACTION * width)
    area = size[big, 0] * size[big, 1]
    chosen = big[np.argsort(-area, kind="stable")[:MAX_LABELS]]
    for k in chosen:
        p = room.prisms[k]
        cx, cy = (lo[k, :2] + hi[k, :2]) / 2
        ax.text(cx, cy, _label_text(p.kind, p.fill), fontsize=6, ha="center", va="center",
                zorder=5, clip_on=True,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})
    return len(room.prisms) - len(chosen)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _kind_counts(room: RoomSpec) -> str:
    kinds = [p.kind for p in room.prisms]
    parts = [_plural(kinds.count("wall"), "wall"), _plural(kinds.count("object"), "object"),
             _plural(kinds.count("unknown"), "unknown prism")]
    parts += [_plural(kinds.count(k), k) for k in PRISM_KINDS
              if k not in ("wall", "object", "unknown") and k in kinds]
    return ", ".join(parts)


def default_title(room: RoomSpec, occupancy: Occupancy | None, band: float) -> str:
    """The figure's title when none is given: prism counts and the band's unknown volume.

    With ``occupancy`` the unknown volume is that of the grid's UNKNOWN voxels in
    ``0 <= z <= band`` (metres); without, that of the ``unknown`` prisms clipped to the band
    (overlaps counted twice) out of the band over the prisms' x-y bounding box. Volumes in m^3.
    """
    head = f"room model: {_kind_counts(room)}"
    if occupancy is not None:
        unknown, total = band_volumes(occupancy, band)
        return f"{head}\nunknown space {unknown:.1f} m^3 of {total:.1f} m^3 inside the band"
    lo, hi, kinds = _prism_boxes(room)
    if not kinds:
        return f"{head}\nno occupancy grid"
    zlo, zhi = np.clip(lo[:, 2], 0, band), np.clip(hi[:, 2], 0, band)
    vol = np.prod(hi[:, :2] - lo[:, :2], axis=1) * (zhi - zlo)
    unknown = float(vol[np.array(kinds) == "unknown"].sum())
    total = float(np.prod(hi[:, :2].max(axis=0) - lo[:, :2].min(axis=0)) * band)
    return (f"{head}\nunknown prisms {unknown:.1f} m^3 of {total:.1f} m^3 inside the band "
            "(no occupancy grid)")


def _legend_handles(kinds: list[str], occupancy: Occupancy | None, n_points: int | None,
                    n_drawn: int, origins: np.ndarray | None, h_max: float) -> list:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = []
    if occupancy is not None:
        handles += [Patch(facecolor=STATE_COLOURS[s], edgecolor="0.5", label=STATE_NAMES[s])
                    for s in (FREE, UNKNOWN, OCCUPIED)]
    for k in PRISM_KINDS:
        if k in kinds:
            handles.append(Patch(facecolor=_rgba(KIND_COLOURS[k], FACE_ALPHA),
                                 edgecolor=KIND_COLOURS[k], linestyle="--" if k == "unknown"
                                 else "-", label=f"{k} prism"))
    if n_points:
        handles.append(Line2D([], [], ls="", marker=".", color="0.15", ms=3,
                              label=f"points ({n_drawn} of {n_points})"))
    if origins is not None and origins.shape[0]:
        handles.append(Line2D([], [], ls="", marker="^", mfc="#e41a1c", mec="white", ms=7,
                              label="stations"))
    handles.append(Line2D([], [], ls="--", color="0.2", label=f"h_max = {h_max:.2f} m"))
    handles.append(Line2D([], [], ls="-", color="0.4", label="floor (z = 0)"))
    return handles


def _draw_markers(ax: Axes, points: np.ndarray | None, origins: np.ndarray | None,
                  dims: tuple[int, int], labels: bool) -> None:
    i, j = dims
    if points is not None and points.shape[0]:
        ax.scatter(points[:, i], points[:, j], s=0.3, c="0.15", alpha=0.35, lw=0,
                   zorder=1, rasterized=True)
    if origins is not None and origins.shape[0]:
        ax.scatter(origins[:, i], origins[:, j], s=45, marker="^", c="#e41a1c",
                   edgecolors="white", linewidths=0.8, zorder=6)
        if labels:
            for k, o in enumerate(origins):
                ax.annotate(f"station {k}", (o[i], o[j]), xytext=(5, 5),
                            textcoords="offset points", fontsize=7, zorder=6,
                            color="#e41a1c", clip_on=True)


def _panel_heights(lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    """Heights (inches) of the top and side panels' data areas at equal aspect."""
    span = hi - lo
    top = PANEL_WIDTH_IN * span[1] / span[0]
    side = PANEL_WIDTH_IN * span[2] / span[0]
    return float(np.clip(top, 1.5, 9.0)), float(np.clip(side, 1.0, 5.0))


def _axes_style(ax: Axes, lo: np.ndarray, hi: np.ndarray, dims: tuple[int, int],
                name: str) -> None:
    i, j = dims
    ax.set_xlim(lo[i], hi[i])
    ax.set_ylim(lo[j], hi[j])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("yz"[j - 1] + " (m)")
    ax.set_label(name)
    ax.tick_params(labelsize=8)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def room_model_figure(room: RoomSpec, *, occupancy: Occupancy | None = None,
                      points: ArrayLike | None = None, origins: ArrayLike | None = None,
                      title: str = "", band: float | None = None) -> Figure:
    """The two-panel figure of a room model (see the module docstring); the caller closes it.

    Args:
      room: the room model (prisms' ``center`` and ``half`` in metres).
      occupancy: optional voxel grid drawn as the panels' background.
      points: optional ``(N, 3)`` scan points, metres (at most :data:`MAX_POINTS` drawn).
      origins: optional ``(S, 3)`` sensor positions, metres (labelled ``station k``).
      title: the title; empty for :func:`default_title`.
      band: top of the flight band the top view projects, metres (default ``room.h_max``).

    Returns:
      A pyplot figure; ``fig.axes[0]`` (label ``"top"``) is the x-y view and ``fig.axes[1]``
      (label ``"side"``) the x-z view.
    """
    plt = _pyplot()
    b = _check_band(room.h_max if band is None else band)
    if occupancy is not None:
        _check_occupancy(occupancy)
    pts, stations = _cloud("points", points), _cloud("origins", origins)
    drawn = None if pts is None else _subsample(pts)
    lo, hi, kinds = _prism_boxes(room)
    glo, ghi = _limits(lo, hi, occupancy, pts, stations, (0.0, float(room.h_max), b))
    h_top, h_side = _panel_heights(glo, ghi)
    fig = plt.figure(figsize=(PANEL_WIDTH_IN + 3.2, h_top + h_side + 1.8), layout="constrained")
    ax_top, ax_side = fig.subplots(2, 1, height_ratios=[h_top, h_side])
    if occupancy is not None:
        top, side = occupancy_views(occupancy, b)
        olo, ohi = occupancy.bounds()
        _state_image(ax_top, top, (olo[0], ohi[0], olo[1], ohi[1]))
        _state_image(ax_side, side, (olo[0], ohi[0], olo[2], ohi[2]))
    for ax, dims in ((ax_top, (0, 1)), (ax_side, (0, 2))):
        _draw_prisms(ax, lo, hi, kinds, dims)
        _draw_markers(ax, drawn, stations, dims, labels=ax is ax_top)
        _axes_style(ax, glo, ghi, dims, "top" if ax is ax_top else "side")
    ax_side.axhline(room.h_max, ls="--", color="0.2", lw=1.0, zorder=4)
    ax_side.axhline(0.0, ls="-", color="0.4", lw=1.0, zorder=4)
    grid = occupancy is not None
    ax_top.set_title("top view (x-y)" + (f", occupancy over 0 <= z <= {b:.2f} m" if grid
                                         else ""), fontsize=9)
    ax_side.set_title("side view (x-z)" + (", occupancy over all y" if grid else ""), fontsize=9)
    unlabelled = _label_prisms(ax_top, room, lo, hi, float(ghi[0] - glo[0]))
    if unlabelled:
        capped = len(room.prisms) - unlabelled == MAX_LABELS
        fig.supxlabel(f"{unlabelled} small prisms not labelled"
                      + (f" (only the {MAX_LABELS} largest are)" if capped else ""), fontsize=8)
    n_pts = None if pts is None else pts.shape[0]
    n_drawn = 0 if drawn is None else drawn.shape[0]
    handles = _legend_handles(kinds, occupancy, n_pts, n_drawn, stations, float(room.h_max))
    ax_top.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                  borderaxespad=0.0, fontsize=8, frameon=False)
    fig.suptitle(title or default_title(room, occupancy, b), fontsize=10)
    return fig


def plot_room_model(room: RoomSpec, path: str | os.PathLike, *,
                    occupancy: Occupancy | None = None, points: ArrayLike | None = None,
                    origins: ArrayLike | None = None, title: str = "",
                    band: float | None = None) -> None:
    """Writes the PNG of :func:`room_model_figure` to ``path`` (which must end in ``.png``).

    ``points`` ``(N, 3)`` and ``origins`` ``(S, 3)`` are metres, ``band`` the top of the flight
    band in metres (default ``room.h_max``). Raises :class:`~jaxavoid.errors.ScanError` for a
    ``path`` without the ``.png`` suffix or a bad input.
    """
    plt = _pyplot()
    suffix = os.path.splitext(os.fspath(path))[1]
    if suffix.lower() != ".png":
        raise _fail("path", os.fspath(path), f"must end in .png (got suffix {suffix!r})")
    fig = room_model_figure(room, occupancy=occupancy, points=points, origins=origins,
                            title=title, band=band)
    try:
        save_figure(fig, path, dpi=DPI)
    finally:
        plt.close(fig)
