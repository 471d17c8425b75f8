"""Figures of flown missions in the paper's style (matplotlib, Agg, object-oriented API only).

* :func:`plot_top_view`: flight paths of several runs (e.g. several ``b``) over the room's
  prisms, the obstacle's true path and, at the moment the obstacle reaches the predicted
  collision point, the obstacle (with its safety circle) and the UAV on each path;
* :func:`plot_side_view` / :func:`plot_3d`: the same for vertical maneuvers;
* :func:`plot_speed`: speed profiles;
* :func:`scenario_figure`: one PNG per scenario combining them;
* :func:`animate`: a GIF of one maneuver (``matplotlib.animation`` + ``PillowWriter``), 840 px
  wide with axes in metres; :func:`animation_figure` builds its figure and frame function.

Runs of several weights share a colour each and also a line style and width (solid and thick
first, then dashed, then dotted and thin, drawn in that order), so paths that coincide stay
visible. A mission flown by a simulated UAV (``result.planned`` not None) also shows its plans,
thin and dashed in the run's colour, beside the flown path (legend: "planned" and "flown
(MuJoCo)"); :mod:`.dynamics_plot` draws its flight figures. A static obstacle is drawn as a
point (its legend says "static"), a moving one with its true path. Figures use matplotlib's
constrained layout and are saved with a tight bounding box, so long titles are wrapped and
nothing is cut. No pyplot state is used, so figures can be drawn from any thread.
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from matplotlib.patheffects import withStroke

from .files import FileName, atomic_path, save_figure

if TYPE_CHECKING:
    from mpl_toolkits.mplot3d import Axes3D

    from ..mission.summary import MissionResult

COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
LINES = (("-", 3.0), ("--", 2.0), (":", 1.6), ("-.", 1.2))  # (style, width) per run
OBSTACLE_COLORS = ("#555555", "#e377c2", "#17becf", "#bcbd22")
STATIC_M = 0.05  # an obstacle that moves less than this over the maneuver is drawn as a point
PLANNED_STYLE = dict(ls=(0, (4, 2)), lw=0.9, path_effects=[withStroke(linewidth=2.2,
                                                                  foreground="white")])
"""A simulated UAV's plans: thin and dashed in the run's colour, with a white edge so they stay
visible over the flown path of the same colour."""


def metric_axes(ax: Axes, xlim: tuple, ylim: tuple, ylabel: str) -> None:
    """Equal-aspect axes in metres over ``xlim`` x ``ylim`` with a light grid; the vertical
    axis is ``ylabel`` (``"y"`` for a top view, ``"z"`` for a side view)."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel(f"{ylabel} (m)")
    ax.grid(alpha=0.3, lw=0.5)


def _run_style(i):
    """Colour, line style, width and z-order of run ``i``: later runs thinner and on top."""
    style, width = LINES[i % len(LINES)]
    return dict(color=COLORS[i % len(COLORS)], ls=style, lw=width, zorder=4 + 0.1 * i)


def legend_below(ax: Axes, ncol: int = 2, gap: float = 0.45) -> None:
    """The axes' legend below its x label: its top ``gap`` inches under the axes (whatever the
    axes' height), so it never covers the data, the tick labels or the label."""
    from matplotlib.transforms import ScaledTranslation

    below = ax.transAxes + ScaledTranslation(0.0, -gap, ax.figure.dpi_scale_trans)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, 0.0), bbox_transform=below,
              ncol=ncol, frameon=False)


def _figure(width, height):
    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _fit_height(fig: Figure, pad_px: float = 4.0) -> None:
    """Grows ``fig`` in height until everything drawn lies inside it. Constrained layout
    places an equal-aspect axes inside its slot, and a legend hung below it at a fixed gap can
    then end a few pixels below the figure."""
    for _ in range(3):
        fig.draw_without_rendering()  # runs the layout; the pixels are drawn once, on saving
        tight = fig.get_tightbbox(fig.canvas.get_renderer()).transformed(fig.dpi_scale_trans)
        spill = max(fig.bbox.y0 - tight.y0, tight.y1 - fig.bbox.y1, 0.0)
        if spill <= 0.0:
            return
        width, height = fig.get_size_inches()
        fig.set_size_inches(width, height + (spill + pad_px) / fig.dpi)


def _is_static(positions):
    return float(np.max(np.ptp(positions, axis=0))) < STATIC_M


def _label(result, label=None):
    if label is not None:
        return label
    return f"b = {result.options.b if result.options.b is not None else result.scenario.b:g}"


def _planned_label(name):
    return f"{name}, planned"


def _flown_label(result, name):
    """``name`` of a run's flown path, saying so when a simulated UAV flew it."""
    return name if result.planned is None else f"{name}, flown (MuJoCo)"


def _collision_time(result):
    """Mission time at which the obstacle (ground truth) reaches the first predicted collision
    point (the UAV's scheduled position at the predicted closest approach), and its index."""
    if not result.conflicts:
        return None, None
    c = result.conflicts[0]
    k = c.get("obstacle")
    if k is None:
        return c["conflict_time"], None
    point = np.asarray(c["uav_position"], float)
    T = np.linspace(c["time"], result.path.end, 2001)
    d = np.linalg.norm(result.obstacle_position(k, T) - point, axis=-1)
    return float(T[int(np.argmin(d))]), k


def _window(results, pad=1.5, min_aspect=0.0):
    """x/y limits around the avoidance leg and the flown paths (y extent at least
    ``min_aspect`` times the x extent)."""
    sc = results[0].scenario
    wp = np.asarray(sc.route.waypoints if sc.route else (sc.start, sc.end), float)
    i = sc.avoid_leg
    pts = [wp[i : i + 2]]
    for r in results:
        pts.append(r.path.slice(r.t_origin - 0.5, r.path.end).positions)
        if r.planned is not None:
            pts.append(r.planned.slice(r.t_origin - 0.5, r.planned.end).positions)
    t_c, _ = _collision_time(results[0])
    if t_c is not None:  # the obstacles and their safety circles at that moment, whole
        for k, spec in enumerate(sc.obstacles):
            oc = results[0].obstacle_position(k, t_c)[0]
            ring = spec.d_safety
            pts.append(oc[None] + np.array([[-ring, -ring, 0.0], [ring, ring, 0.0]]))
    pts = np.concatenate(pts)
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    need = min_aspect * (hi[0] - lo[0]) - (hi[1] - lo[1])
    if need > 0:
        lo[1] -= need / 2
        hi[1] += need / 2
    return lo, hi


def _draw_prisms_xy(ax, scenario, lo, hi):
    clear = scenario.room.clearance
    for p in scenario.room.prisms:
        c, h = np.asarray(p.center), np.asarray(p.half)
        if np.any(c[:2] + h[:2] + clear < lo[:2]) or np.any(c[:2] - h[:2] - clear > hi[:2]):
            continue
        low = scenario.horizontal_only and (c[2] + h[2] + clear < scenario.start[2])
        ax.add_patch(Rectangle(tuple(c[:2] - h[:2]), *(2 * h[:2]), facecolor="#bbbbbb" if not low
                               else "#e4e4e4", edgecolor="#777777", lw=0.6, zorder=1))
        ax.add_patch(Rectangle(tuple(c[:2] - h[:2] - clear), *(2 * (h[:2] + clear)),
                               fill=False, edgecolor="#999999", lw=0.5, ls=":", zorder=1))


def _draw_prisms_xz(ax, scenario, lo, hi, y):
    clear = scenario.room.clearance
    for p in scenario.room.prisms:
        c, h = np.asarray(p.center), np.asarray(p.half)
        if abs(y - c[1]) > h[1] + clear:  # only prisms across the leg's line
            continue
        if c[0] + h[0] < lo[0] or c[0] - h[0] > hi[0]:
            continue
        ax.add_patch(Rectangle((c[0] - h[0], c[2] - h[2]), 2 * h[0], 2 * h[2],
                               facecolor="#dddddd", edgecolor="#888888", lw=0.6, zorder=1,
                               alpha=0.8))


def _obstacle_span(result):
    t0 = result.t_origin - result.scenario.sensing.window_s
    return np.linspace(t0, result.path.end, 200)


def _obstacles(ax, ref, sc, T, t_c, proj, circles=True):
    """Draws each obstacle's true path (a point when static) and, at ``t_c``, its position and
    safety circle; ``proj`` picks the plotted axes, e.g. ``(0, 1)``."""
    a, b = proj
    for k, spec in enumerate(sc.obstacles):
        o = ref.obstacle_position(k, T)
        col = OBSTACLE_COLORS[k % len(OBSTACLE_COLORS)]
        if _is_static(o):
            ax.scatter(o[0, a], o[0, b], color=col, s=30, marker="o", zorder=6,
                       label=f"{spec.name} (static)")
        else:
            ax.plot(o[:, a], o[:, b], color=col, lw=1.2, ls=(0, (5, 2)), zorder=3,
                    label=f"{spec.name} (true path)")
            if np.linalg.norm(o[-1, [a, b]] - o[0, [a, b]]) > 0.2:
                ax.annotate("", xy=o[-1, [a, b]], xytext=o[-8, [a, b]],
                            arrowprops=dict(arrowstyle="->", color=col, lw=1.0))
            if t_c is not None:
                oc = ref.obstacle_position(k, t_c)[0]
                ax.scatter(oc[a], oc[b], color=col, s=30, marker="o", zorder=6)
        if circles and t_c is not None:
            oc = ref.obstacle_position(k, t_c)[0]
            ax.add_patch(Circle((oc[a], oc[b]), spec.d_safety, fill=False, ls="--", lw=0.8,
                                edgecolor=col, zorder=3,
                                label="safety distance at that time" if k == 0 else None))


def _runs(ax, results, labels, t_c, proj):
    """The flown paths (and, beside each path a simulated UAV flew, its plans: thin dashed),
    and each UAV's position at ``t_c`` (a triangle)."""
    a, b = proj
    for i, r in enumerate(results):
        st = _run_style(i)
        p = r.path.positions
        name = _label(r, None if labels is None else labels[i])
        ax.plot(p[:, a], p[:, b], **st, label=_flown_label(r, name))
        if r.planned is not None:
            q = r.planned.positions
            ax.plot(q[:, a], q[:, b], color=st["color"], **PLANNED_STYLE,
                    zorder=st["zorder"] + 0.05, label=_planned_label(name))
        if t_c is not None:
            u = r.path.at(t_c)[0]
            when = t_c - results[0].t_origin
            ax.scatter(u[a], u[b], color=st["color"], s=40, marker="^", edgecolor="k", lw=0.5,
                       zorder=7, label=(f"UAV when the obstacle reaches the predicted\n"
                                        f"collision point (t = {when:.1f} s)") if i == 0 else None)


def plot_top_view(ax: Axes, results: Sequence[MissionResult], labels: Sequence[str] | None = None,
                  title: str | None = None) -> None:
    """Top view (x-y) of the flown paths of ``results`` (same scenario)."""
    sc = results[0].scenario
    lo, hi = _window(results, min_aspect=0.3)
    _draw_prisms_xy(ax, sc, lo, hi)
    wp = np.asarray(sc.route.waypoints if sc.route else (sc.start, sc.end), float)
    ax.plot(wp[:, 0], wp[:, 1], ls=":", color="k", lw=0.8, zorder=2, marker="s", ms=4,
            label="scheduled route (waypoints)")
    for i, w in enumerate(wp):
        if lo[0] <= w[0] <= hi[0] and lo[1] <= w[1] <= hi[1]:
            ax.annotate(f"WP{i + 1}", w[:2], xytext=(3, 4), textcoords="offset points",
                        fontsize=7)
    ref = results[0]
    t_c, _ = _collision_time(ref)
    _obstacles(ax, ref, sc, _obstacle_span(ref), t_c, (0, 1))
    _runs(ax, results, labels, t_c, (0, 1))
    metric_axes(ax, (lo[0], hi[0]), (lo[1], hi[1]), "y")
    ax.set_title(title or f"{sc.name}: top view", fontsize=9)
    legend_below(ax, ncol=3)


def plot_side_view(ax: Axes, results: Sequence[MissionResult], labels: Sequence[str] | None = None,
                   title: str | None = None) -> None:
    """Side view (x-z) of the flown paths, with the prisms near the leg."""
    sc = results[0].scenario
    lo, hi = _window(results)
    y = sc.start[1]
    _draw_prisms_xz(ax, sc, lo, hi, y)
    ref = results[0]
    t_c, _ = _collision_time(ref)
    _obstacles(ax, ref, sc, _obstacle_span(ref), t_c, (0, 2))
    _runs(ax, results, labels, t_c, (0, 2))
    ax.axhline(sc.room.h_max, color="k", lw=0.6, ls="-.", label=f"h_max = {sc.room.h_max:g} m")
    metric_axes(ax, (lo[0], hi[0]), (0.0, sc.room.h_max + 0.3), "z")
    ax.set_title(title or f"{sc.name}: side view", fontsize=9)
    legend_below(ax, ncol=3)


def _box_faces(c, h):
    x0, y0, z0 = c - h
    x1, y1, z1 = c + h
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    idx = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 3, 7, 4]]
    return [v[i] for i in idx]


def plot_3d(ax: Axes3D, results: Sequence[MissionResult], labels: Sequence[str] | None = None,
            title: str | None = None) -> None:
    """3D view of the flown paths, the obstacles' true paths and the prisms near the leg."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    sc = results[0].scenario
    lo, hi = _window(results, pad=1.0)
    for p in sc.room.prisms:
        c, h = np.asarray(p.center), np.asarray(p.half)
        if np.any(c[:2] + h[:2] < lo[:2]) or np.any(c[:2] - h[:2] > hi[:2]):
            continue
        cl, ch = np.maximum(c - h, [lo[0], lo[1], 0]), np.minimum(c + h, [hi[0], hi[1], 9e9])
        if np.any(ch <= cl):
            continue
        ax.add_collection3d(Poly3DCollection(_box_faces(0.5 * (cl + ch), 0.5 * (ch - cl)),
                                             facecolor="#bbbbbb", edgecolor="#888888",
                                             lw=0.3, alpha=0.25))
    ref = results[0]
    T = _obstacle_span(ref)
    t_c, _ = _collision_time(ref)
    for k, spec in enumerate(sc.obstacles):
        o = ref.obstacle_position(k, T)
        col = OBSTACLE_COLORS[k % len(OBSTACLE_COLORS)]
        if _is_static(o):
            ax.scatter(*o[0], color=col, s=30, label=f"{spec.name} (static)")
            continue
        ax.plot(o[:, 0], o[:, 1], o[:, 2], color=col, ls=(0, (5, 2)), lw=1.2,
                label=f"{spec.name} (true path)")
        if t_c is not None:
            ax.scatter(*ref.obstacle_position(k, t_c)[0], color=col, s=30)
    for i, r in enumerate(results):
        st = _run_style(i)
        p = r.path.positions
        name = _label(r, None if labels is None else labels[i])
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=st["color"], ls=st["ls"], lw=st["lw"],
                label=_flown_label(r, name))
        if r.planned is not None:
            q = r.planned.positions
            ax.plot(q[:, 0], q[:, 1], q[:, 2], color=st["color"], **PLANNED_STYLE,
                    label=_planned_label(name))
        if t_c is not None:
            ax.scatter(*r.path.at(t_c)[0], color=st["color"], s=30, marker="^")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0.0, sc.room.h_max)
    ax.set_xlabel("x (m)", fontsize=7)
    ax.set_ylabel("y (m)", fontsize=7)
    ax.set_zlabel("z (m)", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.view_init(elev=22, azim=-60)
    ax.set_title(title or f"{sc.name}: 3D view", fontsize=9)
    legend_below(ax, gap=0.05)


def plot_speed(ax: Axes, results: Sequence[MissionResult], labels: Sequence[str] | None = None,
               title: str | None = None) -> None:
    """Speed profiles (m/s) against maneuver time (0 = the scenario's maneuver start)."""
    sc = results[0].scenario
    for i, r in enumerate(results):
        t, v = r.path.speed_profile()
        t = t - r.t_origin
        ax.step(np.concatenate([[t[0]], t]), np.concatenate([[v[0]], v]), where="mid",
                **_run_style(i), label=_label(r, None if labels is None else labels[i]))
    ax.axhline(sc.v_max, color="k", lw=0.6, ls="-.", label=f"v_max = {sc.v_max:g} m/s")
    ax.axvline(0.0, color="k", lw=0.6, ls=":", label="maneuver start")
    ax.set_xlabel("maneuver time t (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_ylim(0.0, sc.v_max * 1.15)
    ax.grid(alpha=0.3, lw=0.5)
    ax.set_xlim(left=-1.0)
    ax.set_title(title or "speed profiles", fontsize=9)
    legend_below(ax, ncol=2)


def scenario_figure(results: Sequence[MissionResult], path: FileName,
                    labels: Sequence[str] | None = None) -> FileName:
    """Writes one PNG for a scenario: top view (or 3D + side view) and speed profiles."""
    fig = scenario_figure_object(results, labels)
    save_figure(fig, path, bbox_inches="tight", pad_inches=0.1)
    return path


def scenario_figure_object(results: Sequence[MissionResult],
                           labels: Sequence[str] | None = None) -> Figure:
    """The :class:`~matplotlib.figure.Figure` that :func:`scenario_figure` saves."""
    sc = results[0].scenario
    if sc.horizontal_only:
        fig = _figure(11.0, 4.2)
        gs = fig.add_gridspec(1, 2, width_ratios=(3, 2))
        plot_top_view(fig.add_subplot(gs[0, 0]), results, labels)
        plot_speed(fig.add_subplot(gs[0, 1]), results, labels)
    else:
        fig = _figure(11.0, 10.5)
        gs = fig.add_gridspec(3, 2, height_ratios=(2.2, 1.0, 1.3))
        plot_3d(fig.add_subplot(gs[0, 0], projection="3d"), results, labels)
        plot_speed(fig.add_subplot(gs[0, 1]), results, labels)
        plot_side_view(fig.add_subplot(gs[1, :]), results, labels)
        plot_top_view(fig.add_subplot(gs[2, :]), results, labels)
    fig.suptitle(textwrap.fill(sc.description, 120), fontsize=8)
    _fit_height(fig)
    return fig


def animation_figure(result: MissionResult, *, step: float = 0.25, width: float = 10.5,
                     height: float = 5.0,
                     dpi: int = 80) -> tuple[Figure, Callable[[float], list], np.ndarray]:
    """The GIF's figure, its frame function ``update(T)`` and the frame times (mission s)."""
    sc = result.scenario
    fig = Figure(figsize=(width, height), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    lo, hi = _window([result], pad=1.2, min_aspect=0.35)
    _draw_prisms_xy(ax, sc, lo, hi)
    metric_axes(ax, (lo[0], hi[0]), (lo[1], hi[1]), "y")
    p_all = result.path.positions
    sim = "" if result.planned is None else " (MuJoCo)"
    ax.plot(p_all[:, 0], p_all[:, 1], color="#bbbbbb", lw=1.0 if result.planned is None else 3.2,
            label=f"whole flown path{sim}")  # wider than the plans' white edge
    if result.planned is not None:
        q = result.planned.positions
        ax.plot(q[:, 0], q[:, 1], color=COLORS[0], **PLANNED_STYLE, zorder=3,
                label="planned path")
    trail, = ax.plot([], [], color=COLORS[0], lw=2.0, label=f"flown so far{sim}")
    uav = ax.scatter([0], [0], color=COLORS[0], s=50, marker="^", zorder=5, label="UAV")
    obs_pts, rings = [], []
    for k, spec in enumerate(sc.obstacles):
        col = OBSTACLE_COLORS[k % len(OBSTACLE_COLORS)]
        obs_pts.append(ax.scatter([0], [0], color=col, s=40, zorder=5,
                                  label=f"{spec.name} (safety distance {spec.d_safety:g} m)"))
        ring = Circle((0, 0), spec.d_safety, fill=False, ls="--", lw=1.0, edgecolor=col)
        ax.add_patch(ring)
        rings.append(ring)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=4,
              frameon=False)
    title = ax.set_title("", fontsize=10)
    t0 = result.t_origin - 0.5
    times = np.arange(t0, result.path.end + 1e-9, step)

    def update(T):
        seg = result.path.slice(result.path.start, T).positions
        trail.set_data(seg[:, 0], seg[:, 1])
        u = result.path.at(T)[0]
        uav.set_offsets([u[:2]])
        for k in range(len(sc.obstacles)):
            o = result.obstacle_position(k, T)[0]
            obs_pts[k].set_offsets([o[:2]])
            rings[k].center = (o[0], o[1])
        title.set_text(f"{sc.name}: top view, maneuver time t = {T - result.t_origin:4.1f} s")
        return [trail, uav, title, *obs_pts, *rings]

    update(times[0])
    return fig, update, times


def animate(result: MissionResult, path: FileName, *, fps: int = 8, step: float = 0.25,
            width: float = 10.5, height: float = 5.0, dpi: int = 80) -> FileName:
    """Writes an animated GIF of the maneuver seen from above (840 px wide by default): the UAV
    and the obstacles with their safety circles, the path flown so far, axes in metres and the
    maneuver time in the title."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, update, times = animation_figure(result, step=step, width=width, height=height, dpi=dpi)
    anim = FuncAnimation(fig, update, frames=times, blit=False)
    with atomic_path(path) as tmp:
        anim.save(str(tmp), writer=PillowWriter(fps=fps))
    return path
