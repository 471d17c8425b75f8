"""``jaxavoid sweep SCENARIO --a 0:10:11 --b 0:10:11 --out DIR``: a parametric study of (a, b)."""

from __future__ import annotations

import argparse


def add_batch_options(p: argparse.ArgumentParser) -> None:
    """Options shared by the batch commands (lanes, slices, devices, progress)."""
    p.add_argument("--nstep", type=int, default=50, help="collocation points (50)")
    p.add_argument("--chunk", type=int, default=64,
                   help="lanes solved side by side; bounds the memory of one call (64)")
    p.add_argument("--slice", type=int, default=25, dest="slice_iters",
                   help="iterations per call before finished lanes are refilled (25)")
    p.add_argument("--max-iter", type=int, default=None,
                   help="total iteration budget per member (the solver's max_iter)")
    p.add_argument("--devices", type=int, default=None,
                   help="local devices to shard over (default: all)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64",
                   help="floating dtype of the solve (float64)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def setup_jax(args) -> None:
    """Enables 64-bit JAX for float64 solves (before any array is created)."""
    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)


def policy_from(args):
    from ..batch.lanes import IterationPolicy

    return IterationPolicy(chunk_size=args.chunk, slice_iters=args.slice_iters,
                           max_iter=args.max_iter)


def register(subparsers) -> None:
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

    from ..batch.weight_sweep import parse_values, save_sweep, sweep
    from ..world.scenario import load_scenario

    setup_jax(args)
    scenario = load_scenario(args.scenario)
    a, b = parse_values(args.a), parse_values(args.b)
    result = sweep(scenario, a, b, grid=not args.pairs, nstep=args.nstep, dtype=args.dtype,
                   policy=policy_from(args), devices=args.devices,
                   progress=not args.no_progress)
    paths = save_sweep(result, args.out)
    if not args.no_figures and not args.pairs:
        from ..batch.plots import save_sweep_figures

        paths.update(save_sweep_figures(result, args.out))
    t = result.table
    ok = t["converged"]
    st = result.batch.stats
    print(f"{scenario.name}: {ok.sum()}/{ok.size} converged in {st.wall_s:.1f} s "
          f"({st.calls} calls, lane efficiency {st.efficiency:.0%})")
    if ok.any():
        dev = t["max_lateral_deviation"]
        print(f"  tf {np.nanmin(t['tf']):.3f}..{np.nanmax(t['tf']):.3f} s, max lateral deviation "
              f"{np.nanmin(dev):.3f}..{np.nanmax(dev):.3f} m")
    for kind, path in paths.items():
        print(f"  {kind}: {path}")
    return 0 if ok.all() else 1
