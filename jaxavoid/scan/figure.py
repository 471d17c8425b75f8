"""Figure of a fitted scan: the levelled cloud and the prisms (matplotlib 3D, Agg backend)."""

from __future__ import annotations

import itertools
import os

import numpy as np
from numpy.typing import ArrayLike

from ..output.files import save_figure
from .pipeline import ScanResult

_EDGES = [(a, b) for a, b in itertools.combinations(range(8), 2)
          if bin(a ^ b).count("1") == 1]


def box_edges(lo: ArrayLike, hi: ArrayLike) -> np.ndarray:
    """``(12, 2, 3)`` end points of the edges of the box ``lo..hi`` (metres)."""
    corners = np.array([[(hi if i & 1 << k else lo)[k] for k in range(3)] for i in range(8)])
    return np.array([[corners[a], corners[b]] for a, b in _EDGES])


def plot_scan(result: ScanResult, path: str | os.PathLike, *, max_points: int = 40000,
              title: str = "", seed: int = 0,
              views: tuple = ((30, -60), (90, -90))) -> None:
    """Writes a PNG of ``result`` (a ScanResult): points coloured by label, prisms as boxes.

    One 3D panel per ``(elevation, azimuth)`` in ``views``; walls are grey, objects coloured.
    A view from (nearly) straight above has no z ticks.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    pts, labels = result.points, result.labels
    rng = np.random.default_rng(seed)
    if pts.shape[0] > max_points:
        keep = rng.choice(pts.shape[0], max_points, replace=False)
        pts, labels = pts[keep], labels[keep]
    cmap = plt.get_cmap("tab20")
    colour = np.where(labels[:, None] >= result.n_walls, cmap(labels % 20)[:, :3], 0.75)
    fig = plt.figure(figsize=(7 * len(views), 6))
    lo = pts.min(axis=0)
    hi = pts.max(axis=0)
    for k, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), k + 1, projection="3d")
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=0.3, c=colour, depthshade=False)
        for i, prism in enumerate(result.room.prisms):
            c, h = np.asarray(prism.center), np.asarray(prism.half)
            col = "0.3" if i < result.n_walls else cmap(i % 20)
            ax.add_collection3d(Line3DCollection(box_edges(c - h, c + h), colors=col,
                                                 linewidths=1.2))
        ax.set_box_aspect(np.maximum(hi - lo, 1e-3))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.view_init(elev=elev, azim=azim)
        if abs(elev) >= 75:  # seen from above, the z axis points at the reader: its tick
            ax.set_zticks([])  # labels would stack on one spot
            ax.set_title("top view", fontsize=9)
        else:
            ax.set_zlabel("z (m)")
    n_obj = len(result.room.prisms) - result.n_walls
    fig.suptitle(title or f"{result.n_walls} walls, {n_obj} objects, h_max = "
                 f"{result.room.h_max:.2f} m")
    fig.tight_layout()
    save_figure(fig, path, dpi=90)
    plt.close(fig)
