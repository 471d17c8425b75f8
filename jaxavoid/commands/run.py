"""``jaxavoid run SCENARIO --out DIR``: fly one scenario's mission in closed loop.

A multi-UAV scenario (``[[uav]]`` tables, e.g. ``fleet/corridor_head_on``) is flown by
:mod:`jaxavoid.commands.fleet_run` instead, with each deconfliction scheme (``--scheme``).

Writes to DIR: ``report.json`` (events, solves, true distances), ``trajectory.csv``
(t, x, y, z, vx, vy, vz), ``mission.plan`` (QGroundControl), ``mission.png`` (paths and speed),
with ``--dynamics mujoco`` ``dynamics.png`` (tracking error, tilt, thrust, contacts) and, with
``--gif``, ``maneuver.gif``. Exit code 0 when the mission completed safely, 1 when it
aborted, timed out or was unsafe (the report says why), 2 on bad input, including a route that
fails the pre-flight check (a waypoint out of the band or in a prism, a leg through a prism, a
leg faster than v_max, a waypoint where the UAV cannot brake): then nothing is flown or written.

The flight plan and the trajectory CSV are written only for a mission that completed safely;
``--force`` writes them anyway, with a warning inside, and the exit code stays 1.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from .common import (
    Spinner,
    Subparsers,
    add_mission_options,
    compiling,
    setup_jax,
    write_or_fallback,
)

if TYPE_CHECKING:
    from ..mission.summary import MissionResult

DEFAULT_HOME = "42.1699,-8.6874"  # University of Vigo (the paper's site)


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="fly a scenario's route in closed loop (sense, fit, avoid, re-plan, fallback)",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("scenario", help="scenario file, or a name under scenarios/ "
                                    "(e.g. hall_perpendicular, extra/hall_stop)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--b", type=float, default=None, help="deviation weight b (default: file's)")
    p.add_argument("--a", type=float, default=None, help="time weight a (default: file's)")
    add_mission_options(p)
    p.add_argument("--occlusion", action="store_true", help="prisms block the sensors")
    p.add_argument("--home", default=DEFAULT_HOME, help="home LAT,LON of the .plan (degrees)")
    p.add_argument("--heading", type=float, default=0.0,
                   help="room x axis, degrees counter-clockwise from east (.plan)")
    p.add_argument("--firmware", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--gif", action="store_true", help="also write an animated GIF")
    p.add_argument("--html", metavar="FILE.html",
                   help="also write an interactive 3D view (one self-contained HTML file: "
                        "prisms, planned and flown paths, obstacles' true and predicted motion "
                        "with a time slider, replans)")
    p.add_argument("--force", action="store_true",
                   help="write the .plan and CSV even for a mission that is not completed and "
                        "safe (they then carry a warning; the exit code stays 1)")
    p.add_argument("--dynamics", choices=("kinematic", "mujoco"), default="kinematic",
                   help="kinematic: the UAV is where its plan says (the paper's model); mujoco: "
                        "a simulated quadrotor with an SE(3) controller tracks the plans, and "
                        "its true flight is scored (contacts, tracking error, clearances)")
    p.add_argument("--vehicle", metavar="FILE.toml", default=None,
                   help="vehicle file of --dynamics mujoco (default: "
                        "scenarios/vehicles/quad_x.toml)")
    p.add_argument("--smoothness", type=float, default=0.0, metavar="C",
                   help="weight (1/m^2) of an optional smoothness term in the NLP's cost, "
                        "(C / nstep) sum |P[i+1] - 2 P[i] + P[i-1]|^2 (default 0: the paper's "
                        "cost)")
    p.add_argument("--plan-around", action="store_true",
                   help="detour route legs that cross a prism (voxel A*, hovering at each turn) "
                        "instead of refusing the route")
    p.add_argument("--scheme", choices=("priority", "jacobi", "both"), default="both",
                   help="multi-UAV scenarios ([[uav]] tables): the deconfliction scheme of "
                        "each decision (default: fly the mission with each)")
    p.add_argument("--ignore-unknown", action="store_true",
                   help='treat the room\'s kind = "unknown" prisms (space no scanner ray passed '
                        "through) as free; by default they are obstacles")
    p.set_defaults(func=main)


def summary_lines(result: MissionResult) -> list[str]:
    """The mission's outcome, events, solves and closest approaches, one line each."""
    leg = result.avoidance_leg() or {}
    lines = [f"{result.scenario.name}: {result.status}, "
             f"{'safe' if result.safe else 'UNSAFE'}, mission time {result.path.end:.2f} s"]
    for e in result.events:
        if e["event"] in ("track_fit", "sense_window", "hover", "fallback_hold",
                          "conflict_check"):
            continue
        extra = {k: v for k, v in e.items() if k not in ("time", "event") and not isinstance(
            v, (list, dict))}
        lines.append(f"  t={e['time']:7.2f}  {e['event']:16} "
                     + ", ".join(f"{k}={_fmt(v)}" for k, v in extra.items()))
    for s in result.solves:
        lines.append(f"  solve {s['reason']:7} at t={s['time']:.2f}: {s['status']}, "
                     f"{s['wall_time_s']:.3f} s, tf={_fmt(s.get('tf'))}, "
                     f"objective={_fmt(s.get('objective'))}")
    if leg:
        lines.append(f"  avoidance leg: tf={_fmt(leg.get('avoidance_tf'))} s, max lateral "
                     f"deviation {leg['max_lateral_deviation']:.3f} m, max rise "
                     f"{leg['max_vertical_deviation']:.3f} m")
    for o in result.obstacle_distances:
        lines.append(f"  true min distance to {o['obstacle']}: {o['min_distance']:.3f} m "
                     f"(safety {o['d_safety_spec']:.2f} m) at t={o['time']:.2f}")
    worst = min(result.prism_distances, key=lambda p: p["min_clearance_distance"], default=None)
    if worst:
        lines.append(f"  closest prism: {worst['prism']} {worst['min_distance']:.3f} m "
                     f"({worst['min_clearance_distance']:.3f} m outside its clearance)")
    d = result.dynamics
    if d:
        te = d["tracking_error"]
        lines.append(f"  {d['vehicle']} (MuJoCo): tracking error p50 {te['p50']:.3f} m, p95 "
                     f"{te['p95']:.3f} m, max {te['max']:.3f} m; max tilt "
                     f"{d['tilt']['max_deg']:.1f} deg (limit {d['tilt']['limit_deg']:.0f}); "
                     f"max thrust {d['thrust']['max_ratio']:.0%} of the rotors'; "
                     f"{len(d['contacts'])} contacts")
        for c in d["contacts"]:
            lines.append(f"  CONTACT at t={c['time']:.2f}: {c['uav_geom']} with {c['other']} "
                         f"({c['depth']:.3f} m deep)")
    return lines


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def write_outputs(result: MissionResult, out: str | Path, *,
                  home: tuple[float, float] = (42.1699, -8.6874), heading: float = 0.0,
                  firmware: str = "px4", gif: bool = False, stem: str = "", force: bool = False,
                  html: str | Path | None = None) -> dict[str, Path]:
    """Writes the report, figure (and GIF, and the HTML view to the file ``html``) and, for a
    completed safe mission or with ``force``, the trajectory CSV and the ``.plan``; returns
    ``{kind: path}``."""
    from ..output import export, plot
    from ..output.files import atomic_open

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    files["report"] = out / f"{stem}report.json"
    with atomic_open(files["report"], "w") as f:
        json.dump(result.report(), f, indent=1, allow_nan=False)
    if force or (result.completed and result.safe):
        files["csv"] = out / f"{stem}trajectory.csv"
        export.write_result_csv(result, files["csv"], force=force)
        files["plan"] = out / f"{stem}mission.plan"
        export.write_plan(export.result_plan(result, home_lat=home[0], home_lon=home[1],
                                             heading_deg=heading, firmware=firmware,
                                             force=force), files["plan"])
    files["figure"] = plot.scenario_figure([result], out / f"{stem}mission.png",
                                           labels=[f"b = {_b(result):g}"])
    if result.flight is not None:
        from ..output.dynamics_plot import dynamics_figure

        files["dynamics"] = dynamics_figure(result, out / f"{stem}dynamics.png")
    if gif:
        files["gif"] = plot.animate(result, out / f"{stem}maneuver.gif")
    if html:
        from ..output.html import write_html

        files["html"] = write_html(result, html)
    return files


def _b(result):
    return result.scenario.b if result.options.b is None else result.options.b


def _beside(file, directory, out):
    """``file`` itself when writing to ``out``, else its name inside the fall-back directory."""
    if not file or Path(directory) == Path(out):
        return file
    return Path(directory) / Path(file).name


def main(args: argparse.Namespace) -> int:
    """Flies the scenario's mission and writes its outputs (see the module docstring)."""
    from ..output.export import parse_home
    from ..output.files import check_dir, check_file

    t0 = time.perf_counter()
    home = parse_home(args.home)  # every output is checked before the work
    out = check_dir(args.out, "--out")
    if args.html:
        check_file(args.html, "--html", (".html", ".htm"))
    setup_jax(args)
    from .fleet_run import fleet_scenario_path, run_fleet

    fleet = fleet_scenario_path(args.scenario)
    if fleet is not None:
        code = run_fleet(args, out, fleet)
        print(f"done in {time.perf_counter() - t0:.1f} s")
        return code
    from ..mission.runner import MissionOptions, run_mission, warmup
    from ..world.preflight import preflight
    from ..world.scenario import load_scenario

    vehicle = None
    if args.dynamics == "mujoco" or args.vehicle:
        from ..dynamics import load_vehicle

        vehicle = load_vehicle(args.vehicle)
    scenario = load_scenario(args.scenario)
    if args.ignore_unknown:
        import dataclasses

        scenario = dataclasses.replace(scenario, room=scenario.room.without_unknown())
    if scenario.route is None:
        print(f"note: {scenario.name} has no [route]; flying its avoidance leg alone")
    options = MissionOptions(nstep=args.nstep, a=args.a, b=args.b, seed=args.seed,
                             occlusion=args.occlusion,
                             preflight="plan" if args.plan_around else "refuse",
                             dynamics=args.dynamics, vehicle=vehicle,
                             smoothness=args.smoothness)
    preflight(scenario, mode=options.preflight)  # before compiling; run_mission checks again
    if scenario.obstacles:
        with compiling():
            warmup(scenario, options)
    with Spinner("flying the mission in closed loop"):
        result = run_mission(scenario, options)
    with Spinner("writing the report, figures and exports"):
        files, code = write_or_fallback("run", out, lambda d: write_outputs(
            result, d, home=home, heading=args.heading, firmware=args.firmware, gif=args.gif,
            force=args.force, html=_beside(args.html, d, out)))
    print("\n".join(summary_lines(result)))
    print("wrote " + ", ".join(str(p) for p in files.values()))
    if not (result.completed and result.safe):
        if args.force:
            print("warning: the mission is not completed and safe; trajectory.csv and "
                  "mission.plan were written because of --force and carry a warning",
                  file=sys.stderr)
        else:
            print("not written: trajectory.csv, mission.plan (the mission is not completed and "
                  "safe; --force writes them with a warning)", file=sys.stderr)
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return code or (0 if (result.completed and result.safe) else 1)
