"""Weight recovery (issue 17): demonstrations planned with known weights on random rooms, and
``jaxavoid.fit_weights`` asked to find ``b / a`` again from the paths alone.

Twenty seeded random problems (``random_problems``: 3-15 boxes, one moving obstacle), each
with its own true ``b`` (log-uniform in 0.5..8, ``a = 1``). The demonstration is the plan at
the true weights (a demonstration whose solve did not converge is left out); the fit starts
every member from ``b = 1`` and runs one independent fit per member (``shared=False``) in one
batch. Reported per member: true and fitted ``b``, relative
error, the path's sensitivity to ``log b`` and whether it identifies ``b``; overall: members
within 5 % among the identifiable ones, Adam steps and wall time.

    python bench/weight_fit.py                # bench/results/weight_fit.{md,json}
    python bench/weight_fit.py --count 8 --steps 40
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false "
                                   "intra_op_parallelism_threads=1")
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
TOLERANCE = 0.05


def run(count, nstep, steps, learning_rate, seed):
    import jaxavoid as ja
    from jaxavoid.batch import random_problems

    problems, config, _ = random_problems(count, seed=seed, nstep=nstep, min_boxes=3,
                                          max_boxes=15)
    rng = np.random.default_rng(seed)
    b_true = np.exp(rng.uniform(np.log(0.5), np.log(8.0), count))
    truth = problems._replace(weights=problems.weights._replace(b=jnp.asarray(b_true)))
    demos = jax.jit(jax.vmap(lambda p: ja.solve(p, config)))(truth)
    used = np.flatnonzero(np.asarray(demos.status) == ja.Status.CONVERGED)
    t0 = time.perf_counter()
    fit = ja.fit_weights(jax.tree.map(lambda v: v[used], problems), demos.positions[used],
                         config, b_init=1.0, shared=False, steps=steps,
                         learning_rate=learning_rate)
    wall = time.perf_counter() - t0
    rows = []
    for i in range(count):
        row = dict(member=i, b_true=float(b_true[i]),
                   demo_status=ja.Status(int(demos.status[i])).name)
        if i in used:
            j = int(np.flatnonzero(used == i)[0])
            row.update(b_fit=float(fit.b[j]),
                       relative_error=float(abs(fit.b[j] - b_true[i]) / b_true[i]),
                       path_sensitivity_m=float(fit.path_sensitivity[j]),
                       identifiable=bool(fit.identifiable[j]))
        else:
            row.update(b_fit=float("nan"), relative_error=float("nan"),
                       path_sensitivity_m=float("nan"), identifiable=False)
        rows.append(row)
    return rows, dict(wall_s=wall, steps=steps, skipped=fit.skipped,
                      loss_first=float(fit.loss[0]), loss_last=float(fit.loss[-1]))


def markdown(rows, summ, meta) -> str:
    usable = [r for r in rows if r["demo_status"] == "CONVERGED"]
    ident = [r for r in usable if r["identifiable"]]
    within = [r for r in ident if r["relative_error"] <= TOLERANCE]
    verdict = "met" if ident and len(within) == len(ident) else "NOT met"
    lines = ["# Weight recovery from demonstrated paths (`bench/weight_fit.py`)", "",
             f"`{meta['command']}` on {meta['machine']}, {meta['cpus']} CPUs, jax "
             f"{meta['jax']}. Threads: {meta['threads']}. nstep {meta['nstep']}, Adam "
             f"(learning rate {meta['learning_rate']}) on log b, {summ['steps']} steps in "
             f"{summ['wall_s']:.1f} s including compilation, {summ['skipped']} member-steps "
             "skipped (non-finite gradient); "
             f"mean squared point distance {summ['loss_first']:.3g} -> {summ['loss_last']:.3g}"
             " m^2.", "",
             "| member | demo | b true | b fitted | error | d path / d log b (RMS m) | "
             "identifiable |", "|---:|---|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['member']} | {r['demo_status']} | {r['b_true']:.3f} | "
                     f"{r['b_fit']:.3f} | {100 * r['relative_error']:.2f} % | "
                     f"{r['path_sensitivity_m']:.3g} | {'yes' if r['identifiable'] else 'no'} |")
    lines += ["", f"Target (issue 17): b / a within {100 * TOLERANCE:g} % where the path is "
              f"sensitive to it: {len(within)} of {len(ident)} identifiable members "
              f"({len(usable) - len(ident)} not identifiable, {len(rows) - len(usable)} "
              f"demonstrations not converged), **{verdict}**.", ""]
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=20)
    parser.add_argument("--nstep", type=int, default=25)
    parser.add_argument("--steps", type=int, default=80)
    parser.add_argument("--learning-rate", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    meta = dict(command="python bench/weight_fit.py " + " ".join(argv or sys.argv[1:]),
                machine=platform.platform(), cpus=os.cpu_count(), jax=jax.__version__,
                nstep=args.nstep, learning_rate=args.learning_rate,
                threads=f"XLA_FLAGS={os.environ.get('XLA_FLAGS')!r}, "
                        f"OPENBLAS/OMP/MKL_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")
    rows, summ = run(args.count, args.nstep, args.steps, args.learning_rate, args.seed)
    text = markdown(rows, summ, meta)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "weight_fit.json").write_text(json.dumps(dict(meta=meta, summary=summ,
                                                              rows=rows), indent=1))
    (args.out / "weight_fit.md").write_text(text)


if __name__ == "__main__":
    main()
