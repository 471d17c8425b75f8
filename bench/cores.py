"""One CPU device per core against JAX's single CPU device, for ``solve_batch``, in one process.

The process makes a CPU device per core (``jaxavoid.batch.use_cpu_cores``), then solves the
seeded random rooms of ``bench/batch.py`` (3-15 boxes, 30 % of the legs through a box, nstep
50) with ``solve_batch`` at each ``--batch`` size in two ways, alternately, ``--reps`` times
each after a first (compiling) call of both:

* ``devices=1``: one device, the lanes in one vmap (the pool as it was before tiles; XLA
  splits its large loops over the cores);
* ``devices=None``: every device, each stepping its lanes in tiles of
  ``IterationPolicy.tile_lanes`` (the default, as every CLI command runs it).

Alternating the two in one process keeps a shared machine's changes of speed out of the
ratio. The policy is the default ``IterationPolicy`` with ``chunk_size`` the batch size.
Writes ``bench/results/cores.md`` and ``cores.json``:

    python bench/cores.py                       # batches 64 and 256, 3 repetitions
    python bench/cores.py --batch 256 --reps 5
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from machine import describe, header, pin_threads

RESULTS = Path(__file__).resolve().parent / "results"
WAYS = {"one device": 1, "a device per core, in tiles": None}


def measure(sizes: list[int], reps: int) -> list[dict]:
    """Solves per second and us per lane-iteration of each way, per batch size and repetition."""
    import numpy as np
    from batch import random_rooms

    from jaxavoid import batch

    problems, config, _ = random_rooms(max(sizes), 0, 50)
    rows = []
    for size in sizes:
        sub = batch.take(problems, np.arange(size))
        policy = batch.IterationPolicy(chunk_size=size)
        for devices in WAYS.values():
            batch.solve_batch(sub, config, policy=policy, devices=devices)
        for rep in range(reps):
            for way, devices in WAYS.items():
                t0 = time.perf_counter()
                res = batch.solve_batch(sub, config, policy=policy, devices=devices)
                wall = time.perf_counter() - t0
                st = res.stats
                rows.append(dict(batch=size, way=way, rep=rep, solves_per_s=size / wall,
                                 lane_us=1e6 * st.device_s / max(st.lane_iterations, 1),
                                 converged=float(np.mean(res.converged)),
                                 pools=list(st.pools)))
                print(json.dumps(rows[-1]), flush=True)
    return rows


def markdown(meta: dict, rows: list[dict]) -> str:
    import numpy as np

    lines = ["# A CPU device per core against one (`bench/cores.py`)", "", header(meta), "",
             f"CPU devices: {meta['cpu_devices']}. Medians over {meta['reps']} alternating "
             "repetitions (all values in brackets).", "",
             "| batch | way | solves/s | us per lane-iteration | converged |",
             "|---:|---|---:|---:|---:|"]
    for size in dict.fromkeys(r["batch"] for r in rows):
        for way in WAYS:
            sel = [r for r in rows if r["batch"] == size and r["way"] == way]
            rate = [r["solves_per_s"] for r in sel]
            lane = [r["lane_us"] for r in sel]
            lines.append(f"| {size} | {way} | {np.median(rate):.1f} "
                         f"({', '.join(f'{v:.0f}' for v in rate)}) | {np.median(lane):.1f} "
                         f"({', '.join(f'{v:.0f}' for v in lane)}) | {sel[0]['converged']:.3f} |")
        ratio = (np.median([r["solves_per_s"] for r in rows if r["batch"] == size
                            and r["way"] != "one device"])
                 / np.median([r["solves_per_s"] for r in rows if r["batch"] == size
                              and r["way"] == "one device"]))
        lines.append(f"| {size} | ratio | {ratio:.2f} x | | |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    pin_threads()
    from jaxavoid.batch import use_cpu_cores

    cores = use_cpu_cores()
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxavoid.output.files import write_text

    meta = describe("cores.py", argv)
    meta.update(cpu_devices=cores, reps=args.reps)
    rows = measure(args.batch, args.reps)
    args.out.mkdir(parents=True, exist_ok=True)
    write_text(args.out / "cores.json", json.dumps(dict(meta=meta, rows=rows), indent=1))
    text = markdown(meta, rows)
    write_text(args.out / "cores.md", text)
    print(text)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
