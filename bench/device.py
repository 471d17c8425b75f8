"""Batch throughput on an accelerator: one prepared command for a session lent a GPU (issue 10).

Issue 10's throughput targets (2,000 solves/s at nstep 50, a lane-iteration within 50 us at
batch >= 256, 5 times a loop of single solves) ask for many lanes at once, which the project's
2-core CPU does not have (``bench/results/batch.md``). A session that is lent a device gets 15
minutes of it, 10 at most per command, so this script does the whole measurement in one call:

1. what the process runs on (backend, devices, jax version);
2. a loop of single ``jaxavoid.solve`` calls on the first ``--loop-count`` members, on the same
   device (the baseline of ``x loop``);
3. for each dtype of ``--dtypes`` and each batch of ``--batch`` (default float64 and float32;
   1024, 4096 and 16384 members): the first call of ``solve_batch`` (compilation) and a warm
   call, with solves/s, the device time per lane-iteration, the converged fraction and the host
   time per call. The lane pool has ``--chunk`` lanes (4096; fewer for a smaller batch), which
   finished members leave to waiting ones, and it does not compact by default
   (``--compact-below 0``): on an accelerator an idle lane costs little, while every pool size
   is a program of its own to compile;
4. sequential IPOPT on the host's CPU where casadi is installed (the device image has none;
   ratios come from one run only, so without it none is printed).

Rows that would not end within ``--budget-s`` (predicted from the rows before) are skipped and
listed. ``device.md`` and ``device.json`` are rewritten in ``--out`` after every row (a
temporary file renamed), so a command stopped at its limit still returns the rows so far.
Problems: :func:`jaxavoid.batch.random_problems` as in ``bench/batch.py`` (seed 0, 3-15 boxes,
30 % of the legs through a box, one crossing obstacle, 3D flight).

On the device machine, whose python has jax with CUDA (the repository travels; nothing to
install)::

    PYTHONPATH=. PYTHONUNBUFFERED=1 python bench/device.py --out $OUT

Here, the script's own check on the CPU::

    python bench/device.py --batch 8 16 --loop-count 4 --dtypes float64 --out /tmp/device
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine  # noqa: E402

machine.pin_threads()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from batch import (  # noqa: E402
    TARGET_IPOPT,
    TARGET_LANE_US,
    TARGET_LOOP,
    TARGET_RATE,
    ipopt_rate,
    loop_rate,
    random_rooms,
    throughput,
)


def describe(argv: list[str] | None) -> dict:
    """:func:`machine.describe` and the backend and devices the process runs on."""
    return dict(machine.describe("device.py", argv), backend=jax.default_backend(),
                devices=[str(d) for d in jax.devices()], device_kind=jax.devices()[0].device_kind)


def has_casadi() -> bool:
    """Whether the reference solver's package is installed."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def predicted_s(done: list[dict], batch: int, dtype: str) -> float:
    """Seconds a row of ``batch`` members is expected to take: the last row of the same dtype
    scaled by the batch (its compile time once, its warm call per member), or the last row of
    any dtype; 0 before the first."""
    same = [r for r in done if r["dtype"] == dtype] or done
    if not same:
        return 0.0
    last = same[-1]
    return last["compile_s"] + 2.0 * last["wall_s"] * batch / last["batch"]


def markdown(report: dict) -> str:
    """The report's markdown."""
    m = report["meta"]
    lines = ["# Batch throughput on an accelerator (`bench/device.py`)", "",
             f"`{m['command']}`: backend {m['backend']}, {m['device_kind']} "
             f"({', '.join(m['devices'])}), jax {m['jax']}, host {m['machine']} with {m['cpus']} "
             f"CPUs; {m['threads']}. nstep {m['nstep']}, random rooms (seed {m['seed']}; the "
             "float32 rows solve the same rooms, cast).", ""]
    loop = report.get("loop")
    if loop:
        lines.append(f"Loop of single `solve` calls on {loop['count']} members ({loop['dtype']}): "
                     f"**{loop['rate']:.1f} solves/s** (converged {loop['converged']:.1%}).")
    ipopt = report.get("ipopt")
    lines.append(f"Sequential IPOPT on the host on {ipopt['count']} members: "
                 f"**{ipopt['rate']:.2f} solves/s**." if ipopt else
                 "Sequential IPOPT: not measured (casadi is not installed here), so no ratio "
                 "to it is given.")
    lines += ["", "| dtype | batch | lanes | solves/s | x loop | x IPOPT | converged | mean it "
              "| lane us | lane eff. | calls | host ms/call | compile s |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in report["rows"]:
        x_loop = f"{r['solves_per_s'] / loop['rate']:.1f}" if loop else "-"
        x_ipopt = f"{r['solves_per_s'] / ipopt['rate']:.0f}" if ipopt else "-"
        lines.append(f"| {r['dtype']} | {r['batch']} | {r['lanes']} | {r['solves_per_s']:.1f} | "
                     f"{x_loop} | "
                     f"{x_ipopt} | {r['converged_fraction']:.3f} | {r['mean_iterations']:.1f} | "
                     f"{r['lane_us']:.2f} | {r['lane_efficiency']:.2f} | {r['calls']} | "
                     f"{r['host_ms_per_call']:.2f} | {r['compile_s']:.1f} |")
    if report["skipped"]:
        lines += ["", "Skipped to stay within the budget: " + ", ".join(report["skipped"]) + "."]
    rows = report["rows"]
    if rows:
        best = max(rows, key=lambda r: r["solves_per_s"])
        wide = [r["lane_us"] for r in rows if r["batch"] >= 256]
        verdicts = [f">= {TARGET_RATE:.0f} solves/s: **{best['solves_per_s']:.0f}** "
                    f"({best['dtype']}, batch {best['batch']})",
                    f"lane-iteration <= {TARGET_LANE_US:.0f} us at batch >= 256: "
                    + (f"**{min(wide):.2f} us**" if wide else "no such row")]
        if loop:
            ratio = best["solves_per_s"] / loop["rate"]
            verdicts.append(f">= {TARGET_LOOP:.0f} x the loop: **{ratio:.1f} x**")
        if ipopt:
            ratio = best["solves_per_s"] / ipopt["rate"]
            verdicts.append(f">= {TARGET_IPOPT:.0f} x IPOPT: **{ratio:.0f} x**")
        lines += ["", "Targets (issue 10): " + "; ".join(verdicts) + "."]
    lines.append(f"\nWall time of the run: {report['wall_s']:.0f} s.")
    return "\n".join(lines) + "\n"


def save(report: dict, out: Path) -> None:
    """Writes ``device.json`` and ``device.md`` atomically."""
    from jaxavoid.output.files import write_text

    write_text(out / "device.json", json.dumps(report, indent=1))
    write_text(out / "device.md", markdown(report))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1024, 4096, 16384])
    parser.add_argument("--chunk", type=int, default=4096, help="lanes of the pool")
    parser.add_argument("--compact-below", type=float, default=0.0)
    parser.add_argument("--dtypes", nargs="+", default=["float64", "float32"],
                        choices=["float64", "float32"])
    parser.add_argument("--nstep", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--slice", type=int, default=10, help="steps per compiled call")
    parser.add_argument("--loop-count", type=int, default=16)
    parser.add_argument("--ipopt-count", type=int, default=8)
    parser.add_argument("--budget-s", type=float, default=480.0,
                        help="skip the rows predicted to end after this many seconds")
    parser.add_argument("--out", type=Path, default=Path("bench/results/device"))
    args = parser.parse_args(argv)
    import jaxavoid as ja
    from jaxavoid.batch.trees import to_host

    t_start = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    meta = dict(describe(argv), nstep=args.nstep, seed=args.seed)
    report = dict(meta=meta, rows=[], skipped=[], loop=None, ipopt=None, wall_s=0.0)
    print(json.dumps(meta), flush=True)
    from jaxavoid.problem import astype

    count = max(args.batch + [args.loop_count, args.ipopt_count])
    drawn, config, _ = random_rooms(count, args.seed, args.nstep)  # drawn once, cast per dtype
    problems = {dtype: to_host(astype(drawn, dtype)) for dtype in args.dtypes}
    first = problems[args.dtypes[0]]
    rate, converged = loop_rate(first, config, args.loop_count)
    report["loop"] = dict(count=args.loop_count, rate=rate, converged=converged,
                          dtype=args.dtypes[0])
    print(f"loop of single solves: {rate:.1f}/s", flush=True)
    if has_casadi():
        rate, verified = ipopt_rate(first, config, args.ipopt_count)
        report["ipopt"] = dict(count=args.ipopt_count, rate=rate, verified=verified)
        print(f"IPOPT: {rate:.2f}/s", flush=True)
    save(report, args.out)
    for dtype in args.dtypes:
        probs = problems[dtype]
        options = ja.SolverOptions.for_dtype(dtype)
        for size in args.batch:
            elapsed = time.perf_counter() - t_start
            if report["rows"] and elapsed + predicted_s(report["rows"], size, dtype) > \
                    args.budget_s:
                report["skipped"].append(f"{dtype} batch {size}")
                continue
            fields = ({} if args.compact_below is None
                      else {"compact_below": args.compact_below})
            (row,) = throughput(probs, config, [size], args.slice, 1, options, chunk=args.chunk,
                                **fields)
            report["rows"].append(dict(row, dtype=dtype))
            report["wall_s"] = time.perf_counter() - t_start
            save(report, args.out)
    report["wall_s"] = time.perf_counter() - t_start
    save(report, args.out)
    print(markdown(report))


if __name__ == "__main__":
    main()
