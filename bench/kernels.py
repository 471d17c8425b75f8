"""Kernel-level profile of the vmapped solver step: where XLA's kernels spend the time, by source.

``bench/stages.py`` times each stage as its own program; this traces the one compiled ``step``
with JAX's profiler and attributes every kernel (XLA:CPU thunk) to the source line of the
operation it came from, through the stack frames of the compiled HLO. It prints the kernel
launches per step (each costs tens of nanoseconds at batch 1, where they dominate), the share of
the time in YNNPACK library calls (reductions that do not fuse with their producers), and the
source sites with the most time.

    python bench/kernels.py --batch 256           # about a minute
    python bench/kernels.py --batch 1 --top 15
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

import argparse  # noqa: E402
import collections  # noqa: E402
import glob  # noqa: E402
import gzip  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import tempfile  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

_CONTAINERS = ("while", "ThunkExecutor", "$", "PjitFunction", "SlinkyThreadPool", "conditional")


def _frames(hlo: str):
    """``{instruction name: [(file, function, line), ...]}`` (innermost first) from the
    compiled HLO's stack-frame tables."""
    files, funcs, locs, frames, section = {}, {}, {}, {}, None
    site = {}
    for line in hlo.splitlines():
        s = line.strip()
        if s in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            section = s
            continue
        if section == "FileNames" and (m := re.match(r'(\d+) "(.*)"', s)):
            files[int(m[1])] = m[2].split("/")[-1]
        elif section == "FunctionNames" and (m := re.match(r'(\d+) "(.*)"', s)):
            funcs[int(m[1])] = m[2]
        elif section == "FileLocations" and (
                m := re.match(r"(\d+) \{file_name_id=(\d+) function_name_id=(\d+) line=(\d+)", s)):
            locs[int(m[1])] = (files[int(m[2])], funcs[int(m[3])], int(m[4]))
        elif section == "StackFrames" and (
                m := re.match(r"(\d+) \{file_location_id=(\d+) parent_frame_id=(\d+)", s)):
            frames[int(m[1])] = (int(m[2]), int(m[3]))
        elif m := re.match(r"\s+(?:ROOT )?%?([\w.\-]+) = .*stack_frame_id=(\d+)", line):
            site[m[1]] = int(m[2])

    def chain(frame):
        out, seen = [], set()
        while frame in frames and frame not in seen:
            seen.add(frame)
            loc, parent = frames[frame]
            out.append(locs[loc])
            frame = parent
        return out

    return {name: chain(frame) for name, frame in site.items()}


def profile(batch: int, nstep: int, warm_steps: int, reps: int, seed: int = 3) -> dict:
    """Per-kernel totals of ``reps`` traced steps of ``vmap(step)`` on ``random_problems``."""
    import jaxavoid as ja
    from jaxavoid import batch as batch_api
    from jaxavoid.solver import interior

    problems, _, _ = batch_api.random_problems(batch, seed=seed, nstep=nstep, min_boxes=3,
                                               max_boxes=15)
    config = ja.Config(nstep=nstep)
    options = ja.SolverOptions.for_dtype(jnp.float64)
    states = jax.jit(jax.vmap(lambda p: interior.init(p, config, options)))(problems)
    step = jax.jit(jax.vmap(interior.step))
    for _ in range(warm_steps):
        states = step(states)
    jax.block_until_ready(step(states))
    with tempfile.TemporaryDirectory() as tmp:
        with jax.profiler.trace(tmp, create_perfetto_trace=True):
            for _ in range(reps):
                jax.block_until_ready(step(states))
        trace = json.load(gzip.open(glob.glob(f"{tmp}/**/*perfetto_trace.json.gz",
                                              recursive=True)[0]))
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    time_us, calls = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("ph") == "X" and not e["name"].startswith(_CONTAINERS):
            time_us[e["name"]] += e.get("dur", 0) / reps
            calls[e["name"]] += 1 / reps
    return {"time": time_us, "calls": calls, "frames": _frames(step.lower(states).compile()
                                                                .as_text()), "batch": batch}


def report(prof: dict, top: int) -> list[str]:
    """The profile as text lines (microseconds per problem and step)."""
    b, time_us, calls, frames = prof["batch"], prof["time"], prof["calls"], prof["frames"]
    total = sum(time_us.values())
    ynn = sum(v for k, v in time_us.items() if k.startswith("ynn"))
    lines = [f"batch {b}: {sum(calls.values()):.0f} kernel launches per step, "
             f"{total / b:.1f} us per problem summed over kernels (profiler on), "
             f"{100 * ynn / total:.1f} % in YNNPACK library calls", "",
             "| us per problem | share | launches | source (innermost call first) |",
             "|---:|---:|---:|---|"]
    by_site, site_calls = collections.Counter(), collections.Counter()
    for name, us in time_us.items():
        chain = [f"{f}:{fn}:{ln}" for f, fn, ln in frames.get(name, [])][:2]
        key = " < ".join(chain) if chain else "(no source: copies, loop plumbing)"
        by_site[key] += us
        site_calls[key] += calls[name]
    for key, us in by_site.most_common(top):
        lines.append(f"| {us / b:.1f} | {100 * us / total:.1f} % | {site_calls[key]:.0f} | "
                     f"{key} |")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--nstep", type=int, default=50)
    parser.add_argument("--warm-steps", type=int, default=4)
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--top", type=int, default=25)
    args = parser.parse_args(argv)
    print("\n".join(report(profile(args.batch, args.nstep, args.warm_steps, args.reps),
                           args.top)))


if __name__ == "__main__":
    main()
