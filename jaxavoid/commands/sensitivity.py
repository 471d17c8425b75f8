"""``jaxavoid sensitivity SCENARIO``: derivatives of the avoidance solve against every input."""

from __future__ import annotations

import argparse

from .common import Spinner, Subparsers, add_cache_options, setup_jax, write_or_fallback


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "sensitivity", help="derivatives of a scenario's plan against every input, with units",
        description="Solves the scenario's avoidance leg and differentiates its outputs "
                    "against every input (weights, limits, leg, obstacle tracks and safety "
                    "distances, prisms, height band) by the implicit function theorem. Prints "
                    "the largest effects per output (derivative times the input's value).")
    p.add_argument("scenario", help="scenario file (TOML) or the name of a shipped one")
    p.add_argument("--nstep", type=int, default=50, help="collocation points (50)")
    p.add_argument("--a", type=float, default=None, help="time weight a, 1/s^2 (scenario's)")
    p.add_argument("--b", type=float, default=None, help="deviation weight b, 1/m^2 (scenario's)")
    p.add_argument("--outputs", default=None,
                   help="comma-separated outputs: tf, objective, min_obstacle_clearance, "
                        "min_prism_clearance, max_lateral_deviation (default: all but "
                        "min_prism_clearance)")
    p.add_argument("--top", type=int, default=10, help="rows shown per output (10)")
    p.add_argument("--out", help="directory for sensitivity.md and sensitivity.csv")
    add_cache_options(p)
    p.set_defaults(func=run)


def _csv(report) -> str:
    import csv
    import io

    buf = io.StringIO()
    keys = ["output", "input", "value", "input_unit", "derivative", "unit", "effect"]
    writer = csv.DictWriter(buf, keys, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(report.rows)
    return buf.getvalue()


def run(args: argparse.Namespace) -> int:
    from ..derivatives.sensitivity import DEFAULT_OUTPUTS, sensitivity
    from ..output.files import check_dir, write_text
    from ..solver import Status
    from ..world.scenario import load_scenario

    out = check_dir(args.out, "--out") if args.out else None  # before the work
    setup_jax(args)
    scenario = load_scenario(args.scenario)
    outputs = DEFAULT_OUTPUTS if args.outputs is None else tuple(
        name.strip() for name in args.outputs.split(",") if name.strip())
    with Spinner("solving and differentiating (the first run compiles for a minute)"):
        report = sensitivity(scenario.problem(a=args.a, b=args.b), scenario.config(args.nstep),
                             outputs=outputs)
    text = f"# Sensitivity of {scenario.name} (nstep {args.nstep})\n\n" + report.markdown(
        args.top)
    print(text)
    code = 0
    if out is not None:
        def write(directory):
            return {"markdown": write_text(directory / "sensitivity.md", text),
                    "csv": write_text(directory / "sensitivity.csv", _csv(report))}

        paths, code = write_or_fallback("sensitivity", out, write)
        for kind, path in paths.items():
            print(f"  {kind}: {path}")
    return code or (0 if report.status == Status.CONVERGED else 1)
