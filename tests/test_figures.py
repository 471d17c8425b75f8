"""Every figure kind is readable: text inside the figure and clear of other axes, tick labels
apart, legends that cover no data and list exactly the artists drawn.

The checks use matplotlib's own extents (``get_window_extent`` / ``get_tightbbox`` after a draw),
so they see what a reader sees in the PNG.
"""

from __future__ import annotations

import dataclasses
import functools

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from jaxavoid.batch.plots import collision_plot, robust_limits, sweep_heatmap
from jaxavoid.batch.weight_sweep import SweepResult
from jaxavoid.mission import MissionOptions, run_mission
from jaxavoid.output import plot
from jaxavoid.output.dynamics_plot import dynamics_figure, dynamics_figure_object
from jaxavoid.solver.solution import Status
from jaxavoid.world.scenario import SCENARIO_DIR, load_scenario

NSTEP = 40  # the mission tests' shape: the compiled solver is shared within a test run
TOL = 1.0  # pixels


@functools.cache
def flown(name, b):
    return run_mission(load_scenario(name), MissionOptions(nstep=NSTEP, b=b))


def _overlap(a, b, tol=TOL):
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > tol) and (min(a.y1, b.y1) - max(a.y0, b.y0) > tol)


def _tick_labels(ax, renderer):
    """Tick labels drawn (inside the axes' span along their axis), per axis of a 2D axes.

    A 3D axes places its tick labels while drawing and reports no usable extents for them: it
    is checked by :func:`_check_3d` instead.
    """
    out = {}
    if hasattr(ax, "zaxis"):
        return out
    for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
        labels = []
        for t in axis.get_ticklabels():
            if not (t.get_visible() and t.get_text().strip()):
                continue
            e = t.get_window_extent(renderer)
            c = (e.x0 + e.x1) / 2 if name == "x" else (e.y0 + e.y1) / 2
            lo, hi = (ax.bbox.x0, ax.bbox.x1) if name == "x" else (ax.bbox.y0, ax.bbox.y1)
            if lo - 2 <= c <= hi + 2:
                labels.append(e)
        out[name] = labels
    return out


def _decorations(ax, renderer):
    """Extents of the text around an axes: title, axis labels, tick labels, legend."""
    out = []
    for t in (ax.title, ax.xaxis.label, ax.yaxis.label):
        if t.get_visible() and t.get_text().strip():
            out.append(("label " + t.get_text(), t.get_window_extent(renderer)))
    for name, labels in _tick_labels(ax, renderer).items():
        out += [(f"{name} tick", e) for e in labels]
    leg = ax.get_legend()
    if leg is not None:
        out.append(("legend", leg.get_window_extent(renderer)))
    return out


def _drawn(artist) -> bool:
    if isinstance(artist, Line2D):
        xy = np.column_stack([np.asarray(v, float) for v in artist.get_data()])
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        has_line = artist.get_linestyle() not in ("None", "") and len(np.unique(xy, axis=0)) >= 2
        has_marker = artist.get_marker() not in (None, "None", "") and len(xy) >= 1
        return has_line or has_marker
    if isinstance(artist, PathCollection):
        return len(artist.get_offsets()) >= 1
    if isinstance(artist, Patch):
        return artist.get_visible()
    return artist.get_visible()


def _data_points(ax, renderer):
    pts = []
    for line in ax.get_lines():
        xy = np.column_stack([np.asarray(v, float) for v in line.get_data()])
        if len(xy):
            pts.append(ax.transData.transform(xy))
    for c in ax.collections:
        if isinstance(c, PathCollection) and len(c.get_offsets()):
            pts.append(c.get_offset_transform().transform(c.get_offsets()))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _check_3d(ax):
    """A 3D axes seen from (nearly) above or below has its z axis pointing at the reader: its
    tick labels would all land on one spot, so there must be none."""
    if abs(ax.elev) >= 75:
        assert not [t for t in ax.zaxis.get_ticklabels() if t.get_text().strip()], \
            f"{ax.get_title()!r}: z tick labels stacked in a view from above"


def check_figure(fig):
    """Asserts the readability rules of the module docstring on a figure."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    inside = fig.bbox.padded(2)
    tight = fig.get_tightbbox(r).transformed(fig.dpi_scale_trans)  # display units
    assert tight.x0 >= inside.x0 and tight.x1 <= inside.x1, "text beyond the figure's width"
    assert tight.y0 >= inside.y0 and tight.y1 <= inside.y1, "text beyond the figure's height"
    axes = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    if fig._suptitle is not None:
        st = fig._suptitle.get_window_extent(r)
        for ax in axes:
            for name, e in _decorations(ax, r) + [("axes", ax.bbox)]:
                assert not _overlap(st, e), f"suptitle covers {name} of {ax.get_title()!r}"
    for ax in axes:
        if hasattr(ax, "zaxis"):
            _check_3d(ax)
        for name, labels in _tick_labels(ax, r).items():
            for i, a in enumerate(labels):
                for b in labels[i + 1:]:
                    assert not _overlap(a, b, tol=2.0), f"{ax.get_title()!r}: {name} tick " \
                                                         "labels stacked"
        mine = _decorations(ax, r)
        leg = ax.get_legend()
        if leg is not None:
            le = leg.get_window_extent(r)
            for name, e in mine:
                if name not in ("legend",):
                    assert not _overlap(le, e), f"{ax.get_title()!r}: legend covers {name}"
            if not hasattr(ax, "zaxis"):
                pts = _data_points(ax, r)
                hit = (pts[:, 0] > le.x0) & (pts[:, 0] < le.x1) & (pts[:, 1] > le.y0) & \
                    (pts[:, 1] < le.y1) & (pts[:, 0] >= ax.bbox.x0) & (pts[:, 0] <= ax.bbox.x1)
                assert not hit.any(), f"{ax.get_title()!r}: the legend covers a data point"
            handles, names = ax.get_legend_handles_labels()
            assert [t.get_text() for t in leg.get_texts()] == names, ax.get_title()
            for h, n in zip(handles, names, strict=True):
                assert _drawn(h), f"{ax.get_title()!r}: legend entry {n!r} is not drawn"
        else:
            assert ax.get_legend_handles_labels()[1] == [] or fig.legends, (
                f"{ax.get_title()!r}: labelled artists without a legend")
        for other in axes:
            if other is ax:
                continue
            for name, e in mine:
                assert not _overlap(e, other.bbox), \
                    f"{name} of {ax.get_title()!r} covers the axes {other.get_title()!r}"
    for leg in fig.legends:
        le = leg.get_window_extent(r)
        for ax in axes:
            assert not _overlap(le, ax.bbox), "a figure legend covers an axes"
        names = [t.get_text() for t in leg.get_texts()]
        assert names and all(_drawn(h) for h in leg.legend_handles), names


@pytest.mark.parametrize("name, bs", [
    ("hall_static", (0.0, 1.0, 10.0)),             # static obstacle, coinciding speed lines
    (str(SCENARIO_DIR / "extra" / "hall_stop.toml"), (0.0,)),  # long title, bystander
    ("mti_curved", (0.0, 10.0)),                   # 3D, side and top views
])
def test_mission_figures_are_readable(name, bs):
    fig = plot.scenario_figure_object([flown(name, b) for b in bs])
    check_figure(fig)


def test_mission_figure_lines_that_coincide_stay_visible():
    fig = plot.scenario_figure_object([flown("hall_static", b) for b in (0.0, 1.0, 10.0)])
    top = fig.axes[0]
    runs = [ln for ln in top.get_lines() if ln.get_label().startswith("b = ")]
    styles = {(ln.get_linestyle(), ln.get_linewidth()) for ln in runs}
    assert len(runs) == 3 and len(styles) == 3
    widths = [ln.get_linewidth() for ln in runs]
    assert widths == sorted(widths, reverse=True)  # later runs thinner, drawn on top
    assert [ln.get_zorder() for ln in runs] == sorted(ln.get_zorder() for ln in runs)


def test_bystander_circle_is_inside_the_view():
    fig = plot.scenario_figure_object([flown(str(SCENARIO_DIR / "extra" / "hall_stop.toml"),
                                             0.0)])
    top = fig.axes[0]
    (x0, x1), (y0, y1) = top.get_xlim(), top.get_ylim()
    from matplotlib.patches import Circle

    circles = [p for p in top.patches if isinstance(p, Circle)]
    assert len(circles) == 2
    for c in circles:
        (cx, cy), r = c.center, c.radius
        assert x0 <= cx - r and cx + r <= x1 and y0 <= cy - r and cy + r <= y1


def test_gif_is_at_least_800_px_wide_with_axes_in_metres(tmp_path):
    from PIL import Image

    r = flown("hall_static", 0.0)
    fig, update, times = plot.animation_figure(r)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    update(times[len(times) // 2])
    check_figure(fig)
    path = plot.animate(r, tmp_path / "m.gif", step=1.0)
    with Image.open(path) as im:
        assert im.size[0] >= 800 and im.n_frames > 3


def _grid_result():
    a, b = np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 3.0, 10.0])
    aa, bb = np.meshgrid(a, b, indexing="ij")
    tf = 6.0 + 0.1 * aa.ravel() + 0.05 * bb.ravel()
    tf[5] = 60.0  # one outlier
    status = np.full(tf.shape, Status.CONVERGED)
    status[[1, 2]] = Status.INFEASIBLE
    tf[[1, 2]] = np.nan
    table = {"a": aa.ravel(), "b": bb.ravel(), "tf": tf, "status": status,
             "status_name": np.array([Status(int(s)).name for s in status]),
             "converged": status == Status.CONVERGED}
    return SweepResult(table, None, a, b, True, None, None)


def test_heatmap_explains_its_markers_and_resists_an_outlier():
    res = _grid_result()
    fig = sweep_heatmap(res, "tf", label="tf (s)")
    check_figure(fig)
    ax = fig.axes[0]
    (name,) = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "not converged" in name and "INFEASIBLE 2" in name
    mesh = ax.collections[0]
    vmin, vmax = mesh.get_clim()
    assert vmax < 60.0 and vmax == pytest.approx(robust_limits(res.table["tf"])[1])
    assert vmax - vmin < 2.0  # the ordinary cells span the colours, not the outlier
    plt.close(fig)  # returned open (no path): the caller closes it


def test_collision_plot_legend_covers_no_point():
    sig = np.array([0.0, 0.05, 0.1, 0.0, 0.05, 0.1])
    k = np.array([0.0, 0.0, 0.0, 3.0, 3.0, 3.0])
    p = np.array([0.0, 0.4, 0.95, 0.0, 0.1, 0.5])
    summary = {"sigma": sig, "inflation": k}
    for kind in ("violation", "collision"):
        summary[f"p_{kind}"] = p
        summary[f"p_{kind}_lo"] = np.maximum(p - 0.05, 0)
        summary[f"p_{kind}_hi"] = np.minimum(p + 0.05, 1)
    fig = collision_plot(summary)
    check_figure(fig)
    plt.close(fig)


def test_scan_figure_top_view_has_no_stacked_ticks(tmp_path):
    from jaxavoid.scan import scan_to_room
    from jaxavoid.scan.figure import plot_scan

    result = scan_to_room(SCENARIO_DIR / "scans" / "hall_mls.pcd")
    before = set(plt.get_fignums())
    opened = []
    real_close = plt.close
    plt.close = lambda fig=None: opened.append(fig)  # keep the figure to check it
    try:
        plot_scan(result, tmp_path / "room.png", max_points=5000)
    finally:
        plt.close = real_close
    (fig,) = [f for f in opened if f is not None]
    try:
        check_figure(fig)
    finally:
        real_close(fig)
    assert set(plt.get_fignums()) <= before | {fig.number}
    assert (tmp_path / "room.png").stat().st_size > 0


@functools.cache
def flown_mujoco(name):
    """``name`` flown by the simulated (MuJoCo) quadrotor, once per test run."""
    return run_mission(load_scenario(name), MissionOptions(nstep=NSTEP, dynamics="mujoco"))


def _labels(ax):
    return [ln.get_label() for ln in ax.get_lines()]


def test_mujoco_mission_figures_show_planned_beside_flown(tmp_path):
    r = flown_mujoco("hall_perpendicular")
    path = plot.scenario_figure([r], tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 0 and str(path).endswith("m.png")
    top = plot.scenario_figure_object([r]).axes[0]
    names = _labels(top)
    assert any("planned" in n for n in names) and any("flown (MuJoCo)" in n for n in names)
    (planned,) = [ln for ln in top.get_lines() if "planned" in ln.get_label()]
    (flown_line,) = [ln for ln in top.get_lines() if "flown (MuJoCo)" in ln.get_label()]
    assert planned.get_color() == flown_line.get_color()
    assert planned.get_linewidth() < flown_line.get_linewidth()
    fig = Figure(figsize=(10.0, 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    side = fig.add_subplot(1, 1, 1)
    plot.plot_side_view(side, [r])
    assert any("planned" in n for n in _labels(side))
    fig, update, times = plot.animation_figure(r)
    update(times[len(times) // 2])
    check_figure(fig)
    names = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "planned path" in names and "flown so far (MuJoCo)" in names


def test_kinematic_figures_name_no_plan():
    top = plot.scenario_figure_object([flown("hall_static", 0.0)]).axes[0]
    assert not [n for n in _labels(top) if "planned" in n or "MuJoCo" in n]


def test_dynamics_figure_is_written_and_readable(tmp_path):
    r = flown_mujoco("hall_perpendicular")
    dynamics_figure(r, tmp_path / "d.png")
    assert (tmp_path / "d.png").stat().st_size > 0
    fig = dynamics_figure_object(r)
    check_figure(fig)
    err, tilt, thrust, top = fig.axes
    legend = [t.get_text() for t in err.get_legend().get_texts()]
    assert any(n.startswith("p95 = ") for n in legend) and any(n.startswith("max = ")
                                                               for n in legend)
    assert any("tilt limit" in t.get_text() for t in tilt.get_legend().get_texts())
    assert any("available" in t.get_text() for t in thrust.get_legend().get_texts())
    assert "planned" in _labels(top) and "flown (MuJoCo)" in _labels(top)


def test_dynamics_figure_marks_and_names_contacts():
    r = flown_mujoco("hall_perpendicular")
    contacts = [{"time": r.t_origin + 2.0 + 0.5 * i, "uav_geom": "arm_0", "other": "person",
                 "depth": 0.004} for i in range(3)]
    fig = dynamics_figure_object(dataclasses.replace(r, dynamics={**r.dynamics,
                                                                  "contacts": contacts}))
    check_figure(fig)
    err, tilt, thrust, top = fig.axes
    for ax in (err, tilt, thrust):  # vertical lines at the contacts' maneuver times
        marks = sorted(ln.get_xdata()[0] for ln in ax.get_lines() if len(ln.get_xdata()) == 2
                       and np.ptp(ln.get_xdata()) == 0)
        assert marks == pytest.approx([2.0, 2.5, 3.0])
    assert sum("arm_0 – person" in t.get_text() for t in err.texts) == 3
    assert "contact (3)" in [t.get_text() for t in err.get_legend().get_texts()]


def test_dynamics_figure_of_a_kinematic_mission_raises(tmp_path):
    with pytest.raises(ValueError, match="mujoco"):
        dynamics_figure(flown("hall_static", 0.0), tmp_path / "d.png")
    assert not (tmp_path / "d.png").exists()
