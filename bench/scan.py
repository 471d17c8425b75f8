"""Benchmark: seconds to turn a 1-million-point scan into a room (target: under 10 s).

    .venv/bin/python bench/scan.py [--repeat 3] [--out bench/results/scan.md]

Clouds: synthetic TLS of scenarios/rooms/mti.toml (six stations, 0.55 deg steps: about 1.07 M
points) and a synthetic mobile scan of hall.toml cut to 1.0 M points, each written to a PLY
file and fitted from that file (read included); plus the two real 307 k-point depth-camera
frames when ../shared/data/real exists, and route planning in the scenario rooms.
Not a test: timings depend on the machine (report its core count with the numbers).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scenarios" / "scans"))

import make_scans  # noqa: E402

from jaxavoid.scan import scan_to_room, write_cloud  # noqa: E402
from jaxavoid.world.route import plan_route  # noqa: E402
from jaxavoid.world.scenario import load_room  # noqa: E402

REAL = ROOT.parent / "shared" / "data" / "real"


def _time_scan(path, repeat, **kw):
    runs, result = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        result = scan_to_room(path, **kw)
        runs.append(time.perf_counter() - t)
    return statistics.median(runs), min(runs), result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "scan.md"))
    args = parser.parse_args(argv)

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        clouds = {"mti TLS": make_scans.mti_tls(step_deg=0.55).points,
                  "hall MLS": make_scans.hall_mls().points[:1_000_000]}
        for name, pts in clouds.items():
            path = Path(tmp) / f"{name.replace(' ', '_')}.ply"
            write_cloud(pts, path)
            med, best, res = _time_scan(path, args.repeat)
            rows.append((name, len(pts), med, best, res))
            print(f"{name}: {len(pts)} points, median {med:.2f} s, best {best:.2f} s")
    for name, kw in (("office1.pcd", {"h_max": 2.5}),
                     ("five_people.pcd", {"h_max": 2.5, "objects": False})):
        if (REAL / name).is_file():
            med, best, res = _time_scan(REAL / name, args.repeat, **kw)
            rows.append((f"real {name}", 307200, med, best, res))
            print(f"{name}: median {med:.2f} s")

    routes = []
    for room_file, a, b in (("hall.toml", (1.0, 1.4, 1.2), (23.0, 11.0, 1.2)),
                            ("hall.toml", (8.6, 1.8, 0.4), (13.4, 10.2, 2.2)),
                            ("mti.toml", (10.0, 10.0, 1.4), (15.0, 6.0, 1.4)),
                            ("mti.toml", (5.0, 0.6, 1.0), (27.0, 16.0, 3.0))):
        room = load_room(ROOT / "scenarios" / "rooms" / room_file)
        for voxel in (0.2, 0.15, 0.1):
            t = time.perf_counter()
            r = plan_route(room, a, b, voxel=voxel)
            routes.append((room_file, voxel, time.perf_counter() - t, r))

    lines = [
        "# Scan to room: timings",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        f"(shared; load average {os.getloadavg()[0]:.1f} at the end of the run), Python "
        f"{platform.python_version()}. `bench/scan.py`, median of {args.repeat} runs; read "
        "from file included. Target: under 10 s for 1 M points.",
        "",
        "| cloud | points | median s | best s | read | downsample | normals | level | "
        "ceiling | walls | objects | walls / objects found |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for name, n, med, best, res in rows:
        t = res.timings
        steps = " | ".join(f"{t[k]:.2f}" for k in ("read", "downsample", "normals", "level",
                                                   "ceiling", "walls", "objects"))
        found = f"{res.n_walls} / {len(res.room.prisms) - res.n_walls}"
        lines.append(f"| {name} | {n:,} | {med:.2f} | {best:.2f} | {steps} | {found} |")
    lines += ["", "Step columns: seconds of the last run.", "",
              "# Route planning", "",
              "`plan_route` (A* weight 1.05, then line-of-sight pruning), lattice built each call.",
              "",
              "| room | start -> goal (m) | voxel m | seconds | waypoints | length m | "
              "lattice path m |",
              "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for room_file, voxel, sec, r in routes:
        ends = " -> ".join("(" + ", ".join(f"{v:g}" for v in w) + ")"
                           for w in (r.waypoints[0], r.waypoints[-1]))
        lines.append(f"| {room_file} | {ends} | {voxel} | {sec:.2f} | {len(r.waypoints)} | "
                     f"{r.length:.2f} | {r.grid_length:.2f} |")
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
