"""Cost of a derivative of a solve against the solve itself (issue 17: a gradient costs at most
two solves), on the six paper cases.

For each case (a = 1, b = 1): the median wall time of ``jaxavoid.solve`` and of the compiled
``jax.value_and_grad`` of ``tf`` with respect to the whole problem (one solve plus the implicit
reverse pass), their ratio, and the compile time of each program (persistent cache off).

Threads: XLA's CPU client without Eigen's thread pool (XLA still splits large loops over a
thread per core), OpenBLAS/OpenMP on one thread (set below, before jax is imported).

    python bench/derivatives.py              # nstep 50; bench/results/derivatives.{md,json}
    python bench/derivatives.py --nstep 25 --repeats 5
"""

from __future__ import annotations

import machine

machine.pin_threads()

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)

RESULTS = Path(__file__).resolve().parent / "results"
TARGET_RATIO = 2.0


def _median_s(fn, arg, repeats):
    jax.block_until_ready(fn(arg))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _compile_s(fn, arg):
    t0 = time.perf_counter()
    fn.lower(arg).compile()
    return time.perf_counter() - t0


def run(nstep, repeats):
    import jaxavoid as ja

    rows = []
    for scenario in ja.paper_scenarios():
        problem, config = scenario.problem(a=1.0, b=1.0), scenario.config(nstep)
        solve = jax.jit(lambda p, config=config: ja.solve(p, config))
        grad = jax.jit(jax.value_and_grad(
            lambda p, config=config: ja.solve(p, config).tf, allow_int=True))
        row = dict(scenario=scenario.name, nstep=nstep,
                   solve_compile_s=_compile_s(solve, problem),
                   grad_compile_s=_compile_s(grad, problem))
        row["solve_ms"] = 1e3 * _median_s(solve, problem, repeats)
        row["grad_ms"] = 1e3 * _median_s(grad, problem, repeats)
        row["ratio"] = row["grad_ms"] / row["solve_ms"]
        sol = solve(problem)
        row["status"] = ja.Status(int(sol.status)).name
        row["iterations"] = int(sol.iterations)
        rows.append(row)
        print(f"{row['scenario']:19s} solve {row['solve_ms']:7.2f} ms  value_and_grad "
              f"{row['grad_ms']:7.2f} ms  ratio {row['ratio']:.2f}  compile "
              f"{row['solve_compile_s']:.1f} / {row['grad_compile_s']:.1f} s", flush=True)
    return rows


def markdown(rows, meta) -> str:
    med = statistics.median(r["ratio"] for r in rows)
    worst = max(r["ratio"] for r in rows)
    verdict = "met" if worst <= TARGET_RATIO else "NOT met"
    lines = ["# Cost of a derivative of a solve (`bench/derivatives.py`)", "",
             f"{machine.header(meta)} Median of {meta['repeats']} calls "
             "after compilation; compile times with the persistent cache off.", "",
             "| scenario | nstep | status | iterations | solve ms | value_and_grad(tf) ms | "
             "ratio | solve compile s | grad compile s |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['nstep']} | {r['status']} | {r['iterations']} | "
                     f"{r['solve_ms']:.2f} | {r['grad_ms']:.2f} | {r['ratio']:.2f} | "
                     f"{r['solve_compile_s']:.1f} | {r['grad_compile_s']:.1f} |")
    lines += ["", f"Target (issue 17): a gradient costs at most {TARGET_RATIO:g} solves: "
              f"median ratio {med:.2f}, worst {worst:.2f}, **{verdict}**.", ""]
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nstep", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    meta = dict(machine.describe("derivatives.py", argv), repeats=args.repeats)
    rows = run(args.nstep, args.repeats)
    text = markdown(rows, meta)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "derivatives.json").write_text(json.dumps(dict(meta=meta, rows=rows), indent=1))
    (args.out / "derivatives.md").write_text(text)


if __name__ == "__main__":
    main()
