"""Plans flown by a MuJoCo quadrotor: tracking, clearances, contacts, speed (issue 15).

Three parts, every mission flown with ``MissionOptions(dynamics="mujoco")`` and the default
vehicle (``scenarios/vehicles/quad_x.toml``) through :func:`jaxavoid.mission.run_missions`
(a pool of ``--workers`` processes, each compiling the solver once per room type; every
mission's wall time leaves compilation out):

1. **cases**: the six paper cases and ``scenarios/extra/``: status, contacts, tracking error
   (p50, p95, max), planned and achieved closest approach to each obstacle and clearance to
   the prisms, tilt and thrust against their limits, the real-time factor. Every case whose
   achieved clearance falls more than 0.1 m below the planned one is listed with its cause.
2. **real-time factor**: every case flown again in this process, one at a time after a
   warm-up flight of its room type (the pool's processes share the two cores and each
   other's compilations, so their wall times are not a single mission's), and the simulation
   alone (a hover and a 12 m leg, no solver).
3. **tracking margin**: the two crossing cases at v_max in {1, 2, 3} m/s and a_max in
   {0.5, 1, 2} m/s^2 (schedules scaled to the speed), for the default vehicle and a heavier,
   slower one (``scenarios/vehicles/heavy_x.toml``), then again with the safety distance's
   buffer raised by the p95 tracking error of the first run: the clearance lost to tracking
   and whether the buffer restores ``d_safety``.

Writes ``bench/results/dynamics.md``, ``dynamics.json`` and ``dynamics_margin.png``.

    python bench/dynamics.py            # ~3 min on 2 cores
    python bench/dynamics.py --quick    # cases only, no margin study
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
sys.path.insert(0, str(ROOT / "bench"))

from machine import describe, header, pin_threads  # noqa: E402

pin_threads()

CASES = ("hall_static", "hall_perpendicular", "hall_colinear", "hall_oblique", "mti_vertical",
         "mti_curved", "extra/hall_parked", "extra/hall_parked_leaves", "extra/hall_stop")
MARGIN_CASES = ("hall_perpendicular", "hall_oblique")
MARGIN_VEHICLES = ("quad_x", "heavy_x")
SPEEDS = (1.0, 2.0, 3.0)
ACCELERATIONS = (0.5, 1.0, 2.0)
LOST_LIMIT = 0.1  # m: achieved clearance this far below the planned one is listed
TARGET_P95, TARGET_MAX, TARGET_RTF = 0.10, 0.25, 10.0


def case_row(name: str, result) -> dict:
    """The figures of one mission flown with dynamics."""
    d = result.dynamics
    te = d["tracking_error"]
    obstacles = []
    for achieved, planned in zip(result.obstacle_distances, d["planned_obstacles"], strict=True):
        obstacles.append(dict(
            obstacle=achieved["obstacle"], d_safety=achieved["d_safety_spec"],
            planned=planned["min_distance"], achieved=achieved["min_distance"],
            lost=planned["min_distance"] - achieved["min_distance"],
            ok=achieved["min_distance"] >= achieved["d_safety_spec"] - te["max"] - 1e-9))
    counted = [(a, p) for a, p in zip(result.prism_distances, d["planned_prisms"], strict=True)
               if a["counts"]]
    prism = min(counted, key=lambda ap: ap[0]["min_distance"], default=None)
    duration = result.path.end - result.path.start
    return dict(
        case=name, status=result.status, safe=result.safe, contacts=d["contacts"],
        p50=te["p50"], p95=te["p95"], max=te["max"], max_time=te["max_time"],
        cross_p95=te["cross_p95"], cross_max=te["cross_max"],
        tilt_deg=d["tilt"]["max_deg"], tilt_limit_deg=d["tilt"]["limit_deg"],
        thrust_ratio=d["thrust"]["max_ratio"], saturated=d["saturated_fraction"],
        obstacles=obstacles,
        prism=None if prism is None else dict(
            prism=prism[0]["prism"], planned=prism[1]["min_distance"],
            achieved=prism[0]["min_distance"]),
        mission_s=duration, wall_s=result.wall_time, rtf=duration / result.wall_time,
        solves=[s["status"] for s in result.solves])


def lost_causes(rows: list[dict]) -> list[str]:
    """The cases whose achieved clearance fell more than LOST_LIMIT below the planned one."""
    out = []
    for r in rows:
        for o in r["obstacles"]:
            if o["lost"] > LOST_LIMIT:
                out.append(f"{r['case']}: {o['obstacle']} planned {o['planned']:.3f} m, "
                           f"achieved {o['achieved']:.3f} m (tracking error max {r['max']:.3f} "
                           f"m at t = {r['max_time']:.2f} s)")
    return out


def simulation_rtf() -> dict:
    """Real-time factor of the simulation alone: 4 s hover and a ramped 12 m leg."""
    from jaxavoid.dynamics import Quadrotor, load_vehicle, ramped_straight
    from jaxavoid.world.path import hover

    sim = Quadrotor(load_vehicle(), [1.0, 1.0, 1.2], 0.0)
    leg = ramped_straight([1.0, 1.0, 1.2], [13.0, 1.0, 1.2], 4.0, 6.0, 2.0, 1.0)
    t0 = time.perf_counter()
    sim.advance(hover([1.0, 1.0, 1.2], 0.0, 4.0), 4.0)
    sim.advance(leg, leg.end)
    wall = time.perf_counter() - t0
    return dict(simulated_s=leg.end, wall_s=wall, rtf=leg.end / wall,
                steps=len(sim.record.times))


def scaled(scenario, v_max: float, a_max: float):
    """``scenario`` at other limits, its schedules scaled so each leg keeps its speed ratio."""
    k = scenario.v_max / v_max
    route = scenario.route
    if route is not None:
        route = dataclasses.replace(route, tf_sched=tuple(t * k for t in route.tf_sched))
    return dataclasses.replace(scenario, v_max=v_max, a_max=a_max, route=route,
                               tf_sched=scenario.tf_sched * k)


def margin_study(run, options) -> list[dict]:
    """The tracking-margin study (part 3)."""
    from jaxavoid.dynamics import load_vehicle
    from jaxavoid.errors import JaxavoidError
    from jaxavoid.world.scenario import SCENARIO_DIR, load_scenario

    vehicles = {n: load_vehicle(SCENARIO_DIR / "vehicles" / f"{n}.toml") for n in MARGIN_VEHICLES}
    grid = [(c, v, a, n) for n in MARGIN_VEHICLES for c in MARGIN_CASES for v in SPEEDS
            for a in ACCELERATIONS]
    jobs = [(scaled(load_scenario(c), v, a), dataclasses.replace(options, vehicle=vehicles[n]))
            for c, v, a, n in grid]
    base = run(jobs)
    buffered = [(sc, dataclasses.replace(options, safety_buffer=options.safety_buffer + (
        0.0 if isinstance(r, JaxavoidError) else r.dynamics["tracking_error"]["p95"])))
        for (sc, _), r in zip(jobs, base, strict=True)]
    again = run(buffered)
    rows = []
    for (case, v, a, n), r0, r1, (_, o1) in zip(grid, base, again, buffered, strict=True):
        row = dict(case=case, v_max=v, a_max=a, vehicle=n, buffer=o1.safety_buffer)
        for tag, r in (("base", r0), ("buffered", r1)):
            if isinstance(r, JaxavoidError):
                row[tag] = dict(error=str(r))
                continue
            c = case_row(case, r)
            o = c["obstacles"][0]
            row[tag] = dict(status=c["status"], p95=c["p95"], max=c["max"],
                            cross_p95=c["cross_p95"],
                            planned=o["planned"], achieved=o["achieved"], lost=o["lost"],
                            d_safety=o["d_safety"], restored=o["achieved"] >= o["d_safety"],
                            contacts=len(c["contacts"]), tilt_deg=c["tilt_deg"])
        rows.append(row)
    return rows


def margin_figure(rows: list[dict], file: Path) -> None:
    """Clearance lost to tracking against v_max, one line per a_max, base and buffered."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(MARGIN_VEHICLES), len(MARGIN_CASES), sharex=True, sharey=True,
                        squeeze=False)
    for row_axes, vehicle in zip(axes, MARGIN_VEHICLES, strict=True):
        for ax, case in zip(row_axes, MARGIN_CASES, strict=True):
            for a, colour in zip(ACCELERATIONS, ("#1f77b4", "#d62728", "#2ca02c"), strict=True):
                for tag, style in (("base", "-"), ("buffered", "--")):
                    pts = [(r["v_max"], r[tag]["achieved"] - r[tag]["d_safety"]) for r in rows
                           if r["case"] == case and r["a_max"] == a and r["vehicle"] == vehicle
                           and "achieved" in r[tag]]
                    if pts:
                        x, y = zip(*pts, strict=True)
                        ax.plot(x, y, style, marker="o", color=colour,
                                label=f"a_max {a:g} m/s$^2$, {tag}")
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set_title(f"{case}, {vehicle}", fontsize=9)
            ax.set_xlabel("v_max (m/s)")
            ax.set_ylabel("achieved closest approach - d_safety (m)", fontsize=8)
    axes[0, -1].legend(fontsize=7)
    fig.savefig(file, dpi=110)


def markdown(meta: dict, rows: list[dict], causes: list[str], sim: dict,
             margin: list[dict] | None) -> str:
    """The report."""
    lines = ["# Plans flown by a MuJoCo quadrotor (`bench/dynamics.py`)", "", header(meta), "",
             f"Vehicle `{meta['vehicle']}`, {meta['physics_hz']:g} Hz physics, "
             f"{meta['control_hz']:g} Hz control, nstep {meta['nstep']}, {meta['workers']} "
             "worker processes. Tracking error: distance between the simulated UAV and its plan "
             "at every control step. Clearances: closest true centre distance to the obstacle; "
             "planned is the plans flown kinematically.", "",
             "## 1. Cases", "",
             "| case | status | contacts | p50 m | p95 m | max m | obstacle: planned / achieved "
             "/ d_safety m | ok | closest prism planned / achieved m | tilt deg | thrust | RTF |",
             "|---|---|---:|---:|---:|---:|---|---|---|---:|---:|---:|"]
    for r in rows:
        obs = "; ".join(f"{o['obstacle']}: {o['planned']:.3f} / {o['achieved']:.3f} / "
                        f"{o['d_safety']:.2f}" for o in r["obstacles"])
        ok = all(o["ok"] for o in r["obstacles"])
        pr = r["prism"]
        prism = "-" if pr is None else f"{pr['planned']:.3f} / {pr['achieved']:.3f}"
        lines.append(f"| {r['case']} | {r['status']} | {len(r['contacts'])} | {r['p50']:.3f} | "
                     f"{r['p95']:.3f} | {r['max']:.3f} | {obs} | {ok} | {prism} | "
                     f"{r['tilt_deg']:.1f} | {r['thrust_ratio']:.2f} | {r['rtf']:.1f} |")
    worst = {k: max(r[k] for r in rows) for k in ("p95", "max")}
    contacts = sum(len(r["contacts"]) for r in rows)
    rtf = min(r["rtf"] for r in rows)
    ok = all(o["ok"] for r in rows for o in r["obstacles"])
    lines += ["", "Targets (issue 15): "
              f"0 contacts: **{contacts}, {'met' if contacts == 0 else 'NOT met'}**; "
              f"p95 <= {TARGET_P95} m: **{worst['p95']:.3f}, "
              f"{'met' if worst['p95'] <= TARGET_P95 else 'NOT met'}**; "
              f"max <= {TARGET_MAX} m: **{worst['max']:.3f}, "
              f"{'met' if worst['max'] <= TARGET_MAX else 'NOT met'}**; "
              f"achieved clearance >= d_safety - max tracking error: **{'met' if ok else 'NOT met'}"
              f"**; real-time factor >= {TARGET_RTF:g} (slowest mission, flown alone, solves "
              f"and sensing included): **{rtf:.1f}, {'met' if rtf >= TARGET_RTF else 'NOT met'}"
              "**.", "",
              f"Achieved clearance more than {LOST_LIMIT} m below the planned one: "
              + ("none." if not causes else ""), *[f"- {c}" for c in causes], "",
              "## 2. Real-time factor", "",
              "The RTF column above: mission time over wall time, each case flown alone in "
              "one process after a warm-up flight (part 2 of the docstring). The simulation "
              "alone:", "",
              f"A 4 s hover and a 12 m leg ({sim['simulated_s']:.1f} s simulated, "
              f"{sim['steps']} control steps) took {sim['wall_s']:.2f} s: **{sim['rtf']:.1f} x "
              "real time**.", ""]
    if margin:
        lines += margin_markdown(margin)
    return "\n".join(lines) + "\n"


def margin_markdown(rows: list[dict]) -> list[str]:
    """Part 3's table."""
    lines = ["## 3. Tracking margin", "",
             "Closest approach to the obstacle: planned / achieved (m), and whether the "
             "achieved one keeps d_safety (1.0 m). `lost`: planned minus achieved. `cross p95`: "
             "the tracking error across the plan's direction of motion. `buffered`: the same "
             "mission with the safety buffer raised by the p95 tracking error of the base run "
             "(`dynamics_margin.png`).",
             "", "| vehicle | case | v_max | a_max | status | p95 | cross p95 | lost | base "
             "planned / achieved | keeps | buffer | buffered planned / achieved | keeps |",
             "|---|---|---:|---:|---|---:|---:|---:|---|---|---:|---|---|"]
    for r in rows:
        b, q = r["base"], r["buffered"]
        head = f"| {r['vehicle']} | {r['case']} | {r['v_max']:g} | {r['a_max']:g} | "
        if "error" in b or "error" in q:
            lines.append(head + f"refused: {b.get('error') or q.get('error')} "
                         "| | | | | | | | |")
            continue
        lines.append(head + f"{b['status']} | {b['p95']:.3f} | {b['cross_p95']:.3f} | "
                     f"{b['lost']:.3f} | {b['planned']:.3f} / {b['achieved']:.3f} | "
                     f"{b['restored']} | {r['buffer']:.3f} | {q['planned']:.3f} / "
                     f"{q['achieved']:.3f} | {q['restored']} |")
    done = [r for r in rows if "lost" in r["base"] and "lost" in r["buffered"]]
    for vehicle in MARGIN_VEHICLES:
        mine = [r for r in done if r["vehicle"] == vehicle]
        if mine:
            worst = max(mine, key=lambda r: r["base"]["lost"])
            lines += ["", f"{vehicle}: largest clearance lost {worst['base']['lost']:.3f} m "
                      f"({worst['case']}, v_max {worst['v_max']:g}, a_max {worst['a_max']:g}; "
                      f"p95 {worst['base']['p95']:.3f} m, across the path "
                      f"{worst['base']['cross_p95']:.3f} m); d_safety kept without the buffer in "
                      f"{sum(r['base']['restored'] for r in mine)} of {len(mine)} missions, "
                      f"with it in {sum(r['buffered']['restored'] for r in mine)} of "
                      f"{len(mine)}."]
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="cases only")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--nstep", type=int, default=40)
    args = parser.parse_args(argv)
    meta = describe("dynamics.py", argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxavoid.dynamics import load_vehicle
    from jaxavoid.mission import MissionOptions, run_missions
    from jaxavoid.world.scenario import load_scenario

    vehicle = load_vehicle()
    meta.update(vehicle=vehicle.name, physics_hz=vehicle.physics_hz,
                control_hz=vehicle.control_hz, nstep=args.nstep, workers=args.workers)
    options = MissionOptions(nstep=args.nstep, dynamics="mujoco")
    t0 = time.perf_counter()

    def run(jobs):
        return run_missions(jobs, workers=args.workers, warm=True, errors="return")

    jobs = [(load_scenario(c), options) for c in CASES]
    rows = [case_row(c, r) for c, r in zip(CASES, run(jobs), strict=True)]
    alone = run_missions(jobs, workers=1, warm=True)
    for row, r in zip(rows, alone, strict=True):
        row.update(rtf=(r.path.end - r.path.start) / r.wall_time, wall_s=r.wall_time)
    causes = lost_causes(rows)
    sim = simulation_rtf()
    margin = None if args.quick else margin_study(run, options)
    meta["wall_s"] = time.perf_counter() - t0
    text = markdown(meta, rows, causes, sim, margin)
    print(text)
    if args.quick:
        return
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "dynamics.md").write_text(text)
    (RESULTS / "dynamics.json").write_text(json.dumps(
        dict(meta=meta, cases=rows, lost=causes, simulation=sim, margin=margin), indent=1,
        default=float, allow_nan=False))
    margin_figure(margin, RESULTS / "dynamics_margin.png")
    print(f"wrote {RESULTS / 'dynamics.md'} in {meta['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
