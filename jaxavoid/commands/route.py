"""``jaxavoid route ROOM --start x,y,z --goal x,y,z``: waypoints and leg times through a room."""

from __future__ import annotations

import argparse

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
        "route", help="plan waypoints between two points of a room (A* + line of sight)",
        description="Voxelizes the room with the UAV clearance, runs 3D A* within the flight "
                    "band 0..h_max and prunes the path to waypoints in line of sight.")
    p.add_argument("room", help="room file (TOML)")
    p.add_argument("--start", required=True, type=point_argument, help="x,y,z in metres")
    p.add_argument("--goal", required=True, type=point_argument, help="x,y,z in metres")
    p.add_argument("--voxel", type=float, default=0.15, help="lattice spacing, m (0.15)")
    p.add_argument("--speed", type=float, default=1.0, help="cruise speed, m/s (1.0)")
    p.add_argument("--out", help="write the route as a TOML [route] table")
    p.add_argument("--ignore-unknown", action="store_true",
                   help='treat kind = "unknown" prisms (space no scanner ray passed through) as '
                        "free; by default they are obstacles")
    add_cache_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..output.files import check_file, write_text
    from ..world.route import plan_route
    from ..world.scenario import load_room

    if args.out:
        check_file(args.out, "--out")  # before the work
    setup_jax(args)
    room = load_room(args.room)
    if args.ignore_unknown:
        room = room.without_unknown()
    with Spinner("planning the route (voxel A*)"):
        route = plan_route(room, args.start, args.goal, voxel=args.voxel, speed=args.speed)
    print(f"{len(route.waypoints)} waypoints, {route.length:.2f} m, {route.total_time:.2f} s at "
          f"{route.speed:g} m/s (lattice path {route.grid_length:.2f} m)")
    t = 0.0
    for i, w in enumerate(route.waypoints):
        leg = f"  leg {route.leg_times[i - 1]:7.2f} s" if i else ""
        print(f"  {i:3d}  ({w[0]:8.3f}, {w[1]:8.3f}, {w[2]:6.3f})  t = {t:7.2f} s{leg}")
        if i < len(route.leg_times):
            t += route.leg_times[i]
    if not args.out:
        return 0
    text = route.to_toml(f"Planned by `jaxavoid route` in {args.room}.")

    def write(directory):
        path = Path(args.out) if directory is None else Path(directory) / Path(args.out).name
        return {"route": write_text(path, text)}

    paths, code = write_or_fallback("route", None, write)
    print(f"wrote {paths['route']}")
    return code
