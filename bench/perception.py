"""Benchmark (not a test): track fits per second for 10,000 noisy windows in one vmapped call.

Each track is the accelerating obstacle of the paper (0.5 m/s in x, 0.3 m/s^2 in y), sensed at
10 Hz for 2 s (21 samples) with sigma = 0.05 m and 5 % outliers of 1 m. Compile time is timed
apart from the run; runs end with ``block_until_ready`` and the median of 5 is reported.
Writes ``bench/results/perception.md``.

    .venv/bin/python bench/perception.py [--tracks 10000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

from jaxavoid.perception import (
    motion as mo,  # noqa: E402
    sensor as se,  # noqa: E402
    tracking as tr,  # noqa: E402
)

RESULTS = Path(__file__).resolve().parent / "results" / "perception.md"


def make_samples(n, dtype):
    motion = mo.constant_acceleration([18.25, 13.0, 1.5], [-0.5, 0.0, 0.0], [0.0, 0.3, 0.0],
                                      dtype=dtype)
    times = se.sample_times(10.0, 2.0, dtype=dtype)
    sensor = se.make_sensor(0.05, outlier_prob=0.05, outlier_magnitude=1.0, dtype=dtype)
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    sense = jax.jit(jax.vmap(se.sense, in_axes=(0, None, None, None, None)))
    return jax.block_until_ready(sense(keys, motion, times, sensor, jnp.zeros(3, dtype)))


def bench(samples, repeats, **options):
    fit = jax.jit(jax.vmap(lambda t, p, v: tr.fit_track(t, p, v, 0.05, **options)))
    args = (samples.times, samples.positions, samples.valid)
    t0 = time.perf_counter()
    compiled = fit.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))  # warm-up
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return compile_s, statistics.median(runs), out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    device = jax.devices()[0]
    rows = []
    for dtype in ("float64", "float32"):
        samples = make_samples(args.tracks, dtype)
        variants = (("robust, lrt (default)", {}), ("no outlier rejection", {"robust": False}))
        for label, options in variants:
            compile_s, run_s, out = bench(samples, args.repeats, **options)
            rate = args.tracks / run_s
            share = float(jnp.mean(jnp.max(out.order, axis=-1) == 2))
            rows.append((dtype, label, compile_s, run_s, rate, share))
            print(f"{dtype:8s} {label:24s} compile {compile_s:6.2f} s  run {run_s * 1e3:8.1f} ms  "
                  f"{rate:12,.0f} fits/s  order 2 in {share:.1%}")
    lines = [
        "# Perception benchmark: track fits per second",
        "",
        f"`bench/perception.py`: {args.tracks:,} windows of 21 samples (10 Hz, 2 s, sigma 0.05 m, "
        "5 % outliers of 1 m) of an obstacle accelerating at 0.3 m/s^2, fitted in one vmapped, "
        f"jitted call; median of {args.repeats} runs after a warm-up, compile timed apart.",
        "",
        f"Device: {device.platform} ({device.device_kind}), jax {jax.__version__}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f} at the end (the machine is shared: timings vary with load).",
        "",
        "| dtype | fit | compile (s) | run (ms) | fits/s | order 2 chosen |",
        "|---|---|---:|---:|---:|---:|",
    ]
    lines += [f"| {d} | {lab} | {c:.2f} | {r * 1e3:.1f} | {f:,.0f} | {s:.1%} |"
              for d, lab, c, r, f, s in rows]
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
