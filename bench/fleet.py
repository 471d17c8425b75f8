"""Fleet deconfliction: solve time for 8 UAVs, priority against Jacobi, and a study of 200
random crossing fleets.

1. **Eight UAVs** (:func:`jaxavoid.fleet.random_fleet`, ``--seeds`` fleets of ``--count``):
   :func:`jaxavoid.fleet.plan_fleet` with each scheme: the rounds, each round's batch size
   and wall time, the total, the mission time (last arrival), the added path length and the
   exact minimum clearance. Next to it, in the same run, the priority scheme with sequential
   IPOPT solves (:func:`jaxavoid.solver.reference.solve_ipopt`, each member against the
   plans above it; solver calls only). Compilation is measured apart (a first fleet of
   another seed).
2. **Study** (``--study`` fleets of 2..6 UAVs, seeded): how often each scheme reaches a
   deconflicted set, how often every member flies, the rounds and the time; every claim is
   checked again by dense sampling of the plans (5 ms), and a deconflicted claim that the
   sampling contradicts is counted as a false success (it must stay 0).

3. **Missions** (``--part missions``, written to ``fleet_missions.md``): every shipped fleet
   scenario (``scenarios/fleet/``) flown in closed loop with each scheme
   (:func:`jaxavoid.fleet.mission.run_fleet_mission`): separation violations and collisions
   (exact pairwise check, the people's true motion), completed UAVs, mission time, added path
   length, decisions, rounds and the solver time per round.

Threads: XLA's CPU client without Eigen's thread pool, OpenBLAS/OpenMP one thread
(``bench/machine.py``).
Not a test: timings depend on the machine.

    python bench/fleet.py                    # all three parts
    python bench/fleet.py --part plans --study 0 --seeds 1 --no-ipopt   # the 8-UAV timing only
    python bench/fleet.py --part missions    # the shipped fleet scenarios in closed loop
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import describe, pin_threads  # noqa: E402

pin_threads()

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jaxavoid import Config, verify  # noqa: E402
from jaxavoid.fleet import (  # noqa: E402
    SCHEMES,
    conflicts,
    member_problems,
    plan_fleet,
    plan_of,
    random_fleet,
    required_separation,
)
from jaxavoid.fleet.mission import FleetMissionOptions, run_fleet_mission  # noqa: E402
from jaxavoid.nlp import times  # noqa: E402
from jaxavoid.solver.reference import solve_ipopt  # noqa: E402
from jaxavoid.world.fleet_scenario import (  # noqa: E402
    fleet_scenario_names,
    load_fleet_scenario,
)
from jaxavoid.world.route import path_length  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def dense_gap(paths, required) -> float:
    """Smallest ``distance - required`` over all pairs, sampled every 5 ms (metres)."""
    t0 = min(p.times[0] for p in paths)
    t1 = max(p.times[-1] for p in paths)
    t = np.linspace(t0, t1, int((t1 - t0) / 0.005) + 2)
    pos = [np.stack([np.interp(t, p.times, p.nodes[:, a]) for a in range(3)], 1) for p in paths]
    return min(float(np.min(np.linalg.norm(pos[i] - pos[j], axis=1) - required[i, j]))
               for i in range(len(pos)) for j in range(i + 1, len(pos)))


def summary(plan, members) -> dict:
    """The numbers of one planned fleet."""
    straight = sum(float(np.linalg.norm(np.asarray(m.problem.leg.end)
                                        - np.asarray(m.problem.leg.start))) for m in members)
    return dict(status=plan.status, rounds=len(plan.rounds),
                batches=[r.batch_size for r in plan.rounds],
                retried=sum(len(r.retried) for r in plan.rounds),
                round_ms=[round(1e3 * r.solve_seconds, 1) for r in plan.rounds],
                solve_s=plan.solve_seconds,
                mission_s=max(p.times[-1] for p in plan.paths),
                added_m=sum(path_length(p.nodes) for p in plan.paths) - straight,
                min_clearance_m=plan.min_clearance())


def ipopt_priority(members, config) -> dict:
    """The priority scheme with one IPOPT solve after another (solver time only)."""
    required = required_separation(members, 0.2)
    plans = [m.hover() for m in members]
    count = len(members)
    above = np.tril(np.ones((count, count), bool), -1)
    seconds, ok = 0.0, 0
    for k in range(count):
        problem = member_problems(members, plans, above, required, config.nstep)[k]
        sol = solve_ipopt(problem, config)
        seconds += sol.solve_time_s
        report = verify(problem, sol.positions, sol.tf)
        if sol.success and bool(report.passed):
            ok += 1
            plans[k] = plan_of(members[k], sol.positions, np.asarray(times(sol.tf, config.nstep)))
    return dict(solve_s=seconds, flown=ok,
                conflicts=len(conflicts(plans, required, hold=True)))


def eight(args, config) -> dict:
    """Part 1: fleets of ``args.count`` UAVs, both schemes and the IPOPT priority loop."""
    t = time.perf_counter()
    for scheme in SCHEMES:
        plan_fleet(random_fleet(10_000, args.count), config, scheme=scheme)
    compile_s = time.perf_counter() - t
    rows = []
    for seed in range(args.seeds):
        members = random_fleet(seed, args.count)
        row = dict(seed=seed)
        for scheme in SCHEMES:
            row[scheme] = summary(plan_fleet(members, config, scheme=scheme), members)
        if args.ipopt:
            row["ipopt_priority"] = ipopt_priority(members, config)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return dict(compile_s=compile_s, fleets=rows)


def study(args, config) -> dict:
    """Part 2: ``args.study`` seeded fleets of 2..6 UAVs."""
    rng = np.random.default_rng(2026)
    out = {s: dict(deconflicted=0, success=0, false_success=0, rounds=[], solve_s=[])
           for s in SCHEMES}
    for seed in range(args.study):
        members = random_fleet(seed, int(rng.integers(2, 7)))
        for scheme in SCHEMES:
            plan = plan_fleet(members, config, scheme=scheme, capacity=8)
            rec = out[scheme]
            rec["deconflicted"] += plan.deconflicted
            rec["success"] += plan.success
            rec["false_success"] += plan.deconflicted and dense_gap(plan.paths,
                                                                    plan.required) < -1e-6
            rec["rounds"].append(len(plan.rounds))
            rec["solve_s"].append(plan.solve_seconds)
    return out


def missions(args) -> list[dict]:
    """Part 3: every shipped fleet scenario in closed loop with each scheme."""
    rows = []
    for name in fleet_scenario_names():
        scenario = load_fleet_scenario(name)
        t = time.perf_counter()  # compiles this scenario's program: timed apart
        run_fleet_mission(scenario, FleetMissionOptions(scheme=SCHEMES[0], nstep=args.nstep))
        warm = time.perf_counter() - t
        for scheme in SCHEMES:
            result = run_fleet_mission(scenario, FleetMissionOptions(scheme=scheme,
                                                                     nstep=args.nstep))
            rep = result.report()
            rep["completed"] = sum(u["outcome"] == "completed" for u in rep["uavs"])
            rep["count"] = len(rep["uavs"])
            rep["warmup_s"] = warm
            rows.append(rep)
            print(json.dumps({k: v for k, v in rep.items() if k != "uavs"}), flush=True)
    return rows


def missions_markdown(meta, rows, args) -> str:
    lines = ["# Fleet missions in closed loop", "",
             f"`{meta['command']}` on {meta['machine']}, {meta['cpus']} CPUs, jax "
             f"{meta['jax']}. Threads: {meta['threads']}. nstep {args.nstep}. Each scenario is "
             "flown once first to compile its program (warm-up, timed apart).", "",
             "| scenario | scheme | safe | separation violations | collisions | completed | "
             "closest pair beyond separation m | people beyond safety m | mission s | added m "
             "| decisions | rounds | solver s per round mean (max) | solver s | warm-up s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        people = r["min_people_clearance_m"]
        lines.append(
            f"| {r['scenario']} | {r['scheme']} | {r['safe']} | {r['separation_violations']} | "
            f"{r['collisions']} | {r['completed']}/{r['count']} | "
            f"{r['min_separation_margin_m']:.3f} | "
            f"{'-' if not np.isfinite(people) else f'{people:.3f}'} | {r['mission_s']:.1f} | "
            f"{r['added_m']:.2f} | {r['decisions']} | {r['rounds']} | "
            f"{r['round_s_mean']:.3f} ({r['round_s_max']:.2f}) | {r['solve_s']:.2f} | "
            f"{r['warmup_s']:.1f} |")
    return "\n".join(lines) + "\n"


def markdown(meta, part1, part2, args) -> str:
    lines = ["# Fleet deconfliction", "",
             f"`{meta['command']}` on {meta['machine']}, {meta['cpus']} CPUs, jax "
             f"{meta['jax']}. Threads: {meta['threads']}. nstep {args.nstep}.", ""]
    if part1:
        lines += [f"## {args.count} UAVs (random crossing fleets)", "",
                  f"Compilation (first fleet, both schemes): {part1['compile_s']:.1f} s.", "",
                  "| seed | scheme | status | rounds | batch per round | ms per round | "
                  "restarted | solve s | mission s | added m | min clearance m |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for row in part1["fleets"]:
            for scheme in SCHEMES:
                r = row[scheme]
                lines.append(f"| {row['seed']} | {scheme} | {r['status']} | {r['rounds']} | "
                             f"{r['batches']} | {r['round_ms']} | {r['retried']} | "
                             f"{r['solve_s']:.2f} | "
                             f"{r['mission_s']:.1f} | {r['added_m']:.2f} | "
                             f"{r['min_clearance_m']:.3f} |")
            if "ipopt_priority" in row:
                r = row["ipopt_priority"]
                ratio = r["solve_s"] / max(row["priority"]["solve_s"], 1e-9)
                lines.append(f"| {row['seed']} | IPOPT priority loop | {r['flown']} flown, "
                             f"{r['conflicts']} conflicts | {args.count} | 1 each | | | "
                             f"{r['solve_s']:.2f} ({ratio:.1f}x ours) | | | |")
        lines.append("")
    if part2:
        lines += [f"## Study: {args.study} random fleets of 2-6 UAVs", "",
                  "| scheme | deconflicted | every UAV flies | false successes | rounds mean "
                  "(max) | solve s median (max) |", "|---|---|---|---|---|---|"]
        for scheme, r in part2.items():
            n = max(len(r["rounds"]), 1)
            lines.append(f"| {scheme} | {r['deconflicted']}/{n} | {r['success']}/{n} | "
                         f"{r['false_success']} | {statistics.mean(r['rounds']):.2f} "
                         f"({max(r['rounds'])}) | {statistics.median(r['solve_s']):.2f} "
                         f"({max(r['solve_s']):.2f}) |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=8)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--study", type=int, default=200)
    parser.add_argument("--nstep", type=int, default=30)
    parser.add_argument("--no-ipopt", dest="ipopt", action="store_false")
    parser.add_argument("--part", choices=("plans", "missions", "all"), default="all")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "fleet.md")
    args = parser.parse_args(argv)
    meta = describe("fleet.py", argv)
    config = Config(nstep=args.nstep)
    if args.part in ("plans", "all"):
        part1 = eight(args, config) if args.seeds else None
        part2 = study(args, config) if args.study else None
        _write(args.out, markdown(meta, part1, part2, args),
               dict(meta=meta, eight=part1, study=part2))
    if args.part in ("missions", "all"):
        rows = missions(args)
        _write(args.out.with_name(args.out.stem + "_missions.md"),
               missions_markdown(meta, rows, args), dict(meta=meta, missions=rows))


def _write(path: Path, text: str, data: dict) -> None:
    """The markdown table and its JSON beside it, each replaced in one step."""
    path.parent.mkdir(parents=True, exist_ok=True)
    for target, body in ((path, text), (path.with_suffix(".json"),
                                         json.dumps(data, default=str, indent=1))):
        tmp = target.with_suffix(target.suffix + ".tmp")
        tmp.write_text(body)
        tmp.replace(target)
    print(text)


if __name__ == "__main__":
    main()
