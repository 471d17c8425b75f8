"""The per-start iteration budget: what a smaller ``SolverOptions.max_iter`` saves and loses.

Solves ``--count`` generated cases (:func:`jaxavoid.campaign.generator.generate`, seed
``--seed``, horizontal-only, nstep 50) through ``solve_batch`` with its default policy, over a
CPU device per core, once for each budget in ``--max-iter``, and prints per budget: the
statuses, the lane-iterations and calls of the pool, the single-start solves that converged
after more than ``--late`` steps, and the wall time of the call (which includes compiling the
budget's programs). Statuses and counts do not depend on the machine's speed.

    python bench/budget.py --count 1000 --max-iter 400 200
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine  # noqa: E402

machine.pin_threads()

import argparse  # noqa: E402
import collections  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-iter", type=int, nargs="+", default=[400, 200])
    parser.add_argument("--late", type=int, default=150)
    args = parser.parse_args(argv)
    from jaxavoid.batch import use_cpu_cores

    use_cpu_cores()
    import numpy as np

    from jaxavoid import batch
    from jaxavoid.campaign import generator
    from jaxavoid.solver import SolverOptions, Status

    problems, config, _ = generator.generate(args.count, args.seed, horizontal_only=True)
    print(f"{args.count} generated horizontal-only cases (seed {args.seed}), nstep "
          f"{config.nstep}, {len(jax.devices())} devices")
    print("| max_iter | statuses | lane-iterations | calls | single starts converged after "
          f"> {args.late} steps | wall s |")
    print("|---:|---|---:|---:|---|---:|")
    for budget in args.max_iter:
        t0 = time.perf_counter()
        res = batch.solve_batch(problems, config, SolverOptions(max_iter=budget))
        wall = time.perf_counter() - t0
        status = np.asarray(res.solution.status)
        its = np.asarray(res.solution.iterations)
        single = np.asarray(res.solution.starts) == 1
        counts = collections.Counter(Status(int(s)).name for s in status)
        late = sorted(its[single & (status == Status.CONVERGED) & (its > args.late)].tolist())
        print(f"| {budget} | {dict(sorted(counts.items()))} | {res.stats.lane_iterations} | "
              f"{res.stats.calls} | {late} | {wall:.0f} |", flush=True)


if __name__ == "__main__":
    main()
