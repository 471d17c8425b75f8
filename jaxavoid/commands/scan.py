"""``jaxavoid scan CLOUD --out room.toml --figure room.png``: a point cloud to a room file."""

from __future__ import annotations

import argparse

import numpy as np

from .common import (
    Spinner,
    Subparsers,
    add_cache_options,
    point_argument,
    setup_jax,
    write_or_fallback,
)


def register(subparsers: Subparsers) -> None:
    p = subparsers.add_parser(
        "scan", help="fit a room file (prisms) to a scan (E57, LAS/LAZ, PLY, PCD, XYZ) or an "
                     "IFC building model",
        description="Levels a point cloud (floor at z = 0, z up, walls along x/y), finds the "
                    "ceiling, walls and objects and writes them as axis-aligned prisms. With "
                    "the sensor positions (stored in E57 files and camera frames, or given by "
                    "--origin) the space no ray passed through becomes 'unknown' prisms, "
                    "which the planner avoids. An IFC model's storey becomes prisms directly.")
    p.add_argument("cloud", help="scan (.e57, .las, .laz, .ply, .pcd, .xyz) or IFC model (.ifc)")
    p.add_argument("--origin", type=point_argument,
                   help="sensor position x,y,z in the file's frame, m (for clouds that do not "
                        "store it; needed to model unseen space)")
    p.add_argument("--storey", help="IFC storey name (default: the lowest storey with walls)")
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


def _fit_ifc(args: argparse.Namespace):
    """``(room, header, None)`` of an IFC model's storey."""
    from ..building import ifc_to_room

    with Spinner(f"reading the building model {args.cloud}"):
        model = ifc_to_room(args.cloud, storey=args.storey, h_max=args.h_max,
                            clearance=0.3 if args.clearance is None else args.clearance)
    print(f"{args.cloud}: storey {model.storey!r} at {model.elevation:.3f} m, walls turned by "
          f"{np.rad2deg(model.yaw):.2f} deg; {len(model.room.prisms)} prisms from "
          f"{len(model.elements)} elements, {len(model.skipped)} elements skipped")
    return model.room, f"Built by `jaxavoid scan` from the IFC model {args.cloud}, storey " \
                       f"{model.storey!r}.", None


def _fit_cloud(args: argparse.Namespace):
    """``(room, header, ScanResult)`` of a point cloud."""
    from ..scan import ScanParams, is_organized, scan_to_room

    camera = args.sensor == "camera" or (args.sensor == "auto" and is_organized(args.cloud))
    params = ScanParams.depth_camera() if camera else ScanParams()
    given = (("up", args.up), ("h_max", args.h_max), ("clearance", args.clearance),
             ("voxel", args.voxel))
    overrides = {k: v for k, v in given if v is not None}
    if args.walls_only:
        overrides["objects"] = False
    with Spinner(f"fitting a room to {args.cloud}"):
        result = scan_to_room(args.cloud, params, origin=args.origin, **overrides)
    room = result.room
    kinds = [q.kind for q in room.prisms]
    ceiling = "none seen" if result.ceiling is None else f"{result.ceiling:.3f} m"
    print(f"{args.cloud}: {result.points.shape[0]} points after downsampling; up in the file "
          f"{np.round(result.up, 3).tolist()}")
    print(f"ceiling {ceiling}, h_max {room.h_max:.3f} m, {kinds.count('wall')} walls, "
          f"{kinds.count('object')} objects, {kinds.count('unknown')} unknown "
          f"({sum(result.timings.values()):.2f} s)")
    if result.occupancy is None:
        print("warning: the sensor positions are not known, so space the scanner never saw is "
              "NOT modelled and may be called free (and a cloud not stored z-up may be levelled "
              "upside down); give --origin x,y,z (or a file that stores them, such as E57)")
    rows = "\n".join("  " + " ".join(f"{v: .6f}" for v in row) for row in result.transform)
    header = (f"Fitted by `jaxavoid scan` from {args.cloud}.\n"
              f"Room frame -> scan frame (4x4, p_scan = T @ p_room):\n{rows}")
    return room, header, result


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..output.files import check_file
    from ..world.scenario import save_room

    for option, value in (("--out", args.out), ("--figure", args.figure)):  # before the work
        if value:
            check_file(value, option)
    setup_jax(args)
    ifc = Path(args.cloud).suffix.lower() == ".ifc"
    room, header, result = (_fit_ifc if ifc else _fit_cloud)(args)
    for prism in room.prisms:
        size = ", ".join(f"{2 * h:.2f}" for h in prism.half)
        centre = ", ".join(f"{c:.2f}" for c in prism.center)
        fill = "" if prism.fill is None else f"  fill {prism.fill:.2f}"
        print(f"  {prism.name:24s} {prism.kind:9s} centre ({centre})  size ({size}){fill}")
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
                from ..scan.model_figure import plot_room_model

                plot_room_model(room, path, title=Path(args.cloud).name,
                                **({} if result is None else dict(
                                    occupancy=result.occupancy, points=result.points,
                                    origins=result.origins)))
            return {option: path}

        # the fall-back keeps the file name, in a fresh temporary directory
        paths, c = write_or_fallback("scan", None, write)
        code = code or c
        print(f"wrote {paths[option]}")
    return code
