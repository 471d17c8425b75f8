"""Batch throughput: jaxavoid.batch.solve_batch against a loop of single solves and IPOPT.

On seeded random rooms (:func:`jaxavoid.batch.random_problems`: 3-15 boxes beside four walls,
30 % of the legs through a box, one crossing obstacle, 3D flight), every batch member a
different problem of one static shape, at nstep 50 (``--nstep``):

1. **throughput** of ``solve_batch`` for batches of 1, 64, 256 and 1024 members (the lane pool
   at that width), next to a Python loop of ``jaxavoid.solve`` calls on the first members and
   sequential IPOPT (:func:`jaxavoid.solver.reference.solve_ipopt`, straight-line start, solver
   call only) on the first ``--ipopt-count`` members, all in the same run. Compilation is
   measured apart (a first call on the same shapes). The pool compacts as the default
   ``IterationPolicy`` does, down to its 4 lanes; ``lane us`` is the device time per
   lane-iteration (lanes x steps, idle lanes included), ``host ms/call`` the host time between
   calls of the compiled step;
2. **per-stage profile** of one iteration, microseconds per problem and iteration, at batch 1,
   64 and 256 (``bench/stages.py``; 1 and 256 with ``--quick``, which keeps it under 5
   minutes).

Threads and devices: XLA's CPU client without Eigen's thread pool (XLA still splits large
loops over a thread per core), OpenBLAS/OpenMP one thread. The batches run as the CLI runs
them, over a CPU device per core (``jaxavoid.batch.use_cpu_cores``; ``--host-devices N`` sets
another count, 1 for JAX's default single device), each stepping its lanes in tiles; the loop
of single solves runs on the first device.

    python bench/batch.py --quick      # batches 1, 64, 256; a few minutes
    python bench/batch.py              # batches 1, 64, 256, 1024
    python bench/batch.py --quick --batch 256 --no-restarts   # the solver without restarts
    python bench/batch.py --batch 64 256 --compaction   # with and without pool compaction
    python bench/batch.py --batch 256 1024 --speculation  # with and without speculative starts
    python bench/batch.py --batch 256 --speculation --chunk 64   # in a pool of 64 lanes
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
TARGET_RATE = 2000.0
TARGET_LOOP = 5.0
TARGET_IPOPT = 100.0
TARGET_LANE_US = 50.0
SPECULATE_AFTER = 40  # IterationPolicy.speculate_after of the --speculation runs


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def random_rooms(count, seed, nstep, dtype="float64"):
    """The benchmark's problems: ``random_problems`` with 3-15 boxes, 30 % of the legs through
    a box; ``(batched Problem, Config, scenes)``."""
    from jaxavoid import batch

    return batch.random_problems(count, seed=seed, nstep=nstep, min_boxes=3, max_boxes=15,
                                 blocked=0.3, dtype=dtype)


def ipopt_rate(problems, config, count):
    """Sequential IPOPT solves per second (solver call only) and the verified fraction."""
    from jaxavoid import batch, verify
    from jaxavoid.solver import reference

    jax = _jax()
    check = jax.jit(lambda p, x, t: verify(p, x, t, tol=1e-4, rel_tol=1e-4).passed)
    total, verified = 0.0, 0
    for i in range(count):
        p = batch.take(problems, i)
        sol = reference.solve_ipopt(p, config)
        total += sol.solve_time_s
        verified += bool(check(p, sol.positions, sol.tf))
    return count / total, verified / count


def loop_rate(problems, config, count, options=None):
    """Solves per second of a Python loop of single ``jaxavoid.solve`` calls (compiled first)."""
    import jaxavoid as ja
    from jaxavoid import batch

    ja.solve(batch.take(problems, 0), config, options).status.block_until_ready()
    t0 = time.perf_counter()
    converged = 0
    for i in range(count):
        sol = ja.solve(batch.take(problems, i), config, options)
        converged += int(sol.status) == 0
    return count / (time.perf_counter() - t0), converged / count


def throughput(problems, config, sizes, slice_iters, devices, options=None, chunk=None,
               **policy_fields):
    """Rows of ``solve_batch`` throughput, one per batch size: a first call (compilation) and a
    warm one. The lane pool is as wide as the batch, or ``chunk`` lanes where that is fewer;
    ``policy_fields`` change the default ``IterationPolicy``."""
    from jaxavoid import batch

    rows = []
    for size in sizes:
        sub = batch.take(problems, np.arange(size))
        lanes = size if chunk is None else min(size, chunk)
        policy = batch.IterationPolicy(chunk_size=lanes, slice_iters=slice_iters,
                                       **policy_fields)
        t0 = time.perf_counter()
        batch.solve_batch(sub, config, options, policy=policy, devices=devices)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = batch.solve_batch(sub, config, options, policy=policy, devices=devices)
        wall = time.perf_counter() - t0
        st = res.stats
        rows.append(dict(
            nstep=config.nstep, batch=size, solves_per_s=size / wall, wall_s=wall,
            compile_s=first - wall, converged_fraction=float(res.converged.mean()),
            mean_iterations=float(np.mean(res.solution.iterations)), calls=st.calls,
            lane_iterations=st.lane_iterations, useful_iterations=st.useful_iterations,
            lane_efficiency=st.efficiency, lane_us=1e6 * st.device_s / max(st.lane_iterations, 1),
            host_ms_per_call=1e3 * st.host_s / max(st.calls, 1), pools=list(st.pools),
            lanes=lanes, starts=int(np.sum(res.solution.starts)), **policy_fields))
        print(json.dumps(rows[-1]), flush=True)
    return rows


def markdown(report) -> str:
    m = report["meta"]
    lines = ["# Batch benchmark (`bench/batch.py`)", "",
             f"`{m['command']}` on {m['machine']}, {m['cpus']} CPUs, jax {m['jax']}, devices "
             f"{m['devices']}, load average at start {m['load_start']}, at end "
             f"{m['load_end']}. Threads: {m['threads']}. The run took {m['wall_s']:.0f} s "
             f"(issue 10: under 300 s with `--quick`, under 1200 s without).", "",
             f"Random rooms, nstep {m['nstep']}: {m['problems']} problems (seed {m['seed']}). "
             f"A loop of single `solve` calls on {m['loop_count']} of them: "
             f"**{m['loop_rate']:.1f} solves/s** (converged {m['loop_converged']:.1%}); "
             f"sequential IPOPT on {m['ipopt_count']}: **{m['ipopt_rate']:.2f} solves/s** "
             f"(verified {m['ipopt_verified']:.1%}).", "",
             "## 1. Throughput", "",
             "| batch | solves/s | x loop | x IPOPT | converged | mean it | lane us | "
             "lane eff. | calls | host ms/call | compile s | pools |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in report["throughput"]:
        lines.append(
            f"| {r['batch']} | {r['solves_per_s']:.1f} | {r['solves_per_s'] / m['loop_rate']:.2f} | "
            f"{r['solves_per_s'] / m['ipopt_rate']:.1f} | {r['converged_fraction']:.3f} | "
            f"{r['mean_iterations']:.1f} | {r['lane_us']:.1f} | {r['lane_efficiency']:.2f} | "
            f"{r['calls']} | {r['host_ms_per_call']:.2f} | {r['compile_s']:.1f} | "
            f"{r['pools']} |")
    best = max(report["throughput"], key=lambda r: r["solves_per_s"])
    big = [r for r in report["throughput"] if r["batch"] >= 256]
    lane = min((r["lane_us"] for r in big), default=float("nan"))
    lines += ["", f"Targets (issue 10): >= {TARGET_RATE:.0f} solves/s: **{best['solves_per_s']:.0f} "
              f"(batch {best['batch']}), {'met' if best['solves_per_s'] >= TARGET_RATE else 'NOT met'}**; "
              f">= {TARGET_LOOP:.0f} x the loop: **{best['solves_per_s'] / m['loop_rate']:.1f} x, "
              f"{'met' if best['solves_per_s'] >= TARGET_LOOP * m['loop_rate'] else 'NOT met'}**; "
              f">= {TARGET_IPOPT:.0f} x IPOPT: **{best['solves_per_s'] / m['ipopt_rate']:.0f} x, "
              f"{'met' if best['solves_per_s'] >= TARGET_IPOPT * m['ipopt_rate'] else 'NOT met'}**; "
              f"lane-iteration <= {TARGET_LANE_US:.0f} us at batch >= 256: **{lane:.1f} us, "
              f"{'met' if lane <= TARGET_LANE_US else 'NOT met'}**.", "",
              "## 2. Per-stage profile of one iteration", ""] + report["profile_lines"]
    return "\n".join(lines) + "\n"


def speculation(problems, config, sizes, args, argv):
    """Throughput with and without speculative starts, alternately, into speculation.md."""
    rows = []
    for _ in range(2):
        for after in (SPECULATE_AFTER, None):
            rows += throughput(problems, config, sizes, args.slice, None, chunk=args.chunk,
                               speculate_after=after)
    command = "python bench/batch.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = ["# Speculative starts (`bench/batch.py --speculation`)", "",
             f"`{command}` on {platform.platform()}, {os.cpu_count()} CPUs, nstep "
             f"{config.nstep}, random rooms of seed {args.seed}, a CPU device per core. Each "
             "row is a warm call after a first one; the two settings alternate, twice. "
             "`speculate_after` None runs every member's starts one after the other.", "",
             f"Lanes in flight: {args.chunk or 'the batch size'}.", "",
             "| batch | speculate_after | solves/s | wall s | calls | lane-iterations | "
             "mean it | starts | converged | pools |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['batch']} | {r['speculate_after']} | {r['solves_per_s']:.1f} | "
                     f"{r['wall_s']:.2f} | {r['calls']} | {r['lane_iterations']} | "
                     f"{r['mean_iterations']:.1f} | {r['starts']} | "
                     f"{r['converged_fraction']:.3f} | {r['pools']} |")
    args.out.mkdir(parents=True, exist_ok=True)
    name = "speculation.md" if args.chunk is None else f"speculation_chunk{args.chunk}.md"
    (args.out / name).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--batch", type=int, nargs="+", default=None)
    parser.add_argument("--nstep", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--slice", type=int, default=10, help="steps per compiled call")
    parser.add_argument("--loop-count", type=int, default=None)
    parser.add_argument("--ipopt-count", type=int, default=None)
    parser.add_argument("--host-devices", type=int, default=None,
                        help="CPU devices to spread the lanes over (default: one per core)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--no-restarts", action="store_true",
                        help="solver without restarts (SolverOptions(restart_seeds=())): "
                             "throughput of the loop and the batches only, printed, no files")
    parser.add_argument("--chunk", type=int, default=None,
                        help="lanes in flight with --speculation (default: the batch size)")
    parser.add_argument("--speculation", action="store_true",
                        help="throughput with speculative starts (IterationPolicy("
                             "speculate_after=40)) and without them (the default), twice "
                             "alternately; writes speculation.md")
    parser.add_argument("--compaction", action="store_true",
                        help="throughput with the pool compaction (the default policy) and "
                             "without it (IterationPolicy(compact_below=0): one pool size, "
                             "every member's result independent of the batch), printed, no files")
    args = parser.parse_args(argv)
    t_start = time.perf_counter()
    from jaxavoid.batch import use_cpu_cores

    use_cpu_cores(args.host_devices)
    jax = _jax()
    import jaxavoid as ja

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from machine import load_average
    from stages import markdown as profile_markdown, stage_profile

    sizes = args.batch or ([1, 64, 256] if args.quick else [1, 64, 256, 1024])
    loop_count = args.loop_count or (32 if args.quick else 128)
    ipopt_count = args.ipopt_count or (8 if args.quick else 24)
    problems, _, _ = random_rooms(max(sizes + [loop_count, ipopt_count]), args.seed, args.nstep)
    config = ja.Config(nstep=args.nstep)
    if args.compaction:
        for compact_below in (None, 0.0):
            print(f"compact_below={'default' if compact_below is None else compact_below}:")
            fields = {} if compact_below is None else {"compact_below": compact_below}
            throughput(problems, config, sizes, args.slice, None, **fields)
        return
    if args.speculation:
        speculation(problems, config, sizes, args, argv)
        return
    if args.no_restarts:
        options = ja.SolverOptions(restart_seeds=())
        rate, _ = loop_rate(problems, config, loop_count, options)
        print(f"loop of single solves without restarts: {rate:.1f}/s", flush=True)
        throughput(problems, config, sizes, args.slice, None, options)
        return
    meta = dict(command="python bench/batch.py " + " ".join(argv if argv is not None
                                                             else sys.argv[1:]),
                machine=platform.platform(), cpus=os.cpu_count(), jax=jax.__version__,
                devices=[str(d) for d in jax.local_devices()], load_start=load_average(),
                threads=f"XLA_FLAGS={os.environ.get('XLA_FLAGS')!r}, OPENBLAS/OMP/MKL_NUM_"
                f"THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}", nstep=args.nstep,
                seed=args.seed, problems=max(sizes), loop_count=loop_count,
                ipopt_count=ipopt_count)
    meta["loop_rate"], meta["loop_converged"] = loop_rate(problems, config, loop_count)
    print(f"loop of single solves: {meta['loop_rate']:.1f}/s", flush=True)
    meta["ipopt_rate"], meta["ipopt_verified"] = ipopt_rate(problems, config, ipopt_count)
    print(f"IPOPT: {meta['ipopt_rate']:.2f}/s", flush=True)
    report = dict(meta=meta, throughput=throughput(problems, config, sizes, args.slice, None))
    prof = stage_profile(problems, config, ja.SolverOptions(), [1, 256] if args.quick
                         else [1, 64, 256])
    report["profile"] = prof
    report["profile_lines"] = profile_markdown(prof)
    meta["load_end"] = load_average()
    meta["wall_s"] = time.perf_counter() - t_start
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "batch.json").write_text(json.dumps(report, indent=1))
    text = markdown(report)
    (args.out / "batch.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
