"""Figures of a mission flown by the simulated (MuJoCo) quadrotor (matplotlib, Agg,
object-oriented API only).

* :func:`dynamics_figure`: one PNG of the flight against the vehicle's limits: the tracking
  error (distance to the plan, cm, with its p95 and maximum marked), the body tilt (degrees)
  against the tilt limit and the total commanded thrust (N) against the four rotors' maximum,
  over maneuver time (0 = the scenario's maneuver start), with every contact as a vertical
  marker labelled by the UAV geom and what it touched; beside them a top view of the avoidance
  leg, planned against flown;
* :func:`dynamics_figure_object`: the figure it saves.

The figures read ``result.flight`` (the per-control-step series) and ``result.dynamics`` (their
summary, :func:`~jaxavoid.dynamics.flight_report`); a kinematic mission has neither. No pyplot
state is used, so figures can be drawn from any thread.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from .files import FileName, save_figure
from .plot import COLORS, OBSTACLE_COLORS, PLANNED_STYLE, STATIC_M, legend_below, metric_axes

if TYPE_CHECKING:
    from ..mission.summary import MissionResult

CONTACT_COLOR = "#d62728"
LIMIT_COLOR = "#444444"
MAX_CONTACT_LABELS = 6  # contacts labelled by name; later ones are marked only
CM_PER_M = 100.0
TOP_VIEW_ASPECT = 0.6  # the top view's y extent is at least this times its x extent


def _series_axes(ax: Axes, ylabel: str, title: str, bottom: bool) -> None:
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, lw=0.5)
    if bottom:
        ax.set_xlabel("maneuver time t (s)")
    else:
        ax.tick_params(labelbottom=False)


def _legend_right(ax: Axes) -> None:
    """The axes' legend outside it, on its right (it covers no data)."""
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)


def _tracking_error(ax: Axes, t: np.ndarray, flight: dict, report: dict, t_origin: float
                    ) -> None:
    """Distance between the UAV and its plan (cm) with its p95 and its maximum."""
    err = flight["tracking_errors"] * CM_PER_M
    te = report["tracking_error"]
    ax.plot(t, err, color=COLORS[0], lw=1.0, label="|flown - planned|")
    ax.axhline(te["p95"] * CM_PER_M, color=COLORS[4], lw=0.9, ls="--",
               label=f"p95 = {te['p95'] * CM_PER_M:.2f} cm")
    if te["max_time"] is not None:
        tm = te["max_time"] - t_origin
        ax.scatter([tm], [te["max"] * CM_PER_M], color=CONTACT_COLOR, marker="v", s=36,
                   zorder=5, label=f"max = {te['max'] * CM_PER_M:.2f} cm (t = {tm:.2f} s)")
    ax.set_ylim(0.0, 1.15 * max(float(np.max(err, initial=0.0)), 1e-3))
    _series_axes(ax, "tracking error (cm)",
                 f"tracking error (p50 {te['p50'] * CM_PER_M:.2f} cm)", bottom=False)


def _tilt(ax: Axes, t: np.ndarray, flight: dict, report: dict) -> None:
    """Body tilt (degrees) against the vehicle's tilt limit."""
    tilt = np.degrees(flight["tilts"])
    limit = report["tilt"]["limit_deg"]
    ax.plot(t, tilt, color=COLORS[0], lw=1.0, label="tilt")
    ax.axhline(limit, color=LIMIT_COLOR, lw=0.9, ls="-.", label=f"tilt limit = {limit:g}°")
    ax.set_ylim(0.0, 1.1 * max(limit, float(np.max(tilt, initial=0.0))))
    _series_axes(ax, "tilt (°)", f"tilt (max {report['tilt']['max_deg']:.1f}°)", bottom=False)


def _thrust(ax: Axes, t: np.ndarray, flight: dict, report: dict) -> None:
    """Total commanded thrust (N) against the four rotors' maximum, and saturated steps."""
    thrust = flight["thrusts"]
    th = report["thrust"]
    ax.plot(t, thrust, color=COLORS[0], lw=1.0, label="total thrust")
    ax.axhline(th["available_n"], color=LIMIT_COLOR, lw=0.9, ls="-.",
               label=f"available = {th['available_n']:.1f} N")
    sat = np.asarray(flight["saturated"], bool)
    if sat.any():
        ax.scatter(t[sat], thrust[sat], color=CONTACT_COLOR, marker="x", s=10, lw=0.8, zorder=5,
                   label=f"rotor saturated ({report['saturated_fraction']:.1%} of steps)")
    ax.set_ylim(0.0, 1.1 * max(th["available_n"], float(np.max(thrust, initial=0.0))))
    _series_axes(ax, "thrust (N)", f"total thrust (max {th['max_n']:.1f} N, "
                                   f"{th['max_ratio']:.0%} of available)", bottom=True)


def _contacts(axes: list[Axes], contacts: list[dict], t_origin: float) -> None:
    """Each contact as a vertical line on every time axes; the first ones named on the top
    axes (UAV geom - other geom, depth in mm)."""
    top = axes[0]
    for j, c in enumerate(contacts):
        tc = c["time"] - t_origin
        for ax in axes:
            ax.axvline(tc, color=CONTACT_COLOR, lw=0.8, ls=":", zorder=4,
                       label=f"contact ({len(contacts)})" if j == 0 and ax is top else None)
        if j < MAX_CONTACT_LABELS:
            text = f"{c['uav_geom']} – {c['other']} ({c['depth'] * 1e3:.1f} mm)"
            if j == MAX_CONTACT_LABELS - 1 and len(contacts) > MAX_CONTACT_LABELS:
                text += f" (+{len(contacts) - MAX_CONTACT_LABELS} more)"
            top.text(tc, 0.97, text, transform=top.get_xaxis_transform(), rotation=90,
                     ha="right", va="top", fontsize=6, color=CONTACT_COLOR, clip_on=True,
                     bbox=dict(facecolor="white", edgecolor="none", alpha=0.7, pad=0.3))


def _leg_span(result: MissionResult) -> tuple[float, float]:
    """Mission times (s) of the avoidance leg, or from the maneuver start to the end."""
    leg = result.avoidance_leg()
    if leg is None:
        return result.t_origin, float(result.flight["times"][-1])
    return leg["t_start"], leg["t_end"]


def _prisms(ax: Axes, result: MissionResult, lo: np.ndarray, hi: np.ndarray) -> None:
    """The room's prisms (and, dotted, grown by the clearance) that reach into ``lo``-``hi``."""
    clear = result.scenario.room.clearance
    for p in result.scenario.room.prisms:
        c, h = np.asarray(p.center)[:2], np.asarray(p.half)[:2]
        if np.any(c + h + clear < lo) or np.any(c - h - clear > hi):
            continue
        ax.add_patch(Rectangle(tuple(c - h), *(2 * h), facecolor="#bbbbbb",
                               edgecolor="#777777", lw=0.6, zorder=1))
        ax.add_patch(Rectangle(tuple(c - h - clear), *(2 * (h + clear)), fill=False,
                               edgecolor="#999999", lw=0.5, ls=":", zorder=1))


def _leg_obstacles(ax: Axes, result: MissionResult, T: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray) -> None:
    """The obstacles' true paths over mission times ``T`` (s), cut to the view ``lo``-``hi``
    (m), and their safety circles at the closest approach."""
    for k, spec in enumerate(result.scenario.obstacles):
        col = OBSTACLE_COLORS[k % len(OBSTACLE_COLORS)]
        o = result.obstacle_position(k, T)[:, :2]
        o[np.any((o < lo) | (o > hi), axis=1)] = np.nan
        if np.all(np.isnan(o)):
            continue
        if float(np.nanmax(np.nanmax(o, axis=0) - np.nanmin(o, axis=0))) < STATIC_M:
            i = int(np.flatnonzero(np.isfinite(o[:, 0]))[0])
            ax.scatter(o[i, 0], o[i, 1], color=col, s=30, zorder=6, label=f"{spec.name} (static)")
        else:
            ax.plot(o[:, 0], o[:, 1], color=col, lw=1.2, ls=(0, (5, 2)), zorder=3,
                    label=f"{spec.name} (true path)")
    for k, d in enumerate(result.obstacle_distances):
        ax.add_patch(Circle(tuple(d["obstacle_position"][:2]), d["d_safety_spec"], fill=False,
                            ls="--", lw=0.8, edgecolor=OBSTACLE_COLORS[k % len(OBSTACLE_COLORS)],
                            zorder=3,
                            label="safety distance at closest approach" if k == 0 else None))


def _leg_top_view(ax: Axes, result: MissionResult) -> None:
    """Top view (m) of the avoidance leg: planned and flown paths, the obstacles' true paths
    and safety circles at their closest approach, and the contacts."""
    flight = result.flight
    t0, t1 = _leg_span(result)
    times = flight["times"]
    keep = (times >= t0) & (times <= t1)
    if np.count_nonzero(keep) < 2:
        keep = np.ones(times.shape, bool)
    flown, planned = flight["positions"][keep], flight["planned"][keep]
    pts = [flown[:, :2], planned[:, :2]]
    for d in result.obstacle_distances:
        pts.append(np.asarray(d["obstacle_position"])[None, :2]
                   + np.array([[-1.0, -1.0], [1.0, 1.0]]) * d["d_safety_spec"])
    pts = np.concatenate(pts)
    lo, hi = pts.min(axis=0) - 0.8, pts.max(axis=0) + 0.8
    grow = max(TOP_VIEW_ASPECT * (hi[0] - lo[0]) - (hi[1] - lo[1]), 0.0) / 2
    lo[1], hi[1] = lo[1] - grow, hi[1] + grow
    _prisms(ax, result, lo, hi)
    _leg_obstacles(ax, result, np.linspace(t0, t1, 200), lo, hi)
    ax.plot(flown[:, 0], flown[:, 1], color=COLORS[0], lw=2.4, zorder=4, label="flown (MuJoCo)")
    ax.plot(planned[:, 0], planned[:, 1], color=COLORS[0], **PLANNED_STYLE, zorder=4.05,
            label="planned")
    hits = [c["time"] for c in result.dynamics["contacts"] if t0 <= c["time"] <= t1]
    if hits:
        at = flight["positions"][np.searchsorted(times, hits).clip(0, len(times) - 1)]
        ax.scatter(at[:, 0], at[:, 1], color=CONTACT_COLOR, marker="X", s=40, zorder=6,
                   label="contact")
    metric_axes(ax, (lo[0], hi[0]), (lo[1], hi[1]), "y")
    ax.set_title(f"avoidance leg, top view (t = {t0 - result.t_origin:.1f} to "
                 f"{t1 - result.t_origin:.1f} s)", fontsize=9)
    legend_below(ax, ncol=2)


def _check(result: MissionResult) -> None:
    if result.flight is None or result.dynamics is None:
        raise ValueError(
            f"{result.scenario.name}: no simulated flight to plot (result.flight is None: the "
            "mission was flown by the kinematic UAV); fly it with "
            "MissionOptions(dynamics='mujoco') or --dynamics mujoco")


def dynamics_figure_object(result: MissionResult) -> Figure:
    """The :class:`~matplotlib.figure.Figure` that :func:`dynamics_figure` saves.

    Raises:
      ValueError: ``result`` has no simulated flight (``result.flight is None``).
    """
    _check(result)
    flight, report = result.flight, result.dynamics
    t = flight["times"] - result.t_origin
    fig = Figure(figsize=(12.0, 7.5), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(3, 2, width_ratios=(3, 2))
    ax_err = fig.add_subplot(gs[0, 0])
    ax_tilt = fig.add_subplot(gs[1, 0], sharex=ax_err)
    ax_thrust = fig.add_subplot(gs[2, 0], sharex=ax_err)
    _tracking_error(ax_err, t, flight, report, result.t_origin)
    _tilt(ax_tilt, t, flight, report)
    _thrust(ax_thrust, t, flight, report)
    series = [ax_err, ax_tilt, ax_thrust]
    _contacts(series, report["contacts"], result.t_origin)
    ax_err.set_xlim(float(t[0]), float(t[-1]) if len(t) > 1 else float(t[0]) + 1.0)
    for ax in series:
        _legend_right(ax)
    _leg_top_view(fig.add_subplot(gs[:, 1]), result)
    hz = report.get("control_hz")
    rate = "" if hz is None or not math.isfinite(hz) else f", control at {hz:g} Hz"
    fig.suptitle(f"{result.scenario.name}: flight of the simulated {report['vehicle']} "
                 f"(MuJoCo){rate}, {len(report['contacts'])} contacts", fontsize=9)
    return fig


def dynamics_figure(result: MissionResult, path: FileName) -> FileName:
    """Writes the PNG of a simulated flight (see the module docstring) to ``path`` atomically:
    tracking error (cm), tilt (degrees) against the tilt limit, total thrust (N) against the
    available thrust, over maneuver time (s), contacts marked; and a top view (m) of the
    avoidance leg, planned against flown. Returns ``path``.

    Raises:
      ValueError: ``result`` has no simulated flight (``result.flight is None``, a kinematic
        mission); nothing is written.
    """
    fig = dynamics_figure_object(result)
    save_figure(fig, path, bbox_inches="tight", pad_inches=0.1)
    return path
