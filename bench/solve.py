"""Single-solve speed and quality: jaxavoid against CasADi + IPOPT, measured in the same run.

For each paper scenario, nstep (25, 50, 100) and weight pair (a = 1, b in {0, 1, 10}):

* jaxavoid: median wall time of ``jaxavoid.solve`` (the public call: input checks, jitted solve,
  ``block_until_ready``) after compilation, iterations, status, objective;
* IPOPT on the same NLP (constraints on every segment between the points, jaxavoid's default)
  and IPOPT on the paper's NLP (point constraints only, ``between_nodes=False``: what a user of
  the paper runs today), both from the scheduled straight line, solver call only (the CasADi
  graph is built once per shape and not timed);
* the compile time of a first solve in a fresh process (a subprocess per nstep, persistent
  compilation cache off), and a per-stage profile of one iteration (batch 1).

Threads: XLA's CPU client runs without Eigen's thread pool (XLA still splits large loops over
a thread per core; a single solve's arrays are small) and OpenBLAS/OpenMP with one thread (set
below before jax is imported); IPOPT runs MUMPS on one thread.

    python bench/solve.py                   # nstep 25, 50, 100; bench/results/solve.{md,json}
    python bench/solve.py --quick           # nstep 25 and 50, fewer repeats
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

WEIGHTS = [(1.0, 0.0), (1.0, 1.0), (1.0, 10.0)]
RESULTS = Path(__file__).resolve().parent / "results"
TARGET_MS = 5.0
TARGET_RATIO = 20.0
TARGET_SCALING = 2.5

_COMPILE_PROBE = """
import os, time
os.environ["XLA_FLAGS"] = {flags!r}
import jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)
import jaxavoid as ja
sc = ja.load_scenario("hall_perpendicular")
problem, config = sc.problem(a=1.0, b=1.0), sc.config({nstep})
t0 = time.perf_counter()
sol = ja.solve(problem, config)
sol.status.block_until_ready()
print("FIRST", time.perf_counter() - t0)
"""


def _time_jaxavoid(solve, problem, config, repeats):
    sol = solve(problem, config)
    sol.status.block_until_ready()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sol = solve(problem, config)
        sol.status.block_until_ready()
        times.append(time.perf_counter() - t0)
    return sol, statistics.median(times)


def _time_ipopt(reference, problem, config, repeats, max_iter):
    sols = [reference.solve_ipopt(problem, config, max_iter=max_iter) for _ in range(repeats)]
    return sols[-1], statistics.median(s.solve_time_s for s in sols)


def first_solve_seconds(nstep: int) -> float:
    """Wall time of the first ``solve`` in a fresh process (compilation included, no cache)."""
    code = _COMPILE_PROBE.format(flags=os.environ.get("XLA_FLAGS", ""), nstep=nstep)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("FIRST")]
    if out.returncode != 0 or not lines:
        raise RuntimeError(f"compile probe failed:\n{out.stderr[-3000:]}")
    return float(lines[-1].split()[1])


def run(nsteps, repeats, ipopt_repeats, ipopt_max_iter):
    import jaxavoid as ja
    from jaxavoid.solver import reference

    rows = []
    for nstep in nsteps:
        for scenario in ja.paper_scenarios():
            config = scenario.config(nstep)
            paper = ja.Config(nstep=nstep, horizontal_only=scenario.horizontal_only,
                              between_nodes=False)
            for a, b in WEIGHTS:
                problem = scenario.problem(a=a, b=b)
                sol, ours = _time_jaxavoid(ja.solve, problem, config, repeats)
                same, t_same = _time_ipopt(reference, problem, config, ipopt_repeats,
                                           ipopt_max_iter)
                pap, t_paper = _time_ipopt(reference, problem, paper, ipopt_repeats,
                                           ipopt_max_iter)
                obj, ref_obj = float(sol.objective), float(same.objective)
                row = dict(
                    scenario=scenario.name, nstep=nstep, a=a, b=b, jaxavoid_ms=1e3 * ours,
                    ipopt_ms=1e3 * t_same, ipopt_paper_ms=1e3 * t_paper,
                    speedup=t_same / ours, speedup_paper=t_paper / ours,
                    jaxavoid_objective=obj, ipopt_objective=ref_obj,
                    ipopt_paper_objective=float(pap.objective),
                    objective_gap=(obj - ref_obj) / max(abs(ref_obj), 1e-12),
                    jaxavoid_iterations=int(sol.iterations),
                    ipopt_iterations=int(same.iterations),
                    ipopt_paper_iterations=int(pap.iterations),
                    status=ja.Status(int(sol.status)).name, ipopt_status=str(same.status),
                    ipopt_paper_status=str(pap.status), verified=bool(sol.report.passed))
                rows.append(row)
                print(f"{row['scenario']:19s} n={nstep:3d} b={b:4.1f} ours {row['jaxavoid_ms']:7.2f} ms "
                      f"({row['jaxavoid_iterations']:3d} it {row['status']}) IPOPT same "
                      f"{row['ipopt_ms']:8.1f} ms paper {row['ipopt_paper_ms']:8.1f} ms  J gap "
                      f"{100 * row['objective_gap']:+.4f} %", flush=True)
    return rows


def summary(rows, nsteps, compile_s):
    by = {n: [r for r in rows if r["nstep"] == n] for n in nsteps}
    med = {n: statistics.median(r["jaxavoid_ms"] for r in sub) for n, sub in by.items()}
    out = {}
    for n, sub in by.items():
        out[n] = dict(
            median_ms=med[n],
            median_ipopt_ms=statistics.median(r["ipopt_ms"] for r in sub),
            median_ipopt_paper_ms=statistics.median(r["ipopt_paper_ms"] for r in sub),
            converged=sum(r["status"] == "CONVERGED" for r in sub), cases=len(sub),
            within_0_1_percent=sum(abs(r["objective_gap"]) <= 1e-3 for r in sub),
            median_iterations=statistics.median(r["jaxavoid_iterations"] for r in sub),
            first_solve_s=compile_s.get(n))
        out[n]["ratio_paper"] = out[n]["median_ipopt_paper_ms"] / med[n]
        out[n]["ratio_same"] = out[n]["median_ipopt_ms"] / med[n]
    if 50 in med and 100 in med:
        out["scaling_100_over_50"] = med[100] / med[50]
    return out


def markdown(rows, summ, profile_lines, meta) -> str:
    lines = ["# Single-solve benchmark: jaxavoid against CasADi + IPOPT", "",
             f"`{meta['command']}` on {meta['machine']}, {meta['cpus']} CPUs, jax "
             f"{meta['jax']}, load average at start {meta['load_start']}, at end "
             f"{meta['load_end']}. Threads: {meta['threads']}. Median of repeated solves "
             "after compilation; both solvers start from the scheduled straight line.", "",
             "## Summary", "",
             "| nstep | jaxavoid median ms | IPOPT same NLP ms | IPOPT paper NLP ms | ratio "
             "(paper NLP) | ratio (same NLP) | converged | objective within 0.1 % | median "
             "iterations | first solve s |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for n, s in summ.items():
        if not isinstance(n, int):
            continue
        first = "-" if s["first_solve_s"] is None else f"{s['first_solve_s']:.1f}"
        lines.append(f"| {n} | {s['median_ms']:.2f} | {s['median_ipopt_ms']:.1f} | "
                     f"{s['median_ipopt_paper_ms']:.1f} | {s['ratio_paper']:.1f} | "
                     f"{s['ratio_same']:.1f} | {s['converged']}/{s['cases']} | "
                     f"{s['within_0_1_percent']}/{s['cases']} | {s['median_iterations']:.0f} | "
                     f"{first} |")
    lines.append("")
    if 50 in summ:
        s = summ[50]
        lines += [f"Targets (issue 10): nstep 50 median <= {TARGET_MS} ms: "
                  f"**{s['median_ms']:.2f} ms, {'met' if s['median_ms'] <= TARGET_MS else 'NOT met'}**; "
                  f">= {TARGET_RATIO:.0f} x IPOPT on the paper NLP: **{s['ratio_paper']:.1f} x, "
                  f"{'met' if s['ratio_paper'] >= TARGET_RATIO else 'NOT met'}**."]
    if "scaling_100_over_50" in summ:
        sc = summ["scaling_100_over_50"]
        lines.append(f"nstep 100 over nstep 50: **{sc:.2f} x** (target <= {TARGET_SCALING}: "
                     f"{'met' if sc <= TARGET_SCALING else 'NOT met'}).")
    first = {n: s["first_solve_s"] for n, s in summ.items() if isinstance(n, int)}
    if any(v is not None for v in first.values()):
        lines.append("First solve in a fresh process (compilation, no cache): " + ", ".join(
            f"nstep {n}: {v:.1f} s" for n, v in first.items() if v is not None) +
            " (target <= 5 s).")
    lines += ["", "## Per-stage profile of one iteration (nstep 50, random rooms with 3-15 boxes)",
              ""] + profile_lines + ["", "## All cases", "",
              "| scenario | nstep | b | jaxavoid ms | IPOPT ms | IPOPT paper ms | it | it IPOPT | "
              "J jaxavoid | J IPOPT | gap % | status |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['nstep']} | {r['b']:g} | {r['jaxavoid_ms']:.2f} | "
            f"{r['ipopt_ms']:.1f} | {r['ipopt_paper_ms']:.1f} | {r['jaxavoid_iterations']} | "
            f"{r['ipopt_iterations']} | {r['jaxavoid_objective']:.6g} | "
            f"{r['ipopt_objective']:.6g} | {100 * r['objective_gap']:+.4f} | {r['status']} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nstep", type=int, nargs="+", default=None)
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--ipopt-max-iter", type=int, default=1000)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--no-compile-probe", action="store_true")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from machine import load_average

    nsteps = args.nstep or ([25, 50] if args.quick else [25, 50, 100])
    repeats = args.repeats or (5 if args.quick else 9)
    meta = dict(command="python bench/solve.py " + " ".join(argv if argv is not None
                                                             else sys.argv[1:]),
                machine=platform.platform(), cpus=os.cpu_count(), jax=jax.__version__,
                load_start=load_average(), threads=f"XLA_FLAGS={os.environ.get('XLA_FLAGS')!r}, "
                f"OPENBLAS/OMP/MKL_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    compile_s = {} if args.no_compile_probe else {n: first_solve_seconds(n) for n in nsteps}
    rows = run(nsteps, repeats, 1 if args.quick else 3, args.ipopt_max_iter)
    import jaxavoid as ja
    from jaxavoid import batch

    from stages import markdown as profile_markdown, stage_profile

    problems, _, _ = batch.random_problems(1, seed=3, nstep=50, min_boxes=3, max_boxes=15)
    prof = stage_profile(problems, ja.Config(nstep=50), ja.SolverOptions(), [1])
    summ = summary(rows, nsteps, compile_s)
    meta["load_end"] = load_average()
    args.out.mkdir(parents=True, exist_ok=True)
    report = dict(meta=meta, rows=rows, summary={str(k): v for k, v in summ.items()},
                  profile=prof)
    (args.out / "solve.json").write_text(json.dumps(report, indent=1))
    text = markdown(rows, summ, profile_markdown(prof), meta)
    (args.out / "solve.md").write_text(text)
    print(text.split("## Per-stage")[0])


if __name__ == "__main__":
    main()
