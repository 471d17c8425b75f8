"""What the line search costs a batch: trials per step, and what every lane pays under vmap.

Under ``vmap`` the line search's ``while_loop`` runs until its slowest lane has accepted, so a
step costs every lane the most trials any live lane takes. This steps ``--count`` random rooms
(:func:`jaxavoid.batch.random_problems`, 3-15 boxes, seed 0, nstep 50) together, one vmapped
:func:`jaxavoid.solver.step` per call and no compaction, for each value of
``SolverOptions.infeasibility_growth`` in ``--growth`` (the bound on how much a trial may raise
the summed infeasibility), and prints per setting:

* the statuses and the mean and median iterations of the members;
* the histogram of trials over the steps of live lanes, and their mean;
* the mean over steps of the most trials of any live lane (what every lane pays);
* for each tile width in ``--tiles`` (the lanes a CPU device steps together,
  ``jaxavoid.batch.policy.CPU_TILE_LANES``): the trials a step costs per lane of a tile with a
  live lane (the tile's most), against the trials per live lane-step.

    python bench/line_search.py --growth 2 5 10
    python bench/line_search.py --growth 2 --tiles 1 4 8 16 32 128
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import machine  # noqa: E402

machine.pin_threads()

import argparse  # noqa: E402
import collections  # noqa: E402
import dataclasses  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)


def tile_costs(trials: np.ndarray, live: np.ndarray, widths) -> dict:
    """``{width: trials paid per lane-step of the tiles with a live lane}`` from the trials
    ``(steps, lanes)`` and live flags of members stepped together (lanes in order)."""
    out = {}
    steps, lanes = trials.shape
    for width in widths:
        groups = np.where(live, trials, 0)[:, : lanes - lanes % width].reshape(steps, -1, width)
        busy = live[:, : lanes - lanes % width].reshape(steps, -1, width).any(-1)
        out[width] = float(groups.max(-1)[busy].sum() / max(busy.sum(), 1))
    return out


def measure(problems, config, options, max_steps: int, widths=()) -> dict:
    """Statuses, iterations and line-search trials of the members stepped together."""
    from jaxavoid.solver import Status, finish, init, step

    state = jax.jit(jax.vmap(lambda p: init(p, config, options)))(problems)
    advance = jax.jit(jax.vmap(step))
    histogram, paid, steps, lives = collections.Counter(), [], [], []
    for _ in range(max_steps):
        live = ~np.asarray(state.done)
        if not live.any():
            break
        state = advance(state)
        steps.append(np.asarray(state.trials))
        lives.append(live)
        trials = steps[-1][live]
        histogram.update(trials.tolist())
        paid.append(int(trials.max()))
    sol = jax.jit(jax.vmap(finish))(state)
    statuses = collections.Counter(Status(int(s)).name for s in np.asarray(sol.status))
    its = np.asarray(sol.iterations)
    total = sum(histogram.values())
    return dict(statuses=dict(statuses), mean_iterations=float(its.mean()),
                median_iterations=float(np.median(its)), steps=len(paid),
                histogram=dict(sorted(histogram.items())),
                mean_trials=sum(k * v for k, v in histogram.items()) / max(total, 1),
                mean_max_trials=float(np.mean(paid)) if paid else 0.0,
                tiles=tile_costs(np.array(steps), np.array(lives), widths) if steps else {})


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--growth", type=float, nargs="+", default=[2.0, 5.0, 10.0])
    parser.add_argument("--count", type=int, default=128)
    parser.add_argument("--max-steps", type=int, default=200)
    parser.add_argument("--tiles", type=int, nargs="*", default=[16],
                        help="tile widths whose line-search cost to report")
    args = parser.parse_args(argv)
    from batch import random_rooms

    import jaxavoid as ja

    problems, config, _ = random_rooms(args.count, 0, 50)
    print(f"{args.count} random rooms (seed 0, nstep 50), stepped together for at most "
          f"{args.max_steps} steps")
    print("| infeasibility_growth | statuses | mean it | median it | trials histogram | "
          "mean trials | most trials of a live lane, mean over steps | "
          + "".join(f"trials per lane-step in tiles of {w} | " for w in args.tiles))
    print("|---:|---|---:|---:|---|---:|---:|" + "---:|" * len(args.tiles))
    for growth in args.growth:
        options = dataclasses.replace(ja.SolverOptions(), infeasibility_growth=growth)
        r = measure(problems, config, options, args.max_steps, args.tiles)
        print(f"| {growth:g} | {r['statuses']} | {r['mean_iterations']:.1f} | "
              f"{r['median_iterations']:.1f} | {r['histogram']} | {r['mean_trials']:.2f} | "
              f"{r['mean_max_trials']:.2f} | "
              + "".join(f"{r['tiles'][w]:.2f} | " for w in args.tiles), flush=True)


if __name__ == "__main__":
    main()
