"""Figures of a fleet's plans (matplotlib, Agg, object-oriented API only: no pyplot state).

* :func:`plot_fleet_top`: top view of the room's prisms, every UAV's plan in its own colour
  with markers coloured by the fleet clock, and the people's predicted tracks;
* :func:`plot_pairwise_distances`: the distance between every pair of UAVs over the fleet
  clock, each pair's required separation and its exact closest approach;
* :func:`animate_fleet`: a GIF of the top view, every UAV a disc of its radius moving over
  the fleet clock with its trail, the people as discs of their safety distance;
  :func:`animation_times` gives its frame times.

Units: metres and seconds; times are the fleet's common clock (a member's maneuver time 0 is
its ``start_time``). Every UAV waits at its first node before its plan and hovers at its last
node after it (:meth:`~jaxavoid.fleet.separation.TimedPath.held`), as the exact separation
check assumes.

Files are written atomically (a temporary file in the same directory, then ``os.replace``,
see :func:`jaxavoid.output.files.atomic_path`): a failed write leaves no partial file and an
older file of that name untouched. A missing output directory is created; one that cannot be
created or written, or a file name of another kind, raises
:class:`~jaxavoid.output.files.OutputError` before anything is drawn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

from ..errors import FleetError
from ..output.files import FileName, atomic_path, check_file, save_figure
from ..output.plot import legend_below, metric_axes
from .plan import FleetPlan
from .separation import TimedPath, closest_approach

FIGURE_SUFFIXES = (".png", ".svg", ".pdf")
"""File name endings :func:`plot_fleet_top` and :func:`plot_pairwise_distances` write (the
format follows the suffix)."""
MAX_FRAMES = 300
"""The most frames :func:`animate_fleet` writes; a longer GIF is subsampled."""
TIME_CMAP = "viridis"
PEOPLE_COLOR = "k"


def _figure(width: float, height: float, dpi: float = 110) -> Figure:
    fig = Figure(figsize=(width, height), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def uav_colors(count: int) -> list[tuple[float, float, float, float]]:
    """``count`` RGBA colours, one per UAV (matplotlib's ``tab10``, repeating after 10)."""
    tab = colormaps["tab10"]
    return [tab(k % 10) for k in range(count)]


def uav_names(plan: FleetPlan) -> list[str]:
    """Each member's name, ``"UAV k"`` where it has none."""
    return [m.name or f"UAV {k}" for k, m in enumerate(plan.members)]


def time_span(plan: FleetPlan) -> tuple[float, float]:
    """``(first start, last end)`` of the plans on the fleet clock, seconds (the end is at
    least 1 s after the start, so a fleet of hovers still has a span)."""
    t0 = min(float(p.times[0]) for p in plan.paths)
    t1 = max(float(p.times[-1]) for p in plan.paths)
    return t0, max(t1, t0 + 1.0)


def people_positions(plan: FleetPlan, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The people member 0 predicts (its problem's real obstacles).

    Args:
      times: ``(T,)`` fleet-clock times, seconds.

    Returns:
      ``(positions (K, T, 3) metres, safety distances (K,) metres)``, K the real obstacles.
    """
    member = plan.members[0]
    obstacles = member.problem.obstacles
    real = np.asarray(obstacles.mask, bool).reshape(-1)
    coeffs = np.asarray(obstacles.coeffs, float)[real]  # (K, 3, D)
    tau = np.asarray(times, float).reshape(-1) - member.start_time
    powers = tau[:, None] ** np.arange(coeffs.shape[-1])  # (T, D)
    return (np.einsum("kad,td->kta", coeffs, powers),
            np.asarray(obstacles.d_safety, float).reshape(-1)[real])


def _window(plan: FleetPlan, people: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x-y limits around every plan and the people's tracks, padded by 1 m plus the
    largest UAV radius."""
    points = [p.nodes[:, :2] for p in plan.paths] + [people.reshape(-1, 3)[:, :2]]
    points = np.concatenate(points)
    pad = 1.0 + max(m.radius for m in plan.members)
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    return lo, hi


def _draw_room(ax: Axes, plan: FleetPlan, lo: np.ndarray, hi: np.ndarray) -> None:
    """The real prisms of member 0's room near the window: the prism dark grey, its footprint
    inflated by the clearance light grey. A prism whose inflated height range misses every
    plan's height range (under or over the fleet) is only outlined, dotted."""
    room = plan.members[0].problem.room
    real = np.asarray(room.mask, bool).reshape(-1)
    centers, halves = np.asarray(room.centers, float)[real], np.asarray(room.halves, float)[real]
    clear = float(np.asarray(room.clearance))
    z = np.concatenate([p.nodes[:, 2] for p in plan.paths])
    for c, h in zip(centers, halves, strict=True):
        grown = h + clear
        if np.any(c[:2] + grown[:2] < lo) or np.any(c[:2] - grown[:2] > hi):
            continue
        across = c[2] - grown[2] <= z.max() and c[2] + grown[2] >= z.min()
        ax.add_patch(Rectangle(tuple(c[:2] - grown[:2]), *(2 * grown[:2]), lw=0.5, zorder=1,
                               facecolor="#e6e6e6" if across else "none", edgecolor="#aaaaaa",
                               ls="-" if across else ":"))
        if across:
            ax.add_patch(Rectangle(tuple(c[:2] - h[:2]), *(2 * h[:2]), facecolor="#bbbbbb",
                                   edgecolor="#777777", lw=0.6, zorder=1))


def _draw_people_tracks(ax: Axes, people: np.ndarray) -> None:
    """Each person's predicted track, dashed black, a hollow circle where it starts."""
    for k, track in enumerate(people):
        ax.plot(track[:, 0], track[:, 1], color=PEOPLE_COLOR, ls="--", lw=1.0, zorder=3,
                label="people (predicted)" if k == 0 else None)
        ax.scatter(track[0, 0], track[0, 1], s=18, facecolor="white", edgecolor=PEOPLE_COLOR,
                   lw=0.8, zorder=3)


def _draw_plan(ax: Axes, path: TimedPath, name: str, color, norm: Normalize) -> None:
    """One flown plan: its line, time-coloured node markers, start (circle) and end
    (square)."""
    q = path.nodes
    ax.plot(q[:, 0], q[:, 1], color=color, lw=1.8, zorder=4, label=name)
    ax.scatter(q[:, 0], q[:, 1], c=path.times, cmap=TIME_CMAP, norm=norm, s=14,
               edgecolor=color, lw=0.5, zorder=5)
    ax.scatter(q[0, 0], q[0, 1], marker="o", s=60, facecolor="white", edgecolor=color,
               lw=1.5, zorder=6)
    ax.scatter(q[-1, 0], q[-1, 1], marker="s", s=50, facecolor=color, edgecolor="k",
               lw=0.6, zorder=6)


def _check_figure_path(path: FileName | None) -> None:
    if path is not None:
        check_file(path, "path", FIGURE_SUFFIXES)


def plot_fleet_top(plan: FleetPlan, path: FileName | None = None, *,
                   title: str | None = None) -> Figure:
    """Top view (x-y, metres) of a fleet's plans.

    Draws member 0's room (real prisms; light grey: inflated by the clearance), each UAV's
    plan in its own colour (:func:`uav_colors`) with node markers coloured by the fleet clock
    (one colormap and a "time (s)" colorbar shared by all), a circle at its start and a
    square at its end; an aborted UAV as an ``x`` at its hover point, "(aborted)" in the
    legend; pairs closer than required as red rings at their midpoint at the closest
    approach; the people member 0 predicts, dashed black over the plans' time span.

    Args:
      plan: the fleet's plans.
      path: where to save it (``.png``, ``.svg`` or ``.pdf``; its directory is created); None
        saves nothing.
      title: the axes' title (default: the scheme, status and smallest clearance).

    Returns:
      the figure (saved already when ``path`` is given).

    Raises:
      OutputError: ``path`` has another suffix or its directory cannot be written.
    """
    _check_figure_path(path)
    t0, t1 = time_span(plan)
    people, _ = people_positions(plan, np.linspace(t0, t1, 200))
    lo, hi = _window(plan, people)
    fig = _figure(7.0, 6.5)
    ax = fig.add_subplot(1, 1, 1)
    _draw_room(ax, plan, lo, hi)
    _draw_people_tracks(ax, people)
    norm = Normalize(t0, t1)
    for k, (p, name, color) in enumerate(zip(plan.paths, uav_names(plan),
                                             uav_colors(len(plan.paths)), strict=True)):
        if bool(plan.aborted[k]):
            ax.scatter(p.nodes[0, 0], p.nodes[0, 1], marker="x", s=90, color=color, lw=2.2,
                       zorder=6, label=f"{name} (aborted)")
        else:
            _draw_plan(ax, p, name, color, norm)
    for n, (i, j, _, when) in enumerate(plan.conflicts):
        mid = 0.5 * (plan.paths[i].held(t0, t1).position([when])[0]
                     + plan.paths[j].held(t0, t1).position([when])[0])
        ax.scatter(mid[0], mid[1], s=160, facecolor="none", edgecolor="red", lw=1.5, zorder=7,
                   label="closer than required" if n == 0 else None)
    ax.add_line(Line2D([], [], ls="none", marker="o", mfc="white", mec="k", label="start"))
    ax.add_line(Line2D([], [], ls="none", marker="s", mfc="grey", mec="k", label="end"))
    fig.colorbar(ScalarMappable(norm=norm, cmap=TIME_CMAP), ax=ax, label="time (s)",
                 shrink=0.8)
    metric_axes(ax, (lo[0], hi[0]), (lo[1], hi[1]), "y")
    ax.set_title(title or f"fleet ({plan.scheme}): {plan.status}, smallest clearance "
                          f"{plan.min_clearance():+.2f} m", fontsize=9)
    legend_below(ax, ncol=3)
    if path is not None:
        save_figure(fig, path, bbox_inches="tight", pad_inches=0.1)
    return fig


def plot_pairwise_distances(plan: FleetPlan, path: FileName | None = None, *,
                            samples: int = 400) -> Figure:
    """The distance between every pair of UAVs over the fleet clock.

    Each pair ``(i, j)``, ``i < j``, is one solid line labelled ``"a–b"`` (its colour from
    matplotlib's ``tab10``/``tab20``), with its required separation ``plan.required[i, j]`` as
    a dashed horizontal line of that colour (label ``"_required a–b"``, kept out of the
    legend) and its exact minimum ``plan.distances[i, j]`` as a dot at the time of the closest
    approach (:func:`~jaxavoid.fleet.separation.closest_approach` with ``hold=True``; ringed
    red where closer than required).

    Args:
      plan: the fleet's plans (each UAV waits at its start and hovers at its end over the
        common span).
      path: where to save it (``.png``, ``.svg`` or ``.pdf``); None saves nothing.
      samples: evenly spaced times over the span (>= 2), seconds; every node time and every
        closest-approach time is added, so each line passes through its exact minimum.

    Returns:
      the figure; its first axes has ``U (U - 1)`` lines: a distance and a separation per pair.

    Raises:
      FleetError: ``samples`` is not an integer >= 2.
      OutputError: as :func:`plot_fleet_top`.
    """
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 2:
        raise FleetError("samples", samples, "must be an integer >= 2")
    _check_figure_path(path)
    t0, t1 = time_span(plan)
    count = len(plan.paths)
    pairs = [(i, j) for i in range(count) for j in range(i + 1, count)]
    approaches = {(i, j): closest_approach(plan.paths[i], plan.paths[j], hold=True)
                  for i, j in pairs}
    extra = [p.times for p in plan.paths] + [[a.time] for a in approaches.values()]
    times = np.union1d(np.linspace(t0, t1, samples), np.concatenate(extra))
    times = times[np.isfinite(times) & (times >= t0) & (times <= t1)]
    positions = [p.held(t0, t1).position(times) for p in plan.paths]
    names = uav_names(plan)
    tab = colormaps["tab10" if len(pairs) <= 10 else "tab20"]
    fig = _figure(8.0, 4.8)
    ax = fig.add_subplot(1, 1, 1)
    for n, (i, j) in enumerate(pairs):
        color, label = tab(n % tab.N), f"{names[i]}–{names[j]}"
        ax.plot(times, np.linalg.norm(positions[i] - positions[j], axis=1), color=color,
                lw=1.6, label=label)
        ax.axhline(plan.required[i, j], color=color, ls="--", lw=0.9, label=f"_required {label}")
        when, dist = approaches[i, j].time, float(plan.distances[i, j])
        if np.isfinite(when) and np.isfinite(dist):
            close = dist < plan.required[i, j]
            ax.scatter(when, dist, s=36, color=color, zorder=5,
                       edgecolor="red" if close else "k", lw=1.4 if close else 0.6)
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color="grey", ls="--", lw=0.9, label="required separation"),
                Line2D([], [], color="grey", ls="none", marker="o", mec="k",
                       label="closest approach")]
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16),
              ncol=4, frameon=False)
    ax.set_xlim(t0, t1)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("fleet time (s)")
    ax.set_ylabel("distance (m)")
    ax.grid(alpha=0.3, lw=0.5)
    ax.set_title(f"pairwise distances ({plan.scheme}): {plan.status}", fontsize=9)
    if path is not None:
        save_figure(fig, path, bbox_inches="tight", pad_inches=0.1)
    return fig


def animation_times(plan: FleetPlan, fps: float = 10,
                    duration: float | None = None) -> tuple[np.ndarray, float]:
    """The frame times of :func:`animate_fleet` and the GIF's frame rate.

    Args:
      fps: frames per second of the GIF (> 0).
      duration: how long the GIF plays, seconds (> 0); default the span of the fleet clock,
        so it plays in real time.

    Returns:
      ``(times (F,) fleet-clock seconds from the first start to the last end, fps)``: ``F =
      round(fps * duration) + 1`` frames, at most :data:`MAX_FRAMES`; when subsampled, the
      returned frame rate is lowered so the GIF still plays for ``duration``.

    Raises:
      FleetError: ``fps`` or ``duration`` is not a finite number > 0.
    """
    t0, t1 = time_span(plan)
    duration = t1 - t0 if duration is None else duration
    for field, value in (("fps", fps), ("duration", duration)):
        if isinstance(value, bool) or not (np.isfinite(value) and value > 0):
            raise FleetError(field, value, "must be a finite number > 0")
    frames = int(round(fps * duration)) + 1
    if frames > MAX_FRAMES:
        frames, fps = MAX_FRAMES, (MAX_FRAMES - 1) / duration
    return np.linspace(t0, t1, max(frames, 2)), float(fps)


def _animation_figure(plan: FleetPlan, times: np.ndarray):
    """The GIF's figure (6 x 6 in at 80 dpi) and its frame function ``update(t)`` (``t`` on
    the fleet clock, seconds; returns the artists it changed)."""
    t0, t1 = time_span(plan)
    people, safety = people_positions(plan, times)
    lo, hi = _window(plan, people)
    fig = _figure(6.0, 6.0, dpi=80)
    ax = fig.add_subplot(1, 1, 1)
    _draw_room(ax, plan, lo, hi)
    held = [p.held(t0, t1) for p in plan.paths]
    trails, discs = [], []
    for k, (p, name, color) in enumerate(zip(held, uav_names(plan),
                                             uav_colors(len(held)), strict=True)):
        aborted = bool(plan.aborted[k])
        ax.plot(p.nodes[:, 0], p.nodes[:, 1], color=color, lw=0.8, alpha=0.35, zorder=3)
        trails.append(ax.plot([], [], color=color, lw=2.0, zorder=4)[0])
        disc = Circle((0, 0), plan.members[k].radius, facecolor=color, edgecolor="k", lw=0.6,
                      alpha=0.85, zorder=6, label=f"{name} (aborted)" if aborted else name)
        ax.add_patch(disc)
        discs.append(disc)
        if aborted:
            ax.scatter(p.nodes[0, 0], p.nodes[0, 1], marker="x", color="k", s=40, zorder=7)
    people_discs = []
    for k, d in enumerate(safety):
        ax.plot(people[k, :, 0], people[k, :, 1], color=PEOPLE_COLOR, ls="--", lw=0.7,
                alpha=0.5, zorder=3)
        disc = Circle((0, 0), d, facecolor="#444444", edgecolor=PEOPLE_COLOR, alpha=0.4,
                      zorder=5, label="people (safety distance)" if k == 0 else None)
        ax.add_patch(disc)
        people_discs.append(disc)
    metric_axes(ax, (lo[0], hi[0]), (lo[1], hi[1]), "y")
    legend_below(ax, ncol=3)
    title = ax.set_title("", fontsize=9)

    def update(t: float) -> list:
        for p, trail, disc in zip(held, trails, discs, strict=True):
            upto = p.times < t
            seg = np.vstack([p.nodes[upto], p.position([t])])
            trail.set_data(seg[:, 0], seg[:, 1])
            disc.center = tuple(seg[-1, :2])
        now, _ = people_positions(plan, np.array([t]))
        for k, disc in enumerate(people_discs):
            disc.center = tuple(now[k, 0, :2])
        title.set_text(f"fleet ({plan.scheme}): t = {t:5.1f} s")
        return [*trails, *discs, *people_discs, title]

    update(times[0])
    return fig, update


def animate_fleet(plan: FleetPlan, path: FileName, *, fps: float = 10,
                  duration: float | None = None) -> Path:
    """Writes a GIF of the fleet seen from above (480 x 480 px).

    Every UAV is a disc of its radius (metres) in its colour moving along its plan over the
    fleet clock, with the path flown so far (its whole plan faint); an aborted UAV hovers,
    marked ``x``; the people member 0 predicts are discs of their safety distance. Frames are
    :func:`animation_times` (``fps`` frames per second of the GIF, real time by default, at
    most :data:`MAX_FRAMES`). Written with matplotlib's ``PillowWriter``, atomically.

    Args:
      path: the ``.gif`` to write (its directory is created).
      fps: frames per second (> 0).
      duration: how long the GIF plays, seconds (default: the plans' span, real time).

    Returns:
      ``path``.

    Raises:
      FleetError: bad ``fps`` or ``duration``.
      OutputError: ``path`` does not end with ``.gif`` or its directory cannot be written.
    """
    from matplotlib.animation import PillowWriter

    times, rate = animation_times(plan, fps, duration)
    check_file(path, "path", (".gif",))
    fig, update = _animation_figure(plan, times)
    fig.draw_without_rendering()  # lay the figure out once, then keep that layout:
    fig.set_layout_engine("none")  # every frame is drawn once, with no layout pass
    writer = PillowWriter(fps=rate)
    with atomic_path(path) as tmp, writer.saving(fig, str(tmp), fig.dpi):
        for t in times:
            update(float(t))
            writer.grab_frame()
    return Path(path)
