"""``jaxavoid run SCENARIO --out DIR``: fly one scenario's mission in closed loop.

Writes to DIR: ``report.json`` (events, solves, true distances), ``trajectory.csv``
(t, x, y, z, vx, vy, vz), ``mission.plan`` (QGroundControl), ``mission.png`` (paths and speed)
and, with ``--gif``, ``maneuver.gif``. Exit code 0 when the mission completed safely, 1 when it
aborted, timed out or was unsafe (the report says why), 2 on bad input, including a route that
fails the pre-flight check (a waypoint out of the band or in a prism, a leg through a prism, a
leg faster than v_max, a waypoint where the UAV cannot brake): then nothing is flown or written.

The flight plan and the trajectory CSV are written only for a mission that completed safely;
``--force`` writes them anyway, with a warning inside, and the exit code stays 1.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

DEFAULT_HOME = "42.1699,-8.6874"  # University of Vigo (the paper's site)


def setup_jax(cache_dir=None, use_cache=True):
    """Enables float64 and (unless disabled) JAX's persistent compilation cache.

    The cache directory is ``cache_dir``, else ``$JAXAVOID_CACHE_DIR``, else
    ``~/.cache/jaxavoid/jax``: a second run of the same shapes then skips XLA compilation.
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    if use_cache:
        d = cache_dir or os.environ.get("JAXAVOID_CACHE_DIR") or os.path.join(
            os.path.expanduser("~"), ".cache", "jaxavoid", "jax")
        try:
            os.makedirs(d, exist_ok=True)
            jax.config.update("jax_compilation_cache_dir", d)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        except OSError as e:  # read-only home: run without the cache
            print(f"warning: compilation cache disabled ({e})", file=sys.stderr)
    return jax


def add_common(p):
    p.add_argument("--nstep", type=int, default=40, help="collocation points (default 40)")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--cache-dir", default=None, help="persistent XLA compilation cache")
    p.add_argument("--no-cache", action="store_true", help="do not use the compilation cache")


def parse_home(text):
    from ..errors import JaxavoidError

    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise JaxavoidError(f"--home = {text!r}: expected LAT,LON in degrees") from None
    return lat, lon


def register(subparsers):
    p = subparsers.add_parser(
        "run", help="fly a scenario's route in closed loop (sense, fit, avoid, re-plan, fallback)",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("scenario", help="scenario file, or a name under scenarios/ "
                                    "(e.g. hall_perpendicular, extra/hall_stop)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--b", type=float, default=None, help="deviation weight b (default: file's)")
    p.add_argument("--a", type=float, default=None, help="time weight a (default: file's)")
    add_common(p)
    p.add_argument("--occlusion", action="store_true", help="prisms block the sensors")
    p.add_argument("--home", default=DEFAULT_HOME, help="home LAT,LON of the .plan (degrees)")
    p.add_argument("--heading", type=float, default=0.0,
                   help="room x axis, degrees counter-clockwise from east (.plan)")
    p.add_argument("--firmware", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--gif", action="store_true", help="also write an animated GIF")
    p.add_argument("--force", action="store_true",
                   help="write the .plan and CSV even for a mission that is not completed and "
                        "safe (they then carry a warning; the exit code stays 1)")
    p.add_argument("--plan-around", action="store_true",
                   help="detour route legs that cross a prism (voxel A*, hovering at each turn) "
                        "instead of refusing the route")
    p.set_defaults(func=main)


def summary_lines(result):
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
    return lines


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def write_outputs(result, out, *, home=(42.1699, -8.6874), heading=0.0, firmware="px4",
                  gif=False, stem="", force=False):
    """Writes the report, figure (and GIF) and, for a completed safe mission or with ``force``,
    the trajectory CSV and the ``.plan``; returns ``{kind: path}``."""
    from ..output import export, plot

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    files["report"] = out / f"{stem}report.json"
    with open(files["report"], "w") as f:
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
    if gif:
        files["gif"] = plot.animate(result, out / f"{stem}maneuver.gif")
    return files


def _b(result):
    return result.scenario.b if result.options.b is None else result.options.b


def main(args) -> int:
    t0 = time.perf_counter()
    setup_jax(args.cache_dir, not args.no_cache)
    from ..mission.runner import MissionOptions, run_mission
    from ..world.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if scenario.route is None:
        print(f"note: {scenario.name} has no [route]; flying its avoidance leg alone")
    options = MissionOptions(nstep=args.nstep, a=args.a, b=args.b, seed=args.seed,
                             occlusion=args.occlusion,
                             preflight="plan" if args.plan_around else "refuse")
    result = run_mission(scenario, options)
    files = write_outputs(result, args.out, home=parse_home(args.home), heading=args.heading,
                          firmware=args.firmware, gif=args.gif, force=args.force)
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
    return 0 if (result.completed and result.safe) else 1
