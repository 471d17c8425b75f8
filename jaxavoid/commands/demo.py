"""``jaxavoid demo --out DIR``: the six paper cases in closed loop for b in {0, 1, 10}.

Prints a summary table (status, solve times, avoidance tf, deviations, true clearances) and
writes per-case figures (``DIR/<case>.png``), an animated GIF of one maneuver, one JSON report
per run (``DIR/reports/``) and ``DIR/summary.json``.

To stay fast, every run of a room type shares one compiled solver shape (nstep, P = 16 prisms,
K = 4 obstacle slots, quadratic tracks); the two shapes (Hall: horizontal only, MTI: 3D) compile
in parallel threads at the start, and JAX's persistent compilation cache makes later demos skip
compilation altogether.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ThreadPoolExecutor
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
    from ..world.scenario import Scenario

B_VALUES = (0.0, 1.0, 10.0)


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser("demo", help="the six paper cases for b in {0, 1, 10}: table, "
                                           "figures, GIF", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output directory")
    add_mission_options(p)
    p.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    p.add_argument("--gif-case", default="hall_perpendicular",
                   help="case animated in the GIF (b = 0)")
    p.add_argument("--html", metavar="FILE.html",
                   help="also write an interactive 3D view of the b = 0 run of every case (one "
                        "self-contained HTML file)")
    p.add_argument("--jobs", type=int, default=2, help="threads (default 2: one per room type)")
    p.set_defaults(func=main)


def _row(result, b):
    leg = result.avoidance_leg() or {}
    solves = result.solves
    wall = [s["wall_time_s"] for s in solves]
    first = solves[0] if solves else {}
    obs = result.obstacle_distances
    dmin = min((o["min_distance"] for o in obs), default=float("nan"))
    dsafe = min((o["d_safety_spec"] for o in obs), default=float("nan"))
    prism = min((p["min_clearance_distance"] for p in result.prism_distances),
                default=float("nan"))
    events = [e["event"] for e in result.events]
    return {
        "case": result.scenario.name, "b": b, "status": result.status, "safe": result.safe,
        "solves": len(solves), "first_solve_status": first.get("status"),
        "first_solve_s": first.get("wall_time_s"), "solve_s_total": sum(wall),
        "solve_s_max": max(wall, default=0.0),
        "starts": sum(len(s["attempts"]) for s in solves),
        "tf": leg.get("avoidance_tf"), "max_lateral_deviation": leg.get("max_lateral_deviation"),
        "max_rise": leg.get("max_vertical_deviation"), "max_dip": leg.get("min_vertical_deviation"),
        "min_obstacle_distance": dmin, "d_safety": dsafe, "min_prism_clearance": prism,
        "replans": sum(1 for s in solves if s["reason"] == "replan"),
        "fallbacks": sum(1 for e in events if e.startswith("fallback")),
        "mission_s": result.path.end, "sim_wall_s": result.wall_time,
    }


def table(rows: list[dict]) -> str:
    """The demo's results table, one line per mission row."""
    head = (f"{'case':20} {'b':>4} {'status':9} {'safe':5} {'solve':>10} {'solve s':>8} "
            f"{'tf s':>6} {'lat m':>6} {'rise m':>6} {'d_min m':>7} {'prism m':>7} {'replan':>6}")
    lines = [head, "-" * len(head)]
    for r in rows:
        first = r["first_solve_status"] or "-"
        lines.append(
            f"{r['case']:20} {r['b']:4g} {r['status']:9} {str(r['safe']):5} {first:>10} "
            f"{r['solve_s_total']:8.3f} {_n(r['tf']):>6} {_n(r['max_lateral_deviation']):>6} "
            f"{_n(r['max_rise']):>6} {_n(r['min_obstacle_distance']):>7} "
            f"{_n(r['min_prism_clearance']):>7} {r['replans']:6d}")
    return "\n".join(lines)


def _n(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def main(args: argparse.Namespace) -> int:
    """Flies the six paper cases for every b of :data:`B_VALUES` and writes the outputs."""
    from ..output.files import check_dir, check_file

    t_start = time.perf_counter()
    out = check_dir(args.out, "--out")  # before the work
    if args.html:
        check_file(args.html, "--html", (".html", ".htm"))
    setup_jax(args)
    from ..mission import runner as mission
    from ..mission.runner import MissionOptions, run_mission
    from ..world.scenario import paper_scenarios

    scenarios = paper_scenarios()
    groups = {}
    for sc in scenarios:
        groups.setdefault(sc.horizontal_only, []).append(sc)
    base = MissionOptions(nstep=args.nstep, seed=args.seed)
    t_warm = {}

    def warm_solver(sc):
        t0 = time.perf_counter()
        mission.warmup(sc, base)
        t_warm["hall" if sc.horizontal_only else "mti"] = time.perf_counter() - t0

    def warm_tracks():
        t0 = time.perf_counter()
        mission.warmup_tracks(scenarios[0], base)  # shapes of the missions' fits
        t_warm["tracks"] = time.perf_counter() - t0

    def fly(cases, bar):
        out_ = []
        for sc in cases:
            for b in B_VALUES:
                out_.append((sc, b, run_mission(sc, MissionOptions(nstep=args.nstep, b=b,
                                                                  seed=args.seed))))
                bar.update(1)
        return out_

    jobs = max(1, args.jobs)
    with ThreadPoolExecutor(jobs + 1) as ex:
        with compiling():
            waits = [ex.submit(warm_tracks)] + [ex.submit(warm_solver, v[0])
                                                for v in groups.values()]
            for w in waits:
                w.result()
        from tqdm.auto import tqdm

        with tqdm(total=len(scenarios) * len(B_VALUES), desc="flying missions",
                  unit="mission", leave=False) as bar:
            if jobs >= 2:
                flights = {k: ex.submit(fly, v, bar) for k, v in groups.items()}
                flown = {k: f.result() for k, f in flights.items()}
            else:
                flown = {k: fly(v, bar) for k, v in groups.items()}
    rows, results = [], {}
    for key in sorted(flown, key=lambda k: not k):  # Hall (horizontal) first
        for sc, b, res in flown[key]:
            rows.append(_row(res, b))
            results.setdefault(sc.name, []).append(res)
    order = {sc.name: i for i, sc in enumerate(scenarios)}
    rows.sort(key=lambda r: (order[r["case"]], r["b"]))
    gif_result = next((r for r in results.get(args.gif_case, []) if r.options.b == 0.0), None)

    def write(directory):
        return write_outputs(directory, scenarios, results, rows, gif_result, args, t_warm,
                             time.perf_counter() - t_start)

    with Spinner("writing figures and reports"):
        _, code = write_or_fallback("demo", out, write)
    wall = time.perf_counter() - t_start
    print(table(rows))
    solve_times = [s["wall_time_s"] for rs in results.values() for r in rs for s in r.solves]
    warm = ", ".join(f"{k} {v:.1f} s" for k, v in sorted(t_warm.items()))
    print(f"\n{len(rows)} missions, {len(solve_times)} solves "
          f"(median {sorted(solve_times)[len(solve_times) // 2]:.3f} s per decision, all starts); "
          f"compile/warm-up: {warm}")
    ok = all(r["safe"] for r in rows) and all(r["status"] == "completed" for r in rows)
    print(f"all completed and safe: {ok}; figures in {out}; demo wall time {wall:.1f} s")
    return code or (0 if ok else 1)


def write_outputs(out: str | Path, scenarios: list[Scenario],
                  results: dict[str, list[MissionResult]], rows: list[dict],
                  gif_result: MissionResult | None, args: argparse.Namespace,
                  t_warm: dict[str, float], wall: float) -> dict[str, Path]:
    """Figures, GIF, per-run reports and ``summary.json`` in ``out``; returns ``{name: path}``."""
    from ..mission import log as mission_log
    from ..output import plot
    from ..output.files import atomic_open

    out = Path(out)
    (out / "reports").mkdir(parents=True, exist_ok=True)
    files = {}
    for sc in scenarios:
        for res in results[sc.name]:
            name = f"{sc.name}_b{res.options.b:g}"
            files[name] = out / "reports" / f"{name}.json"
            with atomic_open(files[name], "w") as f:
                json.dump(res.report(), f, indent=1, allow_nan=False)
        files[sc.name] = plot.scenario_figure(results[sc.name], out / f"{sc.name}.png")
    if gif_result is not None and not args.no_gif:
        files["gif"] = plot.animate(gif_result, out / f"{args.gif_case}_b0.gif")
    if args.html:
        from ..output.html import write_html

        html = Path(args.html) if out == Path(args.out) else out / Path(args.html).name
        files["html"] = write_html([results[sc.name][0] for sc in scenarios], html)
    files["summary"] = out / "summary.json"
    with atomic_open(files["summary"], "w") as f:
        json.dump(mission_log.json_ready({"rows": rows, "wall_time_s": wall, "warmup_s": t_warm,
                                  "nstep": args.nstep}), f, indent=1, allow_nan=False)
    return files
