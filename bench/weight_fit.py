"""Weight recovery (issue 17): demonstrations planned with known weights on random rooms, and
``jaxavoid.fit_weights`` asked to find ``b / a`` again from the paths alone.

Twenty seeded random problems (``random_problems``: 3-15 boxes, one moving obstacle), each
with its own true ``b`` (log-uniform in 0.5..8, ``a = 1``). The demonstration is the plan at
the true weights (and its duration) plus seeded Gaussian noise of ``--noise`` metres per
coordinate (a demonstration whose solve did not converge is left out). The fit runs one
independent fit per member (``shared=False``) in one batch: the grid start, then Adam.
Reported per member: true, starting and fitted ``b``, relative error, the residual, the
profile's sensitivity to ``log b``, the standard
error of ``log b`` under the noise and whether that identifies ``b`` within 5 %; overall: the
members within 5 % among the identifiable ones, Adam steps and wall time.

    python bench/weight_fit.py                # bench/results/weight_fit.{md,json}
    python bench/weight_fit.py --count 8 --steps 40
"""

from __future__ import annotations

import machine

machine.pin_threads()

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
TOLERANCE = 0.05


def run(count, nstep, steps, learning_rate, noise, seed):
    import jaxavoid as ja
    from jaxavoid.batch import random_problems

    problems, config, _ = random_problems(count, seed=seed, nstep=nstep, min_boxes=3,
                                          max_boxes=15)
    rng = np.random.default_rng(seed)
    b_true = np.exp(rng.uniform(np.log(0.5), np.log(8.0), count))
    truth = problems._replace(weights=problems.weights._replace(b=jnp.asarray(b_true)))
    demos = jax.jit(jax.vmap(lambda p: ja.solve(p, config)))(truth)
    used = np.flatnonzero(np.asarray(demos.status) == ja.Status.CONVERGED)
    paths = np.asarray(demos.positions)[used]
    paths = paths + noise * rng.standard_normal(paths.shape)
    t0 = time.perf_counter()
    fit = ja.fit_weights(jax.tree.map(lambda v: v[used], problems), paths, config,
                         durations=np.asarray(demos.tf)[used], shared=False, steps=steps,
                         learning_rate=learning_rate,
                         noise=max(noise, 1e-6), tolerance=TOLERANCE)
    wall = time.perf_counter() - t0
    rows = []
    for i in range(count):
        row = dict(member=i, b_true=float(b_true[i]),
                   demo_status=ja.Status(int(demos.status[i])).name)
        if i in used:
            j = int(np.flatnonzero(used == i)[0])
            row.update(b_start=float(fit.b_start[j]), b_fit=float(fit.b[j]),
                       relative_error=float(abs(fit.b[j] - b_true[i]) / b_true[i]),
                       path_sensitivity_m=float(fit.path_sensitivity[j]),
                       standard_error=float(fit.standard_error[j]),
                       residual_m=float(fit.residual[j]), reproduced=bool(fit.reproduced[j]),
                       identifiable=bool(fit.identifiable[j]))
        else:
            row.update(b_start=float("nan"), b_fit=float("nan"), relative_error=float("nan"),
                       path_sensitivity_m=float("nan"), standard_error=float("nan"),
                       residual_m=float("nan"), reproduced=False, identifiable=False)
        rows.append(row)
    return rows, dict(wall_s=wall, steps=steps, skipped=fit.skipped,
                      loss_first=float(fit.loss[0]), loss_last=float(fit.loss[-1]))


def markdown(rows, summ, meta) -> str:
    usable = [r for r in rows if r["demo_status"] == "CONVERGED"]
    ident = [r for r in usable if r["identifiable"]]
    within = [r for r in ident if r["relative_error"] <= TOLERANCE]
    verdict = "met" if ident and len(within) == len(ident) else "NOT met"
    lines = ["# Weight recovery from demonstrated paths (`bench/weight_fit.py`)", "",
             f"{machine.header(meta)} nstep {meta['nstep']}, demonstration noise "
             f"{meta['noise']} m per coordinate; grid start over b, then Adam (learning rate "
             f"{meta['learning_rate']}, cosine decay) on log b: {summ['steps']} steps in "
             f"{summ['wall_s']:.1f} s including compilation, {summ['skipped']} member-steps "
             "skipped (non-finite gradient); "
             f"mean squared profile distance {summ['loss_first']:.3g} -> {summ['loss_last']:.3g}"
             " m^2 (after the grid start). The fit compares leg profiles (horizontal offset "
             "from the leg's line against progress) and durations; identifiable: reproduced "
             "to 3 noise levels and 3 se(log b) within 5 %.", "",
             "| member | demo | b true | b start | b fitted | error | residual RMS m | "
             "d profile / d log b (RMS m) | se(log b) | identifiable |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['member']} | {r['demo_status']} | {r['b_true']:.3f} | "
                     f"{r['b_start']:.3f} | {r['b_fit']:.3f} | "
                     f"{100 * r['relative_error']:.2f} % | {r['residual_m']:.3g} | "
                     f"{r['path_sensitivity_m']:.3g} | "
                     f"{r['standard_error']:.3g} | {'yes' if r['identifiable'] else 'no'} |")
    lines += ["", f"Target (issue 17): b / a within {100 * TOLERANCE:g} % where the path is "
              f"sensitive to it: {len(within)} of {len(ident)} identifiable members "
              f"({len(usable) - len(ident)} not identifiable, {len(rows) - len(usable)} "
              f"demonstrations not converged), **{verdict}**.", ""]
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=20)
    parser.add_argument("--nstep", type=int, default=25)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--learning-rate", type=float, default=0.1)
    parser.add_argument("--noise", type=float, default=1e-3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    meta = dict(machine.describe("weight_fit.py", argv), nstep=args.nstep,
                learning_rate=args.learning_rate, noise=args.noise)
    rows, summ = run(args.count, args.nstep, args.steps, args.learning_rate, args.noise,
                     args.seed)
    text = markdown(rows, summ, meta)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "weight_fit.json").write_text(json.dumps(dict(meta=meta, summary=summ,
                                                              rows=rows), indent=1))
    (args.out / "weight_fit.md").write_text(text)


if __name__ == "__main__":
    main()
