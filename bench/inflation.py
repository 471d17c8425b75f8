"""Gradient-based tuning of the safety inflation k (issue 17, item 4): the smallest k whose
smooth surrogate of the Monte Carlo violation probability meets a target, checked by the plain
Monte Carlo on fresh draws, and the figure of P(violation) against k with the chosen point.

``jaxavoid.derivatives.tune_inflation`` on ``hall_perpendicular`` (a person crossing the leg)
with sensor noise ``--sigma`` and an uncertain walker (speed and start time perturbed); then
``collision_curve`` over a grid of k on other fresh draws for the figure. Reported: the Newton
evaluations (k, surrogate, slope, and the hard-indicator fraction on the same draws), the
chosen k, the check with its 95 % interval, and the wall times.

    python bench/inflation.py            # bench/results/inflation.{md,json,png}
    python bench/inflation.py --draws 64 --check-draws 200 --curve-draws 100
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
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import numpy as np  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
PERTURBATION = dict(speed_sd=0.1, delay_sd=0.1)


def main(argv=None):
    from jaxavoid import batch
    from jaxavoid.derivatives import inflation_plot, tune_inflation

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="hall_perpendicular")
    parser.add_argument("--target", type=float, default=0.05)
    parser.add_argument("--sigma", type=float, default=0.1)
    parser.add_argument("--nstep", type=int, default=25)
    parser.add_argument("--draws", type=int, default=256)
    parser.add_argument("--check-draws", type=int, default=1000)
    parser.add_argument("--curve-draws", type=int, default=400)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    meta = dict(machine.describe("inflation.py", argv), perturbation=PERTURBATION,
                **{k: v for k, v in vars(args).items() if k != "out"})
    t0 = time.perf_counter()
    tuning = tune_inflation(args.scenario, args.target, sigma=args.sigma, draws=args.draws,
                            check_draws=args.check_draws, nstep=args.nstep, **PERTURBATION)
    tune_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ks = np.round(np.arange(0.0, 4.01, 0.5), 2)
    curve = batch.collision_curve(args.scenario, [args.sigma], ks, args.curve_draws, seed=2,
                                  nstep=args.nstep, **PERTURBATION).summary
    curve_s = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    inflation_plot(tuning, curve, args.out / "inflation.png")
    h, c = tuning.history, tuning.check
    lines = ["# Tuning the safety inflation k (`bench/inflation.py`)", "",
             f"{machine.header(meta)} Scenario {args.scenario}, sensor noise {args.sigma} m, "
             f"walker speed sd {PERTURBATION['speed_sd']:g} (relative), start delay sd "
             f"{PERTURBATION['delay_sd']:g} s, nstep {args.nstep}; target P(violation) <= "
             f"{args.target:g}.", "",
             f"Surrogate: {args.draws} draws, logistic scale {100 * tuning.scale:.2f} cm; "
             f"{len(h['k'])} evaluations in {tune_s:.1f} s including compilation and the "
             f"check.", "",
             "| evaluation | k | P~ (surrogate) | dP~/dk | empirical fraction | converged |",
             "|---:|---:|---:|---:|---:|---:|"]
    for i in range(len(h["k"])):
        lines.append(f"| {i} | {h['k'][i]:.4f} | {h['p_surrogate'][i]:.4f} | "
                     f"{h['dp_dk'][i]:.4f} | {h['p_empirical'][i]:.4f} | "
                     f"{h['n_converged'][i]} |")
    verdict = "meets" if tuning.meets_target else "does NOT meet"
    lines += ["", f"Chosen k = **{tuning.k:.3f}** (reachable: {tuning.reachable}). Plain Monte "
              f"Carlo at that k on {c['draws']} fresh draws: {int(c['n_violation'])} violations "
              f"in {int(c['n_converged'])} converged plans, P = {c['p_violation']:.4f} "
              f"[{c['p_violation_lo']:.4f}, {c['p_violation_hi']:.4f}] (95 % Wilson): it "
              f"**{verdict}** the target.", "",
              f"Figure `inflation.png`: the plain Monte Carlo over k in {ks.tolist()} on "
              f"{args.curve_draws} other fresh draws per k ({curve_s:.1f} s).", "",
              "| k | P(violation) | 95 % CI | converged |", "|---:|---:|---|---:|"]
    for i in range(len(curve["inflation"])):
        lines.append(f"| {curve['inflation'][i]:g} | {curve['p_violation'][i]:.4f} | "
                     f"[{curve['p_violation_lo'][i]:.4f}, {curve['p_violation_hi'][i]:.4f}] | "
                     f"{curve['n_converged'][i]} |")
    text = "\n".join(lines) + "\n"
    print(text)
    record = dict(meta=meta, k=tuning.k, scale=tuning.scale, reachable=tuning.reachable,
                  check=c, history={k: np.asarray(v).tolist() for k, v in h.items()},
                  curve={k: np.asarray(v).tolist() for k, v in curve.items()},
                  tune_s=tune_s, curve_s=curve_s)
    (args.out / "inflation.json").write_text(json.dumps(record, indent=1))
    (args.out / "inflation.md").write_text(text)


if __name__ == "__main__":
    main()
