"""``jaxavoid run FLEET_SCENARIO --out DIR``: fly a multi-UAV scenario (one with ``[[uav]]``
tables) in closed loop with each deconfliction scheme.

Writes to DIR: ``fleet_report.json`` (per scheme: outcome of every UAV, decisions with their
rounds, batch sizes and solve times, the exact pairwise minimum distances, the clearances to
the people's true motion), per scheme ``fleet_<scheme>_top.png`` (one colour per UAV, nodes
coloured by time) and ``fleet_<scheme>_distances.png`` (pairwise distances over time against
the separations), and with ``--gif`` ``fleet_<scheme>.gif``. Exit code 0 when every scheme
flew every UAV to its last waypoint with no separation violation and no collision, else 1.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

from ..world.fields import load_toml
from ..world.scenario import SCENARIO_DIR

if TYPE_CHECKING:
    from ..fleet.mission import FleetMissionResult


def fleet_scenario_path(name: str) -> Path | None:
    """The file of ``name`` (a path, or a name under ``scenarios/``) when it is a fleet
    scenario, else None."""
    from ..world.fleet_scenario import is_fleet_scenario

    path = Path(name)
    if not path.exists() and not path.suffix and (SCENARIO_DIR / f"{path}.toml").exists():
        path = SCENARIO_DIR / f"{path}.toml"
    if not path.is_file() or path.suffix != ".toml":
        return None
    return path if is_fleet_scenario(load_toml(path)) else None


def summary_lines(result: FleetMissionResult) -> list[str]:
    """One line for the fleet, one per UAV."""
    rep = result.report()
    lines = [f"{rep['scenario']} ({rep['scheme']}): {'safe' if rep['safe'] else 'UNSAFE'}, "
             f"{rep['separation_violations']} separation violations, {rep['collisions']} "
             f"collisions, closest pair {rep['min_separation_margin_m']:+.3f} m beyond its "
             f"separation, people {rep['min_people_clearance_m']:+.3f} m beyond their safety "
             f"distance, {rep['decisions']} decisions, solver {rep['solve_s']:.1f} s"]
    for u in rep["uavs"]:
        when = "" if u["arrival_s"] is None else f" at t={u['arrival_s']:.2f} s"
        lines.append(f"  {u['name']:12} {u['outcome']}{when}, {u['path_m']:.2f} m flown")
    return lines


def run_fleet(args: argparse.Namespace, out: Path, path: Path) -> int:
    """Flies the fleet scenario at ``path`` with the schemes of ``args.scheme``."""
    from matplotlib import pyplot as plt

    from ..fleet.figures import animate_fleet, plot_fleet_top, plot_pairwise_distances
    from ..fleet.mission import FleetMissionOptions, mission_plan, run_fleet_mission
    from ..fleet.plan import SCHEMES
    from ..output.files import atomic_open
    from ..world.fleet_scenario import load_fleet_scenario

    scenario = load_fleet_scenario(path)
    schemes = SCHEMES if args.scheme == "both" else (args.scheme,)
    out.mkdir(parents=True, exist_ok=True)
    reports, ok, files = {}, True, []
    for scheme in schemes:
        options = FleetMissionOptions(scheme=scheme, nstep=args.nstep, seed=args.seed)
        result = run_fleet_mission(scenario, options)
        reports[scheme] = dict(result.report(), decision_log=[
            dict(time=d.time, deciders=list(d.deciders), batches=list(d.batches),
                 solve_s=d.solve_seconds, committed=list(d.committed), waiting=d.waiting)
            for d in result.decisions])
        print("\n".join(summary_lines(result)))
        ok = ok and result.safe and all(o == "completed" for o in result.outcome)
        plan = mission_plan(result, scenario)
        for name, draw in (("top", plot_fleet_top), ("distances", plot_pairwise_distances)):
            files.append(out / f"fleet_{scheme}_{name}.png")
            plt.close(draw(plan, files[-1]))
        if args.gif:
            files.append(animate_fleet(plan, out / f"fleet_{scheme}.gif"))
    report = out / "fleet_report.json"
    with atomic_open(report, "w") as f:
        json.dump(_finite(reports), f, indent=1, allow_nan=False)
    print("wrote " + ", ".join(str(p) for p in [report, *files]))
    return 0 if ok else 1


def _finite(value):
    """``value`` with every non-finite float as None (strict JSON)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
