"""``jaxavoid scan CLOUD --out room.toml --figure room.png``: a point cloud to a room file."""

from __future__ import annotations

import argparse

import numpy as np

from .common import Spinner, Subparsers, add_cache_options, setup_jax, write_or_fallback


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "scan", help="fit a room file (prisms) to a point cloud (PLY, PCD, XYZ)",
        description="Levels a point cloud (floor at z = 0, z up, walls along x/y), finds the "
                    "ceiling, walls and objects and writes them as axis-aligned prisms.")
    p.add_argument("cloud", help="point cloud file (.ply, .pcd, .xyz)")
    p.add_argument("--out", help="room file (TOML) to write")
    p.add_argument("--figure", help="PNG of the levelled cloud and the fitted prisms")
    p.add_argument("--sensor", choices=("auto", "tls", "camera"), default="auto",
                   help="settings preset: laser scanner, depth camera frame, or auto (camera "
                        "for organized PCD files)")
    p.add_argument("--up", help="rough up direction in the file: z, -y (camera), ... or auto")
    p.add_argument("--h-max", type=float, help="top of the flight band, m (default: ceiling - "
                                               "clearance; needed when no ceiling is seen)")
    p.add_argument("--clearance", type=float, help="clearance written to the room, m (0.3)")
    p.add_argument("--voxel", type=float, help="downsampling voxel, m")
    p.add_argument("--walls-only", action="store_true",
                   help="room model of floor, ceiling and walls only (no object prisms)")
    add_cache_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..output.files import check_file
    from ..scan import ScanParams, is_organized, scan_to_room
    from ..world.scenario import save_room

    for option, value in (("--out", args.out), ("--figure", args.figure)):  # before the work
        if value:
            check_file(value, option)
    setup_jax(args)
    camera = args.sensor == "camera" or (args.sensor == "auto" and is_organized(args.cloud))
    params = ScanParams.depth_camera() if camera else ScanParams()
    given = (("up", args.up), ("h_max", args.h_max), ("clearance", args.clearance),
             ("voxel", args.voxel))
    overrides = {k: v for k, v in given if v is not None}
    if args.walls_only:
        overrides["objects"] = False
    with Spinner(f"fitting a room to {args.cloud}"):
        result = scan_to_room(args.cloud, params, **overrides)
    room = result.room
    n_obj = len(room.prisms) - result.n_walls
    ceiling = "none seen" if result.ceiling is None else f"{result.ceiling:.3f} m"
    print(f"{args.cloud}: {result.points.shape[0]} points after downsampling; up in the file "
          f"{np.round(result.up, 3).tolist()}")
    print(f"ceiling {ceiling}, h_max {room.h_max:.3f} m, {result.n_walls} walls, {n_obj} objects "
          f"({sum(result.timings.values()):.2f} s)")
    for prism in room.prisms:
        size = ", ".join(f"{2 * h:.2f}" for h in prism.half)
        centre = ", ".join(f"{c:.2f}" for c in prism.center)
        print(f"  {prism.name:16s} centre ({centre})  size ({size})")
    rows = "\n".join("  " + " ".join(f"{v: .6f}" for v in row) for row in result.transform)
    header = (f"Fitted by `jaxavoid scan` from {args.cloud}.\n"
              f"Room frame -> scan frame (4x4, p_scan = T @ p_room):\n{rows}")
    code = 0
    for option, value in (("--out", args.out), ("--figure", args.figure)):
        if not value:
            continue
        target = Path(value)

        def write(directory, target=target, option=option):
            path = Path(directory) / target.name if directory is not None else target
            if option == "--out":
                save_room(room, path, header=header)
            else:
                from ..scan.figure import plot_scan

                plot_scan(result, path)
            return {option: path}

        # the fall-back keeps the file name, in a fresh temporary directory
        paths, c = write_or_fallback("scan", None, write)
        code = code or c
        print(f"wrote {paths[option]}")
    return code
