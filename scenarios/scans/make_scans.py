"""Regenerates the synthetic scans shipped in scenarios/scans/ (deterministic).

    .venv/bin/python scenarios/scans/make_scans.py [--out DIR]

hall_mls.pcd: a mobile scanner (ZEB-REVO-like: 1 cm range noise, 30 m range) walked along
HALL_PATH at 1.2 m height through scenarios/rooms/hall.toml, as the paper's hall was captured.
mti_tls.pcd: six terrestrial stations (Faro-Focus-like: 0.4 deg steps, 3 mm range noise)
at 1.5 m height in scenarios/rooms/mti.toml, as the paper's MTI was captured.
Both are voxel-downsampled to SHIP_VOXEL and rounded to 1 mm (compressed PCD, about 1-2 MB
each); fit them with ``scan_to_room(path, voxel=SHIP_VOXEL)`` or ``jaxavoid scan --voxel 0.08``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from jaxavoid.scan import synthetic, write_cloud
from jaxavoid.scan.prep import voxel_downsample
from jaxavoid.world.scenario import load_room

HERE = Path(__file__).resolve().parent
ROOMS = HERE.parent / "rooms"
SHIP_VOXEL = 0.08
"""Voxel (m) of the shipped clouds."""

HALL_PATH = np.array([[1.0, 2.2, 1.2], [23.0, 2.2, 1.2], [23.0, 6.0, 1.2], [1.0, 6.0, 1.2],
                      [1.0, 9.8, 1.2], [18.0, 9.8, 1.2]])
"""Walk through the hall (m): along the south bench side, the middle aisle, the north side."""

MTI_PATH = np.array([[2.0, 6.0, 1.2], [28.0, 6.0, 1.2], [28.0, 17.0, 1.2], [2.0, 17.0, 1.2],
                     [2.0, 10.0, 1.2], [24.0, 10.0, 1.2]])
"""Walk through the MTI (m): a loop plus the aisle between the rack rows."""


def hall_mls(seed: int = 1) -> synthetic.SyntheticScan:
    """Mobile scan of the hall (full density, about 4.5 M points)."""
    room = load_room(ROOMS / "hall.toml")
    return synthetic.mobile_scan(room, HALL_PATH, spacing=0.5, rays_per_station=40000,
                                 noise=0.01, max_range=30.0, seed=seed)


def mti_tls(seed: int = 2, step_deg: float = 0.4) -> synthetic.SyntheticScan:
    """Terrestrial scan of the MTI from six stations (full density, about 2 M points)."""
    room = load_room(ROOMS / "mti.toml")
    return synthetic.terrestrial_scan(room, synthetic.free_stations(room, 6), step_deg=step_deg,
                                      noise=0.003, seed=seed)


def hall_tls(seed: int = 3, step_deg: float = 0.4) -> synthetic.SyntheticScan:
    """Terrestrial scan of the hall from six stations (not shipped; used by the tests)."""
    room = load_room(ROOMS / "hall.toml")
    return synthetic.terrestrial_scan(room, synthetic.free_stations(room, 6), step_deg=step_deg,
                                      noise=0.003, seed=seed)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(HERE), help="output folder (default: beside me)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, make in (("hall_mls", hall_mls), ("mti_tls", mti_tls)):
        scan = make()
        points, _ = voxel_downsample(scan.points, SHIP_VOXEL)
        write_cloud(points, out / f"{name}.pcd", precision=0.001)
        size = (out / f"{name}.pcd").stat().st_size / 1e6
        print(f"{name}.pcd: {len(scan.points)} points -> {len(points)} ({size:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
