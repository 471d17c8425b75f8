"""``jaxavoid fit-weights PATHS.csv --scenario S``: the cost weights that reproduce flown paths."""

from __future__ import annotations

import argparse
import json

from .common import Spinner, Subparsers, add_cache_options, setup_jax, write_or_fallback


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "fit-weights", help="fit the deviation weight b / a to flown or demonstrated paths",
        description="Reads flown paths (CSV with t_s, x_m, y_m, z_m as 'jaxavoid run' exports "
                    "them; an optional 'flight' column separates flights), keeps the part "
                    "that flies the scenario's avoidance leg, and fits b (relative to the "
                    "scenario's a) so that the planner reproduces them: a grid start, then "
                    "Adam on log b with the implicit gradients of the solve. Reports whether "
                    "each flight identifies b.")
    p.add_argument("paths", nargs="+", help="CSV files of flown paths")
    p.add_argument("--scenario", required=True,
                   help="scenario file (TOML) or the name of a shipped one")
    p.add_argument("--nstep", type=int, default=25, help="collocation points (25)")
    p.add_argument("--a", type=float, default=None, help="time weight a, 1/s^2 (scenario's)")
    p.add_argument("--separate", action="store_true",
                   help="one b per flight instead of one for all")
    p.add_argument("--fit-margin", action="store_true",
                   help="also fit a safety margin added to every obstacle's d_safety (m)")
    p.add_argument("--steps", type=int, default=60, help="Adam steps (60)")
    p.add_argument("--noise", type=float, default=1e-3,
                   help="the paths' noise per coordinate, m, for identifiability (0.001)")
    p.add_argument("--tolerance", type=float, default=0.05,
                   help="relative accuracy of b asked for identifiability (0.05)")
    p.add_argument("--out", help="directory for fit_weights.md and fit_weights.json")
    add_cache_options(p)
    p.set_defaults(func=run)


def _demonstrations(args: argparse.Namespace, scenario, config):
    import jax
    import jax.numpy as jnp

    from ..derivatives.demonstrations import leg_flight, read_flights
    from ..derivatives.inverse import resample_path

    problem = scenario.problem(a=args.a)
    flights = []
    for file in args.paths:
        for flight in read_flights(file):
            flights.append(leg_flight(flight, scenario.start, scenario.end, source=file))
    paths = [resample_path(f.points, f.times, config.nstep) for f in flights]
    problems = jax.tree.map(lambda v: jnp.stack([v] * len(flights)), problem)
    return flights, problems, jnp.asarray(paths), [f.times[-1] for f in flights]


def _markdown(scenario, args, flights, fit, problem_a: float) -> str:
    import numpy as np

    b = np.broadcast_to(fit.b, (len(flights),))
    margin = np.broadcast_to(fit.margin, (len(flights),))
    lines = [f"# Weights fitted to {len(flights)} flight(s) of {scenario.name} "
             f"(nstep {args.nstep})", "",
             f"a = {problem_a:g} 1/s^2 (held); {'one b per flight' if args.separate else 'one b'}"
             f"; grid start, {args.steps} Adam steps; mean squared profile distance "
             f"{fit.loss[0]:.3g} -> {fit.loss[-1]:.3g} m^2; {fit.skipped} step(s) skipped. "
             "Profile: horizontal offset from the leg's line against progress; identifiable: "
             f"reproduced within 3 x {args.noise:g} m and b pinned to "
             f"{100 * args.tolerance:g} %.", "",
             "| flight | duration s | b 1/m^2 | b / a | margin m | residual RMS m | "
             "d profile / d log b (RMS m) | se(log b) | identifiable |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for i, flight in enumerate(flights):
        lines.append(f"| {flight.name} | {flight.times[-1]:.2f} | {b[i]:.4g} | "
                     f"{b[i] / problem_a:.4g} | {margin[i]:.3f} | {fit.residual[i]:.3g} | "
                     f"{fit.path_sensitivity[i]:.3g} | {fit.standard_error[i]:.3g} | "
                     f"{'yes' if fit.identifiable[i] else 'no'} |")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..derivatives.inverse import fit_weights
    from ..output.files import check_dir, write_text
    from ..world.scenario import load_scenario

    out = check_dir(args.out, "--out") if args.out else None  # before the work
    setup_jax(args)
    scenario = load_scenario(args.scenario)
    config = scenario.config(args.nstep)
    flights, problems, paths, durations = _demonstrations(args, scenario, config)
    with Spinner("fitting (the first run compiles for a few minutes)"):
        fit = fit_weights(problems, paths, config, durations=durations,
                          shared=not args.separate,
                          fit_margin=args.fit_margin, steps=args.steps, noise=args.noise,
                          tolerance=args.tolerance)
    a = float(problems.weights.a[0])
    text = _markdown(scenario, args, flights, fit, a)
    print(text)
    code = 0
    if out is not None:
        record = dict(scenario=scenario.name, nstep=args.nstep, a=a, b=fit.b.tolist(),
                      margin=fit.margin.tolist(), loss=fit.loss.tolist(), skipped=fit.skipped,
                      flights=[f.name for f in flights], residual=fit.residual.tolist(),
                      reproduced=fit.reproduced.tolist(),
                      path_sensitivity=fit.path_sensitivity.tolist(),
                      standard_error=[v if np.isfinite(v) else None
                                      for v in fit.standard_error.tolist()],
                      identifiable=fit.identifiable.tolist())

        def write(directory):
            return {"markdown": write_text(directory / "fit_weights.md", text),
                    "json": write_text(directory / "fit_weights.json",
                                       json.dumps(record, indent=1) + "\n")}

        paths_written, code = write_or_fallback("fit-weights", out, write)
        for kind, path in paths_written.items():
            print(f"  {kind}: {path}")
    return code or (0 if np.isfinite(fit.loss[-1]) else 1)
