"""Closed-loop reliability in generated rooms: the solver campaign's cases flown as missions.

Issue 13 (b) asks for closed-loop missions on the paper's rooms (``bench/closed_loop.py``) and
on generated rooms (this script). ``--cases`` seeded cases of
:func:`jaxavoid.campaign.generate` per mode (horizontal-only and 3D) become one-leg missions
(:mod:`jaxavoid.campaign.missions`: the UAV starts at rest at the leg's start, a leg through a
box is detoured by the voxel planner, ``MissionOptions(preflight="plan")``). A case that is not
a mission is skipped and counted with its reason. Each flyable case is flown twice, at a
sensor noise drawn from {0.02, 0.05, 0.1} m: once as generated (*nominal*) and once with a
seeded :class:`~jaxavoid.campaign.Deviation` (*deviating*). Scored as in
``bench/closed_loop.py`` (true motion, continuous time, physical radii).

Writes ``bench/results/closed_loop_generated.md`` and ``closed_loop_generated.json`` (the
summaries, the skipped cases and the flagged missions).

    python bench/closed_loop_generated.py              # 250 cases per mode (~15 min)
    python bench/closed_loop_generated.py --cases 10   # a quick look (prints only)
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
MODES = (("horizontal-only", True), ("3D", False))


def _skip_class(reason: str) -> str:
    if "hovering UAV" in reason:
        return "obstacle at the hovering UAV"
    if "braking from" in reason:
        return "braking at a waypoint enters a prism"
    return "no detour" if "no detour" in reason else "route, other"


def run(cases: int, seed: int) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxavoid import campaign
    from jaxavoid.campaign import missions
    from jaxavoid.mission import MissionOptions

    options = MissionOptions(preflight="plan")
    flown, skipped = [], []
    t0 = time.perf_counter()
    for mode, horizontal in MODES:
        scenarios, infos = missions.generated_scenarios(cases, seed=seed,
                                                        horizontal_only=horizontal)
        for i, (scenario, info) in enumerate(zip(scenarios, infos, strict=True)):
            why = missions.unflyable(scenario)
            if why:
                skipped.append(dict(mode=mode, case=i, expectation=info.expectation,
                                    reason=why))
                continue
            sigma, deviation = missions.draw_flight(scenario, seed, horizontal, i)
            for part, dev, s in (("nominal", campaign.Deviation(), seed + i),
                                 ("deviating", deviation, seed + 100_000 + i)):
                o = campaign.fly(scenario, sigma, s, dev, options=options)
                flown.append(dict(mode=mode, part=part, expectation=info.expectation,
                                  outcome=o))
        print(f"{mode}: {len(flown)} missions, {len(skipped)} skipped, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    groups = {}
    for mode, _ in MODES:
        for part in ("nominal", "deviating"):
            groups[f"{mode} {part}"] = campaign.summarize(
                [f["outcome"] for f in flown if f["mode"] == mode and f["part"] == part])
    infeasible = [f for f in flown if f["expectation"] == "infeasible"]
    return dict(groups=groups, all=campaign.summarize([f["outcome"] for f in flown]),
                infeasible_status=dict(collections.Counter(
                    f["outcome"].status for f in infeasible)),
                infeasible_collisions=sum(f["outcome"].collision for f in infeasible),
                skipped=skipped,
                skip_classes=dict(collections.Counter(_skip_class(s["reason"])
                                                      for s in skipped)),
                flagged=[dict(mode=f["mode"], part=f["part"], expectation=f["expectation"],
                              **dataclasses.asdict(f["outcome"])) for f in flown
                         if f["outcome"].collision or f["outcome"].violation
                         or f["outcome"].status == "error"],
                wall_s=time.perf_counter() - t0)


def markdown(out: dict, command: str, cases: int) -> str:
    rows = ["| mode | part | missions | collisions | P(collision) [95 % CI] | violations | "
            "near misses | completed | aborted | errors | fallbacks | replans / mission |",
            "|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in out["groups"].items():
        mode, part = name.rsplit(" ", 1)
        p = s["p_collision"]
        rows.append(f"| {mode} | {part} | {s['missions']} | {s['collisions']} | "
                    f"{p[0]:.3f} [{p[1]:.3f}, {p[2]:.3f}] | {s['violations']} | "
                    f"{s['near_misses']} | {s['completed']} | {s['aborted']} | {s['errors']} | "
                    f"{s['fallbacks']} | {s['replans_per_mission']:.2f} |")
    a = out["all"]
    from closed_loop import flagged_line

    listing = [flagged_line(m, f"{m['mode']} {m['part']} {m['scenario']} ({m['expectation']}) "
                               f"sigma {m['sigma']:g} seed {m['seed']}, {m['deviation']}",
                            f", contact margin {m['min_contact_margin']:.3f} m at "
                            f"t = {m['closest_time']:.2f} s")
               for m in out["flagged"]] or ["- none"]
    return "\n".join([
        "# Closed-loop reliability in generated rooms (`bench/closed_loop_generated.py`)", "",
        f"`{command}` on {platform.platform()}, {out['wall_s']:.0f} s. {cases} generated cases "
        "per mode (`jaxavoid.campaign.generate`, seed as in the command) as one-leg missions "
        "(`jaxavoid.campaign.missions`, `MissionOptions(preflight=\"plan\")`), each flown "
        "as generated and with one seeded deviation, at a noise drawn from {0.02, 0.05, "
        "0.1} m. Collisions from the true motion over continuous time with the physical radii "
        "(UAV 0.25 m, obstacle 0.3 m); violations against each case's d_safety (0.8-1.2 m).",
        "",
        f"All: {a['missions']} missions, **{a['collisions']} collisions**, {a['violations']} "
        f"violations, {a['errors']} errors. Infeasible by construction: statuses "
        f"{out['infeasible_status']}, {out['infeasible_collisions']} collisions.", "",
        *rows, "",
        f"Skipped cases (not missions): {len(out['skipped'])} of {2 * cases}, "
        f"{out['skip_classes']}: routes that preflight refuses even with the voxel planner's "
        "detours (*braking at a waypoint*: braking from the approach speed at a hover waypoint "
        "would enter an inflated prism, as when a leg ends beside a box; *no detour*: the "
        "planner found none), and cases whose obstacle passes within its safety distance of "
        "the UAV while it hovers at the start to sense, before any decision.",
        "", "Causes of the violations: " + str(a["causes"]) + "; oracle verdicts of the "
        f"collisions {a['collision_oracle']} (from the runner's first reaction to the change "
        f"{a['collision_oracle_noticed']}), of the violations {a['violation_oracle']}.", "",
        "## Missions with a collision, a violation or an error", "", *listing, ""])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=250, help="generated cases per mode")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    command = "python bench/closed_loop_generated.py" + "".join(
        f" {a}" for a in sys.argv[1:])
    out = run(args.cases, args.seed)
    text = markdown(out, command, args.cases)
    print(text)
    if args.cases >= 100:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "closed_loop_generated.md").write_text(text)
        (RESULTS / "closed_loop_generated.json").write_text(
            json.dumps({k: v for k, v in out.items()}, indent=1, default=str))


if __name__ == "__main__":
    main()
