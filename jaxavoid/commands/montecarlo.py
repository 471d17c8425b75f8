"""``jaxavoid montecarlo SCENARIO --draws 10000 --sigma 0.05 --out DIR``: collision probability."""

from __future__ import annotations

import argparse

from .common import (
    BatchProgress,
    Subparsers,
    add_batch_options,
    policy_from,
    setup_jax,
    write_or_fallback,
)


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "montecarlo", help="collision probability under sensor noise (seeded Monte Carlo)",
        description="For every sigma and inflation k: DRAWS seeded noisy sensor windows, track "
                    "fits, solves, and the plans scored against the obstacle's true motion. "
                    "Writes montecarlo_draws.csv, montecarlo_summary.csv, montecarlo.npz and "
                    "collision_probability.png. Values: start:stop:count, v1,v2,... or one.")
    p.add_argument("scenario", help="scenario file (TOML) or the name of a shipped one")
    p.add_argument("--draws", type=int, default=1000, help="draws per setting (1000)")
    p.add_argument("--sigma", default="0.05", help="sensor noise per axis, m (0.05)")
    p.add_argument("--inflation", default="1",
                   help="multiplier k of the prediction std (1, as the mission flies; 0 plans "
                        "on the fitted mean alone)")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument("--size-sd", type=float, default=0.0, help="relative radius perturbation")
    p.add_argument("--speed-sd", type=float, default=0.0, help="relative speed perturbation")
    p.add_argument("--delay-sd", type=float, default=0.0, help="start-time perturbation, s")
    p.add_argument("--safety", choices=("spec", "formula"), default="spec",
                   help="safety distance: the scenario's d_safety or the perception formula")
    p.add_argument("--ambiguity", action="store_true",
                   help="track fits predict an axis below the highest order with the next "
                        "order's covariance plus the two fits' disagreement")
    p.add_argument("--ci", choices=("wilson", "clopper-pearson"), default="wilson",
                   help="confidence interval (95 %%)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--no-figures", action="store_true", help="skip the figure")
    add_batch_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..batch.monte_carlo import collision_curve, save_montecarlo
    from ..batch.weight_sweep import parse_values
    from ..output.files import check_dir
    from ..world.scenario import load_scenario

    sigma, inflation = parse_values(args.sigma), parse_values(args.inflation)
    out = check_dir(args.out, "--out")  # before the work
    setup_jax(args)
    scenario = load_scenario(args.scenario)
    bar = BatchProgress(args.draws * len(sigma) * len(inflation), "montecarlo",
                        enabled=not args.no_progress)
    try:
        result = collision_curve(
            scenario, sigma, inflation, args.draws, seed=args.seed, nstep=args.nstep,
            size_sd=args.size_sd, speed_sd=args.speed_sd, delay_sd=args.delay_sd,
            safety=args.safety, ci=args.ci, policy=policy_from(args), devices=args.devices,
            progress=bar, dtype=args.dtype, fit_ambiguity=args.ambiguity,
        )
    finally:
        bar.close()

    def write(directory):
        paths = save_montecarlo(result, directory)
        if not args.no_figures:
            from ..batch.plots import collision_plot

            paths["figure"] = Path(directory) / "collision_probability.png"
            collision_plot(result.summary, paths["figure"])
        return paths

    paths, code = write_or_fallback("montecarlo", out, write)
    s = result.summary
    st = result.stats
    print(f"{scenario.name}: {len(result.draws['draw'])} solves in {st.wall_s:.1f} s "
          f"({st.calls} calls, lane efficiency {st.efficiency:.0%})")
    print("  sigma (m)    k   converged  P(violation) [95% CI]      P(collision) [95% CI]")
    for g in range(len(s["sigma"])):
        v = (s["p_violation"][g], s["p_violation_lo"][g], s["p_violation_hi"][g])
        c = (s["p_collision"][g], s["p_collision_lo"][g], s["p_collision_hi"][g])
        print(f"  {s['sigma'][g]:9.3f} {s['inflation'][g]:4.1f} "
              f"{s['n_converged'][g]:6d}/{s['n'][g]:<6d}"
              f" {v[0]:.4f} [{v[1]:.4f}, {v[2]:.4f}]   {c[0]:.4f} [{c[1]:.4f}, {c[2]:.4f}]")
    for kind, path in paths.items():
        print(f"  {kind}: {path}")
    return code
