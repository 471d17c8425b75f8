"""Figures of batch runs (matplotlib, Agg backend): sweep heat maps, collision probability."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..output.files import save_figure


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def sweep_heatmap(result, column: str, path=None, *, title=None, label=None, ax=None):
    """Heat map of a sweep table column over the ``(a, b)`` grid; NaN (no plan) cells blank.

    Returns the figure; saves it to ``path`` when given.
    """
    plt = _pyplot()
    values = result.grid_of(column).astype(float)
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
    else:
        fig = ax.figure
    # One cell per grid value (the grids are often logarithmic), labelled with the values.
    na, nb = len(result.a_values), len(result.b_values)
    mesh = ax.pcolormesh(np.arange(nb + 1) - 0.5, np.arange(na + 1) - 0.5,
                         np.ma.masked_invalid(values), shading="flat", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=label or column)
    step_b, step_a = max(1, nb // 12), max(1, na // 12)
    ax.set_xticks(np.arange(0, nb, step_b), [f"{v:g}" for v in result.b_values[::step_b]])
    ax.set_yticks(np.arange(0, na, step_a), [f"{v:g}" for v in result.a_values[::step_a]])
    failed = ~np.asarray(result.grid_of("converged"), bool)
    for i, j in zip(*np.nonzero(failed), strict=True):
        ax.text(j, i, "x", ha="center", va="center", color="red", fontsize=9)
    ax.set_xlabel("b (deviation weight, 1/m$^2$)")
    ax.set_ylabel("a (time weight, 1/s$^2$)")
    ax.set_title(title or column)
    if own:
        fig.tight_layout()
        if path is not None:
            save_figure(fig, path, dpi=120)
            plt.close(fig)
    return fig


def save_sweep_figures(result, out_dir, stem: str = "sweep") -> dict:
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


def collision_plot(summary: dict, path=None, *, which=("violation", "collision")):
    """Probability against sigma with confidence intervals, one line per inflation k.

    ``summary`` is :attr:`MonteCarloResult.summary`. Returns the figure; saves it to ``path``.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(which), figsize=(5.2 * len(which), 4.0), squeeze=False)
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
        ax.legend(title="inflation")
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, dpi=120)
        plt.close(fig)
    return fig
