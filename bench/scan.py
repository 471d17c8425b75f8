"""Benchmark: seconds to turn a 1-million-point scan into a room (target: under 10 s), and
how well the room model covers what the scanner could not see.

    .venv/bin/python bench/scan.py [--repeat 3] [--out bench/results/scan.md]

Clouds: synthetic TLS of scenarios/rooms/mti.toml (six stations, 0.55 deg steps: about 1.07 M
points) and a synthetic mobile scan of hall.toml cut to 1.0 M points, each written to an E57
file of one scan per station and fitted from that file (read, and the free / occupied /
unknown classification of the stations' rays, included); the MTI cloud also as a PLY file
without origins (no unseen-space model); the two real 307 k-point depth-camera frames when
../shared/data/real exists; route planning in the scenario rooms. Occlusion: the warehouse
and school hall rooms scanned from one and two stations, each true box's share left outside
the prisms and the true free space the prisms cover.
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
import numpy as np  # noqa: E402

from jaxavoid.scan import Cloud, box_iou, coverage_report, scan_to_room, write_cloud  # noqa: E402
from jaxavoid.scan.e57 import write_e57  # noqa: E402
from jaxavoid.scan.synthetic import room_bounds, terrestrial_scan  # noqa: E402
from jaxavoid.world.route import plan_route  # noqa: E402
from jaxavoid.world.scenario import load_room  # noqa: E402

STEPS = ("read", "downsample", "normals", "level", "ceiling", "walls", "free space", "objects",
         "unknown")
OCCLUSION = (("warehouse", "one station", [[1.5, 2.0, 1.5]]),
             ("warehouse", "one station, in front of rack A", [[7.0, 2.0, 1.5]]),
             ("warehouse", "two stations", [[2.0, 2.0, 1.5], [14.0, 10.5, 1.5]]),
             ("school_hall", "one station", [[3.0, 3.0, 1.5]]),
             ("school_hall", "two stations", [[3.0, 3.0, 1.5], [11.0, 7.0, 1.5]]))
"""Occlusion cases: room file, label, TLS stations (m)."""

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
        mti, hall = make_scans.mti_tls(step_deg=0.55), make_scans.hall_mls()
        keep = slice(0, 1_000_000)
        clouds = {"mti TLS (E57)": mti.to_cloud(),
                  "hall MLS (E57)": Cloud(hall.points[keep], hall.station[keep], hall.stations),
                  "mti TLS (PLY, no origins)": mti.points}
        for name, cloud in clouds.items():
            if isinstance(cloud, Cloud):
                path = Path(tmp) / "cloud.e57"
                write_e57(cloud, path)
                n = len(cloud.points)
            else:
                path = Path(tmp) / "cloud.ply"
                write_cloud(cloud, path)
                n = len(cloud)
            med, best, res = _time_scan(path, args.repeat)
            rows.append((name, n, med, best, res))
            print(f"{name}: {n} points, median {med:.2f} s, best {best:.2f} s")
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
        "| cloud | points | median s | best s | " + " | ".join(STEPS)
        + " | walls / objects / unknown prisms |",
        "| --- | ---: | ---: | ---: | " + " | ".join("---:" for _ in STEPS) + " | --- |",
    ]
    for name, n, med, best, res in rows:
        t = res.timings
        steps = " | ".join(f"{t[k]:.2f}" if k in t else "-" for k in STEPS)
        kinds = [q.kind for q in res.room.prisms]
        found = " / ".join(str(kinds.count(k)) for k in ("wall", "object", "unknown"))
        lines.append(f"| {name} | {n:,} | {med:.2f} | {best:.2f} | {steps} | {found} |")
    lines += ["", "Step columns: seconds of the last run (`free space`: ray casting of one ray "
              "per voxel and station; `unknown`: the unknown prisms and fill ratios).", ""]
    lines += _occlusion_lines()
    lines += ["",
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


def _boxes(prisms):
    return [(np.subtract(p.center, p.half), np.add(p.center, p.half)) for p in prisms]


def _occlusion_lines() -> list[str]:
    """Table of the occlusion cases: coverage of the true boxes and of the free space."""
    lines = ["# Occluded scans: what the room model leaves out", "",
             "Synthetic TLS (0.4 deg steps, 3 mm range noise) of the rooms below, fitted with "
             "`ScanParams(voxel=0.08)`. *Outside* is the share of a true box (clipped to the "
             "modelled room: a scan models the room up to the edge of what it saw, and closes "
             "it there) left outside every prism (occupied or unknown): target at most 2 %. "
             "*Free covered* is the true free volume inside some prism: target at most 15 % "
             "with two stations. *IoU* is the best IoU of a wall or object prism with the "
             "box.", "",
             "| room | stations | points | seconds | worst outside | box (outside, IoU) | "
             "free covered | walls / objects / unknown |",
             "| --- | --- | ---: | ---: | ---: | --- | ---: | --- |"]
    for room_name, label, stations in OCCLUSION:
        truth = load_room(ROOT / "scenarios" / "rooms" / f"{room_name}.toml")
        scan = terrestrial_scan(truth, stations, step_deg=0.4, noise=0.003, seed=1)
        t = time.perf_counter()
        res = scan_to_room(scan.to_cloud(), voxel=0.08)
        sec = time.perf_counter() - t
        lo, hi = res.interior[0] - 0.2, res.interior[1] + 0.2
        clipped = [(np.maximum(a, lo), np.minimum(b, hi)) for a, b in _boxes(truth.prisms)]
        inside = [i for i, (a, b) in enumerate(clipped) if np.all(b > a)]
        rlo, rhi = room_bounds(truth)
        rep = coverage_report([clipped[i] for i in inside], _boxes(res.room.prisms),
                              rlo + [0.2, 0.2, 0.0], rhi - [0.2, 0.2, 0.0])
        objects = _boxes([q for q in res.room.prisms if q.kind != "unknown"])
        cells = []
        for k, i in enumerate(inside):
            iou = max((box_iou(_boxes([truth.prisms[i]])[0], b) for b in objects), default=0.0)
            cells.append(f"{truth.prisms[i].name} {100 * rep.uncovered[k]:.1f} %, {iou:.2f}")
        beyond = len(truth.prisms) - len(inside)
        if beyond:
            cells.append(f"{beyond} beyond the scan")
        kinds = [q.kind for q in res.room.prisms]
        found = " / ".join(str(kinds.count(k)) for k in ("wall", "object", "unknown"))
        lines.append(f"| {room_name} | {label} | {len(scan.points):,} | {sec:.2f} | "
                     f"{100 * rep.worst_uncovered:.1f} % | {'; '.join(cells)} | "
                     f"{100 * rep.free_covered_fraction:.1f} % | {found} |")
        print(f"{room_name} {label}: worst outside {rep.worst_uncovered:.3f}, free covered "
              f"{rep.free_covered_fraction:.3f}")
    return lines


if __name__ == "__main__":
    raise SystemExit(main())
