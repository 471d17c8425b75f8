"""An interactive 3D view of flown missions: one self-contained HTML file (plotly).

:func:`mission_figure` draws one :class:`~jaxavoid.mission.MissionResult` as a plotly figure:

* the room's prisms (translucent boxes; hover gives the name) and the flight band's ceiling
  ``h_max`` is the z range;
* the scheduled route (dotted, with its waypoints), the path flown (solid) and every NLP plan the
  UAV adopted (dashed: the avoidance plan and each re-plan, with the time and status of its solve);
* the replans: a diamond where the UAV was when each solve ran (hover: reason, time, status,
  wall time);
* each obstacle's true motion (solid, thin) and, for every logged track fit, its predicted
  motion from that moment (dotted, over the prediction's horizon);
* a time slider (and play button) over mission time: the UAV, each obstacle's true position and
  its latest prediction at that time.

Units are metres and seconds; mission time T is 0 at the departure from the first waypoint.
:func:`write_html` writes one or more missions to one file that embeds plotly.js, so it opens
offline in any browser. plotly was chosen because its 3D scenes (WebGL), hover text and
animation frames with a slider need no server and no JavaScript of our own, and its
``write_html``/``to_html`` embed the library in the file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .files import FileName, atomic_open

if TYPE_CHECKING:
    import plotly.graph_objects as go

    from ..mission.summary import MissionResult

FRAME_STEP = 0.25  # seconds between slider frames
PREDICTION_S = 6.0  # horizon of a drawn prediction, seconds
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
OBSTACLE_COLORS = ("#555555", "#e377c2", "#17becf", "#bcbd22")


def _go():
    import plotly.graph_objects as go

    return go


def _box_mesh(prisms):
    """One Mesh3d's vertices and triangles for all prisms (8 vertices, 12 triangles each)."""
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [2, 3, 7], [2, 7, 6], [1, 2, 6], [1, 6, 5], [0, 3, 7], [0, 7, 4]])
    verts, tris, text = [], [], []
    for n, p in enumerate(prisms):
        lo = np.asarray(p.center) - np.asarray(p.half)
        hi = np.asarray(p.center) + np.asarray(p.half)
        v = np.array([[lo[0], lo[1], lo[2]], [hi[0], lo[1], lo[2]], [hi[0], hi[1], lo[2]],
                      [lo[0], hi[1], lo[2]], [lo[0], lo[1], hi[2]], [hi[0], lo[1], hi[2]],
                      [hi[0], hi[1], hi[2]], [lo[0], hi[1], hi[2]]])
        verts.append(v)
        tris.append(faces + 8 * n)
        text += [p.name] * 8
    if not verts:
        return None
    return np.concatenate(verts), np.concatenate(tris), text


def _predictions(result):
    """``[(T_fit, name, position, velocity, acceleration)]`` of every logged track fit."""
    out = []
    for e in result.events:
        if e["event"] != "track_fit":
            continue
        for tr in e.get("tracks", []):
            acc = tr.get("acceleration") or [0.0, 0.0, 0.0]
            out.append((float(e["time"]), tr["obstacle"], np.asarray(tr["position"], float),
                        np.asarray(tr["velocity"], float), np.asarray(acc, float)))
    return out


def _predicted_at(preds, name, T):
    """The latest prediction of obstacle ``name`` made at or before ``T``, evaluated at ``T``."""
    best = None
    for t_fit, n, p, v, a in preds:
        if n == name and t_fit <= T + 1e-9 and (best is None or t_fit >= best[0]):
            best = (t_fit, p, v, a)
    if best is None:
        return None
    dt = T - best[0]
    return best[1] + best[2] * dt + 0.5 * best[3] * dt * dt


def mission_figure(result: MissionResult, title: str | None = None) -> go.Figure:
    """A plotly ``Figure`` of a flown mission (see the module docstring)."""
    go = _go()
    sc = result.scenario
    path = result.path
    route = sc.route.waypoints if sc.route is not None else (sc.start, sc.end)
    wp = np.asarray(route, float)
    preds = _predictions(result)
    traces = (_room_traces(go, sc.room.prisms) + [_route_trace(go, wp), _flown_trace(go, path)]
              + _plan_traces(go, result) + _solve_traces(go, result)
              + _obstacle_traces(go, result, preds))
    times = np.arange(path.start, path.end + 1e-9, FRAME_STEP)
    first_moving = len(traces)
    traces += _moving(result, preds, times[0])
    frames = []
    for T in times:
        data = _moving(result, preds, T)
        frames.append(go.Frame(data=data, name=f"{T:.2f}",
                               traces=list(range(first_moving, first_moving + len(data)))))
    fig = go.Figure(data=traces, frames=frames)
    p = path.positions
    lo = np.minimum(p.min(axis=0), wp.min(axis=0)) - 2.0
    hi = np.maximum(p.max(axis=0), wp.max(axis=0)) + 2.0
    fig.update_layout(**_layout(result, title, times, lo, hi))
    return fig


def _room_traces(go, prisms):
    """The room's prisms as one translucent Mesh3d (none for an empty room)."""
    mesh = _box_mesh(prisms)
    if mesh is None:
        return []
    v, t, names = mesh
    return [go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=t[:, 0], j=t[:, 1], k=t[:, 2],
                      color="#9a9a9a", opacity=0.18, name="room prisms",
                      text=names, hovertemplate="%{text}<extra>prism</extra>",
                      showlegend=True, flatshading=True)]


def _route_trace(go, wp):
    """The scheduled route through the ``(n, 3)`` waypoints ``wp`` (metres), dotted."""
    return go.Scatter3d(x=wp[:, 0], y=wp[:, 1], z=wp[:, 2], mode="lines+markers",
                        name="scheduled route", line=dict(color="black", dash="dot", width=3),
                        marker=dict(symbol="square", size=4, color="black"),
                        text=[f"WP{i + 1}" for i in range(len(wp))],
                        hovertemplate="%{text} (%{x:.2f}, %{y:.2f}, %{z:.2f}) m")


def _flown_trace(go, path):
    """The path flown, solid, with mission time T in the hover."""
    p = path.positions
    return go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="lines", name="flown path",
                        line=dict(color=COLORS[0], width=6),
                        customdata=path.times, hovertemplate=(
                            "T = %{customdata:.2f} s<br>(%{x:.2f}, %{y:.2f}, %{z:.2f}) m"
                            "<extra>flown</extra>"))


def _plan_traces(go, result):
    """Every adopted NLP plan, dashed, named by its kind and start time T."""
    traces = []
    for n, plan in enumerate(result.plans):
        q = plan["path"].positions
        solve = next((s for s in result.solves if abs(s["time"] - plan["t0"]) < 1e-9), {})
        traces.append(go.Scatter3d(
            x=q[:, 0], y=q[:, 1], z=q[:, 2], mode="lines",
            name=f"plan {n + 1}: {plan['kind']} at T = {plan['t0']:.2f} s",
            line=dict(color=COLORS[(n + 1) % len(COLORS)], width=3, dash="dash"),
            hovertemplate=f"{plan['kind']} plan, solve {solve.get('status', '?')}<extra></extra>"))
    return traces


def _solve_traces(go, result):
    """A diamond where the UAV was at each solve (none without solves)."""
    if not result.solves:
        return []
    at = np.array([result.path.at(s["time"])[0] for s in result.solves])
    info = [f"{s['reason']} solve at T = {s['time']:.2f} s: {s['status']}, "
            f"{s['wall_time_s']:.3f} s" for s in result.solves]
    return [go.Scatter3d(x=at[:, 0], y=at[:, 1], z=at[:, 2], mode="markers",
                         name="solves (avoid / replan)", text=info,
                         marker=dict(symbol="diamond", size=6, color="orange"),
                         hovertemplate="%{text}<extra></extra>")]


def _obstacle_traces(go, result, preds):
    """Per obstacle: its true motion over the mission and its predictions from every fit."""
    path = result.path
    T_all = np.linspace(path.start, path.end, 400)
    traces = []
    for k, spec in enumerate(result.scenario.obstacles):
        col = OBSTACLE_COLORS[k % len(OBSTACLE_COLORS)]
        o = result.obstacle_position(k, T_all)
        traces.append(go.Scatter3d(x=o[:, 0], y=o[:, 1], z=o[:, 2], mode="lines",
                                   name=f"{spec.name}: true motion", line=dict(color=col, width=3),
                                   customdata=T_all, hovertemplate=(
                                       "T = %{customdata:.2f} s<extra>true</extra>")))
        segs = []
        for t_fit, name, p0, v0, a0 in preds:
            if name != spec.name:
                continue
            dt = np.linspace(0.0, min(PREDICTION_S, max(path.end - t_fit, 0.1)), 25)
            q = p0 + v0 * dt[:, None] + 0.5 * a0 * dt[:, None] ** 2
            segs.append(np.vstack([q, np.full((1, 3), np.nan)]))
        if segs:
            q = np.concatenate(segs)
            traces.append(go.Scatter3d(x=q[:, 0], y=q[:, 1], z=q[:, 2], mode="lines",
                                       name=f"{spec.name}: predicted motion (each fit)",
                                       line=dict(color=col, width=2, dash="dot"),
                                       hoverinfo="skip", connectgaps=False))
    return traces


def _layout(result, title, times, lo, hi):
    """``update_layout`` arguments: title, scene ranges ``lo``/``hi`` (metres), legend, the
    slider over the frame ``times`` (seconds) and the play/pause buttons."""
    sc = result.scenario
    steps = [dict(method="animate", label=f"{T:.1f}",
                  args=[[f"{T:.2f}"], dict(mode="immediate", frame=dict(duration=0, redraw=True),
                                           transition=dict(duration=0))]) for T in times]
    return dict(
        title=title or f"{sc.name}: {result.status}, {'safe' if result.safe else 'UNSAFE'}",
        scene=dict(xaxis=dict(title="x (m)", range=[lo[0], hi[0]]),
                   yaxis=dict(title="y (m)", range=[lo[1], hi[1]]),
                   zaxis=dict(title="z (m)", range=[0.0, sc.room.h_max]),
                   aspectmode="data", camera=dict(eye=dict(x=-0.5, y=-1.7, z=1.5))),
        legend=dict(x=0.0, y=1.0, bgcolor="rgba(255,255,255,0.7)"),
        margin=dict(l=0, r=0, t=40, b=0), height=720,
        sliders=[dict(active=0, steps=steps, x=0.08, len=0.9, y=0.02,
                      currentvalue=dict(prefix="mission time T (s) = "))],
        updatemenus=[dict(type="buttons", x=0.0, y=0.06, showactive=False, buttons=[
            dict(label="play", method="animate",
                 args=[None, dict(frame=dict(duration=120, redraw=True), fromcurrent=True)]),
            dict(label="pause", method="animate",
                 args=[[None], dict(mode="immediate", frame=dict(duration=0, redraw=False))])])],
    )


def _moving(result, preds, T):
    """The slider's traces at mission time ``T``: UAV, then per obstacle true and predicted."""
    go = _go()
    u = result.path.at(T)[0]
    data = [go.Scatter3d(x=[u[0]], y=[u[1]], z=[u[2]], mode="markers", name="UAV at T",
                         marker=dict(size=7, color=COLORS[0], symbol="circle"))]
    for k, spec in enumerate(result.scenario.obstacles):
        col = OBSTACLE_COLORS[k % len(OBSTACLE_COLORS)]
        o = result.obstacle_position(k, T)[0]
        data.append(go.Scatter3d(x=[o[0]], y=[o[1]], z=[o[2]], mode="markers",
                                 name=f"{spec.name} at T (true)",
                                 marker=dict(size=7, color=col)))
        q = _predicted_at(preds, spec.name, T)
        q = [np.nan] * 3 if q is None else q
        data.append(go.Scatter3d(x=[q[0]], y=[q[1]], z=[q[2]], mode="markers",
                                 name=f"{spec.name} at T (predicted)",
                                 marker=dict(size=7, color=col, symbol="circle-open")))
    return data


def html_document(results: Sequence[MissionResult],
                  titles: Sequence[str | None] | None = None) -> str:
    """One HTML page with a 3D view per mission, plotly.js embedded once (self-contained)."""
    parts = []
    for n, r in enumerate(results):
        fig = mission_figure(r, None if titles is None else titles[n])
        parts.append(fig.to_html(full_html=False, include_plotlyjs=(n == 0),
                                 auto_play=False, div_id=f"mission-{n}"))
    names = ", ".join(r.scenario.name for r in results)
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
            f"<title>jaxavoid: {names}</title></head>\n<body>\n"
            + "\n".join(parts) + "\n</body></html>\n")


def write_html(results: MissionResult | Sequence[MissionResult], path: FileName) -> Path:
    """Writes one or more missions (a result or a list) as one self-contained HTML file,
    atomically; returns the path."""
    if not isinstance(results, (list, tuple)):
        results = [results]
    with atomic_open(path, "w", encoding="utf-8") as f:
        f.write(html_document(results))
    return Path(path)
