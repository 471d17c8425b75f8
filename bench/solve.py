"""Single-solve speed and quality: jaxavoid against CasADi + IPOPT, measured in the same run.

For each paper scenario, nstep and (a, b): median wall time of one solve after compilation
(jaxavoid: ``solve`` with ``block_until_ready``; IPOPT: the solver call only, graph built once),
both objectives, iterations, status and compile time. Both solve the same NLP from the same
start (the scheduled straight line): ``--nlp segments`` is jaxavoid's default (prism and obstacle
constraints on every segment between points), ``--nlp paper`` the paper's point constraints.

Threads: XLA's CPU client is pinned to one intra-op thread and OpenBLAS/OpenMP to one thread
(set below before jax is imported), so neither competes with the other; IPOPT runs MUMPS on one
thread.

    python bench/solve.py                 # nstep 25, 50, 100; writes bench/results/solve.{md,json}
    python bench/solve.py --nstep 50 --repeats 5
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jaxavoid import Config, paper_scenarios  # noqa: E402
from jaxavoid.solver.interior import solve  # noqa: E402
from jaxavoid.solver.solution import SolverOptions, Status  # noqa: E402

WEIGHTS = [(1.0, 0.0), (1.0, 1.0), (1.0, 10.0)]
RESULTS = Path(__file__).resolve().parent / "results"


def _time_jaxavoid(problem, config, options, repeats):
    t0 = time.perf_counter()
    sol = solve(problem, config, options)
    sol.status.block_until_ready()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sol = solve(problem, config, options)
        sol.status.block_until_ready()
        times.append(time.perf_counter() - t0)
    return sol, statistics.median(times), first


def _time_ipopt(reference, problem, config, repeats, max_iter):
    sols = [reference.solve_ipopt(problem, config, max_iter=max_iter) for _ in range(repeats)]
    return sols[-1], statistics.median(s.solve_time_s for s in sols)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nstep", type=int, nargs="+", default=[25, 50, 100])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--nlp", choices=["segments", "paper"], default="segments")
    parser.add_argument("--ipopt-max-iter", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    from jaxavoid.solver import reference

    between = args.nlp == "segments"
    rows = []
    options = SolverOptions()
    for nstep in args.nstep:
        for scenario in paper_scenarios():
            config = Config(nstep=nstep, horizontal_only=scenario.horizontal_only,
                            between_nodes=between)
            for a, b in WEIGHTS:
                problem = scenario.problem(a=a, b=b)
                sol, ms, first = _time_jaxavoid(problem, config, options, args.repeats)
                ref, ref_s = _time_ipopt(
                    reference, problem, config, max(1, args.repeats // 2), args.ipopt_max_iter
                )
                ours_obj, ref_obj = float(sol.objective), float(ref.objective)
                row = dict(
                    scenario=scenario.name, nstep=nstep, a=a, b=b, nlp=args.nlp,
                    jaxavoid_ms=ms * 1e3, ipopt_ms=ref_s * 1e3, speedup=ref_s / ms,
                    jaxavoid_objective=ours_obj, ipopt_objective=ref_obj,
                    objective_gap=(ours_obj - ref_obj) / max(abs(ref_obj), 1e-12),
                    jaxavoid_iterations=int(sol.iterations), ipopt_iterations=int(ref.iterations),
                    status=Status(int(sol.status)).name, ipopt_status=str(ref.status),
                    verified=bool(sol.report.passed), compile_s=first,
                )
                rows.append(row)
                print(f"{row['scenario']:20s} n={nstep:3d} b={b:4.1f} ours {row['jaxavoid_ms']:8.2f} ms "
                      f"({row['jaxavoid_iterations']:3d} it, {row['status']}) ipopt {row['ipopt_ms']:8.2f} ms "
                      f"({row['ipopt_iterations']:3d} it) x{row['speedup']:6.1f}  J {ours_obj:.6g} vs "
                      f"{ref_obj:.6g} ({100 * row['objective_gap']:+.3f} %)", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "solve.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "# Single-solve benchmark: jaxavoid vs CasADi + IPOPT",
        "",
        f"`python bench/solve.py --nlp {args.nlp}` on {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, jax {jax.__version__}; one XLA thread, MUMPS one thread. "
        "Median of repeated solves after compilation, same NLP and start for both.",
        "",
        "| scenario | nstep | b | jaxavoid ms | IPOPT ms | speedup | J jaxavoid | J IPOPT | gap % "
        "| it ours | it IPOPT | status | compile s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scenario']} | {r['nstep']} | {r['b']:g} | {r['jaxavoid_ms']:.2f} | "
            f"{r['ipopt_ms']:.2f} | {r['speedup']:.1f} | {r['jaxavoid_objective']:.6g} | "
            f"{r['ipopt_objective']:.6g} | {100 * r['objective_gap']:+.3f} | "
            f"{r['jaxavoid_iterations']} | {r['ipopt_iterations']} | {r['status']} | "
            f"{r['compile_s']:.1f} |"
        )
    lines.append("")
    for nstep in args.nstep:
        sub = [r for r in rows if r["nstep"] == nstep]
        med = statistics.median(r["jaxavoid_ms"] for r in sub)
        med_ref = statistics.median(r["ipopt_ms"] for r in sub)
        ok = sum(r["objective_gap"] <= 1e-3 for r in sub)
        lines.append(
            f"- nstep {nstep}: median jaxavoid {med:.2f} ms, IPOPT {med_ref:.2f} ms, ratio "
            f"{med_ref / med:.1f}; objective no worse than IPOPT's by 0.1 % in {ok}/{len(sub)}; "
            f"converged {sum(r['status'] == 'CONVERGED' for r in sub)}/{len(sub)}"
        )
    (args.out / "solve.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[-len(args.nstep):]))


if __name__ == "__main__":
    main()
