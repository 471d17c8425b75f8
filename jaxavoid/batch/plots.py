"""Figures of batch runs (matplotlib, Agg backend): sweep heat maps, collision probability."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ..output.files import save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .weight_sweep import SweepResult


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def robust_limits(values: npt.ArrayLike,
                  fence: float = 3.0) -> tuple[float, float] | tuple[None, None]:
    """Colour limits ``(vmin, vmax)`` that leave far outliers out (Tukey's outer fences).

    The limits are the smallest and largest finite values within ``fence`` interquartile
    ranges of the quartiles, so one outlier no longer flattens the scale (its cell takes the end
    colour and the colour bar gets an arrow). Returns ``(None, None)`` without finite values.
    """
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None, None
    q1, q3 = np.percentile(v, [25.0, 75.0])
    inner = v[(v >= q1 - fence * (q3 - q1)) & (v <= q3 + fence * (q3 - q1))]
    lo, hi = float(inner.min()), float(inner.max())
    if hi <= lo:  # (nearly) all equal: the full range, never an empty one
        lo, hi = float(v.min()), float(max(v.max(), v.min() + 1e-9))
    return lo, hi


def sweep_heatmap(result: SweepResult, column: str, path: str | Path | None = None, *,
                  title: str | None = None, label: str | None = None,
                  ax: Axes | None = None) -> Figure:
    """Heat map of a sweep table column over the ``(a, b)`` grid.

    Cells whose solve did not converge have no plan: they are left blank and marked with a red
    cross, and the legend below the axes counts them by status. The colour scale leaves far
    outliers out (:func:`robust_limits`); cells beyond it take the end colours and the colour
    bar gets arrows. Returns the figure; saves it to ``path`` when given.
    """
    plt = _pyplot()
    values = result.grid_of(column).astype(float)
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.0, 5.0), layout="constrained")
    else:
        fig = ax.figure
    # One cell per grid value (the grids are often logarithmic), labelled with the values.
    na, nb = len(result.a_values), len(result.b_values)
    vmin, vmax = robust_limits(values)
    finite = values[np.isfinite(values)]
    extend = "neither"
    if finite.size:
        below, above = bool(finite.min() < vmin), bool(finite.max() > vmax)
        extend = {(True, True): "both", (True, False): "min", (False, True): "max"}.get(
            (below, above), "neither")
    mesh = ax.pcolormesh(np.arange(nb + 1) - 0.5, np.arange(na + 1) - 0.5,
                         np.ma.masked_invalid(values), shading="flat", cmap="viridis",
                         vmin=vmin, vmax=vmax)
    fig.colorbar(mesh, ax=ax, label=label or column, extend=extend)
    step_b, step_a = max(1, nb // 12), max(1, na // 12)
    ax.set_xticks(np.arange(0, nb, step_b), [f"{v:g}" for v in result.b_values[::step_b]])
    ax.set_yticks(np.arange(0, na, step_a), [f"{v:g}" for v in result.a_values[::step_a]])
    failed = ~np.asarray(result.grid_of("converged"), bool)
    if failed.any():
        names = result.grid_of("status_name")[failed]
        kinds, counts = np.unique(names, return_counts=True)
        why = ", ".join(f"{k} {c}" for k, c in zip(kinds, counts, strict=True))
        i, j = np.nonzero(failed)
        ax.scatter(j, i, marker="x", color="red", s=40, linewidths=1.5,
                   label=f"not converged, no plan ({why})")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=8, frameon=False)
    ax.set_xlim(-0.5, nb - 0.5)
    ax.set_ylim(-0.5, na - 0.5)
    ax.set_xlabel("b (deviation weight, 1/m$^2$)")
    ax.set_ylabel("a (time weight, 1/s$^2$)")
    ax.set_title(title or column)
    if own:
        if path is not None:
            save_figure(fig, path, dpi=120)
            plt.close(fig)
    return fig


def save_sweep_figures(result: SweepResult, out_dir: str | Path,
                       stem: str = "sweep") -> dict[str, Path]:
    """``stem_tf.png`` and ``stem_deviation.png`` heat maps in ``out_dir`` (grid sweeps)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "tf": out_dir / f"{stem}_tf.png",
        "deviation": out_dir / f"{stem}_deviation.png",
    }
    sweep_heatmap(result, "tf", paths["tf"], title="maneuver duration tf", label="tf (s)")
    sweep_heatmap(result, "max_lateral_deviation", paths["deviation"],
                  title="max lateral deviation", label="deviation (m)")
    return paths


def collision_plot(summary: dict, path: str | Path | None = None, *,
                   which: Sequence[str] = ("violation", "collision")) -> Figure:
    """Probability against sigma with confidence intervals, one line per inflation k.

    ``summary`` is :attr:`MonteCarloResult.summary`. Returns the figure; saves it to ``path``.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(which), figsize=(5.2 * len(which) + 1.0, 4.0), squeeze=False,
                             layout="constrained")
    sig = np.asarray(summary["sigma"], float)
    ks = np.asarray(summary["inflation"], float)
    titles = {
        "violation": "safety-distance violation\n(true distance < d_safety)",
        "collision": "physical collision\n(true distance < r_uav + r_obstacle)",
    }
    for ax, kind in zip(axes[0], which, strict=True):
        for k in np.unique(ks):
            sel = ks == k
            order = np.argsort(sig[sel])
            x = sig[sel][order]
            p = np.asarray(summary[f"p_{kind}"])[sel][order]
            lo = np.asarray(summary[f"p_{kind}_lo"])[sel][order]
            hi = np.asarray(summary[f"p_{kind}_hi"])[sel][order]
            ax.errorbar(x, p, yerr=[np.maximum(p - lo, 0), np.maximum(hi - p, 0)], marker="o",
                        capsize=3, label=f"k = {k:g}")
        ax.set_xlabel("sensor noise sigma (m)")
        ax.set_ylabel("probability")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(titles.get(kind, kind))
        ax.grid(alpha=0.3)
    # one legend for all panels, outside the axes, so it never covers a data point
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, title="inflation", loc="outside right upper")
    if path is not None:
        save_figure(fig, path, dpi=120)
        plt.close(fig)
    return fig
