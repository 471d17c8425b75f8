"""``jaxavoid sweep SCENARIO --a 0:10:11 --b 0:10:11 --out DIR``: a parametric study of (a, b)."""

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

FAILED_SHOWN = 20  # failed cells listed by name in the summary


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help="solve a scenario for a grid of cost weights (a, b) in parallel",
        description="Solves the scenario's avoidance leg for every (a, b) of the grid (or the "
                    "element-wise pairs with --pairs) in one batch and writes sweep.csv, "
                    "sweep.npz and heat maps of tf and lateral deviation. Values: "
                    "start:stop:count (inclusive), v1,v2,... or one value.")
    p.add_argument("scenario", help="scenario file (TOML) or the name of a shipped one")
    p.add_argument("--a", default="1", help="time weights a, 1/s^2 (default 1)")
    p.add_argument("--b", default="0:10:11", help="deviation weights b, 1/m^2 (default 0:10:11)")
    p.add_argument("--pairs", action="store_true", help="pair a and b element-wise, not a grid")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--no-figures", action="store_true", help="skip the heat maps")
    add_batch_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..batch.weight_sweep import failed_cells, parse_values, save_sweep, sweep
    from ..output.files import check_dir
    from ..world.scenario import load_scenario

    a, b = parse_values(args.a), parse_values(args.b)
    out = check_dir(args.out, "--out")  # before the work
    setup_jax(args)
    scenario = load_scenario(args.scenario)
    n = len(a) * len(b) if not args.pairs else max(len(a), len(b))
    bar = BatchProgress(n, "sweep", enabled=not args.no_progress)
    try:
        result = sweep(scenario, a, b, grid=not args.pairs, nstep=args.nstep, dtype=args.dtype,
                       policy=policy_from(args), devices=args.devices, progress=bar)
    finally:
        bar.close()

    def write(directory):
        paths = save_sweep(result, directory)
        if not args.no_figures and not args.pairs:
            from ..batch.plots import save_sweep_figures

            paths.update(save_sweep_figures(result, directory))
        return paths

    paths, code = write_or_fallback("sweep", out, write)
    t = result.table
    ok = t["converged"]
    st = result.batch.stats
    print(f"{scenario.name}: {ok.sum()}/{ok.size} converged in {st.wall_s:.1f} s "
          f"({st.calls} calls, lane efficiency {st.efficiency:.0%})")
    if ok.any():
        dev = t["max_lateral_deviation"]
        print(f"  tf {np.nanmin(t['tf']):.3f}..{np.nanmax(t['tf']):.3f} s, max lateral deviation "
              f"{np.nanmin(dev):.3f}..{np.nanmax(dev):.3f} m")
    failed = failed_cells(result)
    if failed:
        shown = ", ".join(f"(a={c['a']:g}, b={c['b']:g}) {c['status']}"
                          for c in failed[:FAILED_SHOWN])
        more = f", and {len(failed) - FAILED_SHOWN} more (see sweep.csv)" \
            if len(failed) > FAILED_SHOWN else ""
        print(f"  not converged: {shown}{more}")
    for kind, path in paths.items():
        print(f"  {kind}: {path}")
    return code or (0 if ok.all() else 1)
