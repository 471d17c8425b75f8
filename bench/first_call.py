"""What a first ``solve_batch`` call costs: the lane pool's compile against its warm speed.

A lane pool compiles one program per pool size of its ladder (``IterationPolicy.ladder``:
compaction moves the busy lanes of the batch's tail into smaller pools). Each program takes
seconds to compile, so a batch's first call in a process is mostly compilation unless the
persistent compilation cache (``jaxavoid.enable_compilation_cache``) holds the programs.

For each ``compact_below`` setting and member count, a fresh process (persistent cache off)
solves the seeded random rooms of ``bench/batch.py`` (3-15 boxes, 30 % of the legs through a
box, nstep 50) with ``IterationPolicy(chunk_size=64, compact_below=...)`` twice: the first
call (compilation and solves) and the second (solves only). Writes
``bench/results/first_call.md``:

    python bench/first_call.py                          # 0.5, 0.25, 0.0625 and 0; 64 and 512
    python bench/first_call.py --members 64 --compact-below 0.5 0
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from machine import describe, pin_threads

RESULTS = Path(__file__).resolve().parent / "results"

_PROBE = """
import json, time
import jax
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)
import numpy as np
import jaxavoid as ja
from jaxavoid import batch
problems, _, _ = batch.random_problems({members}, seed=0, nstep=50, min_boxes=3, max_boxes=15,
                                       blocked=0.3)
config = ja.Config(nstep=50)
policy = batch.IterationPolicy(chunk_size=64, compact_below={compact_below})
t0 = time.perf_counter()
batch.solve_batch(problems, config, policy=policy, devices=1)
first = time.perf_counter() - t0
t0 = time.perf_counter()
res = batch.solve_batch(problems, config, policy=policy, devices=1)
warm = time.perf_counter() - t0
print("ROW", json.dumps(dict(members={members}, compact_below={compact_below}, first_s=first,
      warm_s=warm, pools=list(res.stats.pools), efficiency=res.stats.efficiency,
      converged=float(np.mean(res.converged)))))
"""


def measure(members: int, compact_below: float) -> dict:
    """One fresh process's first and second call (see the module docstring)."""
    code = _PROBE.format(members=members, compact_below=compact_below)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=1800)
    rows = [ln for ln in out.stdout.splitlines() if ln.startswith("ROW ")]
    if out.returncode != 0 or not rows:
        raise RuntimeError(f"probe failed:\n{out.stderr[-3000:]}")
    return json.loads(rows[-1][4:])


def markdown(meta: dict, rows: list[dict]) -> str:
    lines = ["# First call of a lane pool (`bench/first_call.py`)", "",
             f"`{meta['command']}` on {meta['machine']}, {meta['cpus']} CPUs, jax {meta['jax']}; "
             f"{meta['threads']}; load average at start {meta['load_start']}. Each row is a "
             "fresh process with the persistent compilation cache off.", "",
             "| members | compact_below | pools | first call s | of which compile s | "
             "warm call s | warm solves/s | lane eff. | converged |",
             "|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['members']} | {r['compact_below']:g} | {r['pools']} | "
                     f"{r['first_s']:.1f} | {r['first_s'] - r['warm_s']:.1f} | "
                     f"{r['warm_s']:.2f} | {r['members'] / r['warm_s']:.0f} | "
                     f"{r['efficiency']:.2f} | {r['converged']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, nargs="+", default=[64, 512])
    parser.add_argument("--compact-below", type=float, nargs="+",
                        default=[0.5, 0.25, 0.0625, 0.0])
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    pin_threads()
    meta = describe("first_call.py", argv)
    rows = []
    for members in args.members:
        for compact_below in args.compact_below:
            rows.append(measure(members, compact_below))
            print(json.dumps(rows[-1]), flush=True)
    text = markdown(meta, rows)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "first_call.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
