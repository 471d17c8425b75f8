"""Closed-loop reliability: the paper's six cases flown many times through the mission runner.

Two parts, every mission scored from the obstacles' true motion over continuous time
(:mod:`jaxavoid.campaign`):

1. **nominal**: each case at sensor noise sigma in {0.02, 0.05, 0.1} m, ``--missions`` seeds
   each; the obstacles move as the scenario says. Collision and safety-violation probabilities
   with 95 % Wilson intervals per case and sigma (issue 13: collision probability <= 1 % at
   sigma <= 0.1 m).
2. **deviating**: ``--deviating`` missions per case, each with a seeded
   :class:`~jaxavoid.campaign.Deviation` after the decision (a walker stops, turns, speeds up
   or slows down, a static obstacle starts walking, a late crosser), sigma drawn from the same
   levels. Target: 0 collisions; every safety-distance violation with its cause.

Writes ``bench/results/closed_loop.md``, ``closed_loop.json`` (the summaries and the flagged
missions) and
``closed_loop_margins.png`` (histogram of the closest approach against d_safety and contact).

    python bench/closed_loop.py            # 6 x 3 x 130 nominal + 6 x 60 deviating (~25 min)
    python bench/closed_loop.py --quick    # 6 x 3 x 2 + 6 x 4 (~3 min; prints only)
    python bench/closed_loop.py --fit-ambiguity   # the same with the track fits' ambiguity on
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
sys.path.insert(0, str(ROOT / "bench"))
CASES = ("hall_colinear", "hall_oblique", "hall_perpendicular", "hall_static", "mti_curved",
         "mti_vertical")
SIGMAS = (0.02, 0.05, 0.1)
TARGET_P = 0.01


def _ci(p: tuple) -> str:
    return f"{p[0]:.3f} [{p[1]:.3f}, {p[2]:.3f}]"


def deviating_draw(scenario, seed: int, case: int, k: int) -> tuple:
    """``(sigma, Deviation)`` of deviating mission ``k`` of paper case ``case`` (an index of
    :data:`CASES`) in the draw ``seed``: the one convention the runs and their replays use."""
    from jaxavoid import campaign

    rng = np.random.default_rng([seed, case, k])
    sigma = float(rng.choice(SIGMAS))
    return sigma, campaign.draw_deviation(scenario, rng)


def run(missions: int, deviating: int, seed: int, ambiguity: bool = False) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxavoid import campaign
    from jaxavoid.mission import MissionOptions
    from jaxavoid.world.scenario import load_scenario

    options = MissionOptions(fit_ambiguity=ambiguity)

    nominal, deviated = [], []
    t0 = time.perf_counter()
    for ci, name in enumerate(CASES):
        scenario = load_scenario(name)
        for si, sigma in enumerate(SIGMAS):
            for k in range(missions):
                nominal.append(campaign.fly(scenario, sigma, seed + 1000 * si + k,
                                            options=options))
        for k in range(deviating):
            sigma, deviation = deviating_draw(scenario, seed, ci, k)
            deviated.append(campaign.fly(scenario, sigma, seed + 100_000 + k, deviation,
                                         options=options))
        print(f"{name}: {len(nominal)} nominal, {len(deviated)} deviating missions, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    groups = {f"{o.scenario} sigma {o.sigma:g}" for o in nominal}
    per_group = {g: campaign.summarize([o for o in nominal
                                        if f"{o.scenario} sigma {o.sigma:g}" == g])
                 for g in sorted(groups)}
    per_case = {name: campaign.summarize([o for o in nominal if o.scenario == name])
                for name in CASES}
    return dict(
        nominal=per_group, nominal_case=per_case, nominal_all=campaign.summarize(nominal),
        deviating=campaign.summarize(deviated),
        deviating_by_kind={kind: campaign.summarize([o for o in deviated if o.kind == kind])
                           for kind in campaign.KINDS},
        missions=[dataclasses.asdict(o) for o in nominal + deviated],
        wall_s=time.perf_counter() - t0)


def compact(out: dict) -> dict:
    """The JSON written: every summary, and only the missions with a collision, a violation
    or an error (all missions are a megabyte and more)."""
    flagged = [m for m in out["missions"] if m["collision"] or m["violation"]
               or m["status"] == "error"]
    return {**{k: v for k, v in out.items() if k != "missions"}, "flagged_missions": flagged}


def figure(out: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for part, colour in (("nominal", "tab:blue"), ("deviating", "tab:orange")):
        margins = [m["min_margin"] for m in out["missions"]
                   if math.isfinite(m["min_margin"])
                   and (m["kind"] == "none") == (part == "nominal")]
        ax.hist(margins, bins=40, alpha=0.6, color=colour, label=part)
    ax.axvline(0.0, color="k", lw=1, label="d_safety")
    ax.axvline(-(1.0 - 0.55), color="r", lw=1, ls="--", label="contact (d_safety 1 m)")
    ax.set_xlabel("closest true approach minus d_safety (m)")
    ax.set_ylabel("missions")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _verdicts(counts: dict) -> str:
    return f"{counts['unavoidable']} / {counts['avoidable']} / {counts['undecided']}"


def _stem(ambiguity: bool) -> str:
    """File stem of the results: ``closed_loop`` or, with the fits' ambiguity, its twin."""
    return "closed_loop_ambiguity" if ambiguity else "closed_loop"


def flagged_line(m: dict, head: str, detail: str = "") -> str:
    """One flagged mission (an ``Outcome`` as a dict) of a report: ``head`` names it, then what
    happened (``detail`` after the margin), its cause and the oracle's verdicts."""
    return (f"- {head}: {'COLLISION, ' if m['collision'] else ''}"
            f"{'violation, ' if m['violation'] else ''}{m['status']}, margin "
            f"{m['min_margin']:.3f} m{detail}: **{m['cause_class'] or 'error'}** "
            f"({m['cause'] or m['error']})"
            + (_contact_verdict(m) if m["oracle_contact"] else "")
            + (f"; oracle: d_safety {m['oracle_safety']}" if m["oracle_safety"] else ""))


def _contact_verdict(m: dict) -> str:
    """The oracle's contact verdict of a collision, with its best margin and its verdict from
    the runner's first reaction to the change."""
    margin = m.get("oracle_contact_margin", math.nan)
    best = f" (best margin {margin:+.3f} m)" if math.isfinite(margin) else ""
    noticed = m.get("oracle_contact_noticed", "")
    return (f"; oracle: contact {m['oracle_contact']}{best}"
            + (f", from the runner's first reaction {noticed}" if noticed else ""))


def markdown(out: dict, command: str, missions: int, deviating: int,
             ambiguity: bool = False) -> str:
    figure_name = f"{_stem(ambiguity)}_margins.png"
    rows = ["| case | sigma (m) | missions | collisions | P(collision) [95 % CI] | "
            "violations | P(violation) [95 % CI] | near misses | completed | fallbacks | "
            "replans / mission | min margin (m) |", "|---|---:|---:|---:|---|---:|---|---:|"
            "---:|---:|---:|---:|"]
    for g, s in out["nominal"].items():
        case, sigma = g.split(" sigma ")
        rows.append(f"| {case} | {sigma} | {s['missions']} | {s['collisions']} | "
                    f"{_ci(s['p_collision'])} | {s['violations']} | {_ci(s['p_violation'])} | "
                    f"{s['near_misses']} | {s['completed']} | {s['fallbacks']} | "
                    f"{s['replans_per_mission']:.2f} | {s['min_margin']:.3f} |")
    d = out["deviating"]
    kinds = ["| deviation | missions | collisions | of which unavoidable / avoidable / "
             "undecided | violations | of which inside the reaction time / late detection / "
             "unexplained | of which unavoidable / avoidable / undecided | near misses | "
             "completed | aborted |", "|---|---:|---:|---|---:|---|---|---:|---:|---:|"]
    for kind, s in out["deviating_by_kind"].items():
        if s["missions"]:
            c, oc, ov = s["causes"], s["collision_oracle"], s["violation_oracle"]
            kinds.append(f"| {kind} | {s['missions']} | {s['collisions']} | {_verdicts(oc)} | "
                         f"{s['violations']} | {c['inside the reaction time']} / "
                         f"{c['late detection']} / {c['unexplained']} | {_verdicts(ov)} | "
                         f"{s['near_misses']} | {s['completed']} | {s['aborted']} |")
    bad = [m for m in out["missions"] if m["violation"] or m["collision"]
           or m["status"] == "error"]
    listing = [flagged_line(m, f"{m['scenario']} sigma {m['sigma']:g} seed {m['seed']}")
               for m in bad] or ["- none"]
    n = out["nominal_all"]
    worst_hi = max(s["p_collision"][2] for s in out["nominal_case"].values())
    pooled = ["| case | missions (sigma <= 0.1) | collisions | P(collision) [95 % CI] | "
              "violations | P(violation) [95 % CI] |", "|---|---:|---:|---|---:|---|"]
    for case, s in out["nominal_case"].items():
        pooled.append(f"| {case} | {s['missions']} | {s['collisions']} | "
                      f"{_ci(s['p_collision'])} | {s['violations']} | {_ci(s['p_violation'])} |")
    return "\n".join([
        "# Closed-loop reliability (`bench/closed_loop.py`)", "",
        f"`{command}` on {platform.platform()}, {out['wall_s']:.0f} s. The paper's six cases "
        "through the mission runner ("
        + ("`MissionOptions(fit_ambiguity=True)`, else default" if ambiguity
           else "default `MissionOptions`")
        + ": nstep 40, inflation 1, refits "
        "every 0.5 s, corridor re-checks at the sensing rate), scored from the true motion over "
        "continuous time: a collision is a true distance below the UAV's radius (0.25 m) plus "
        "the obstacle's, a violation one below the scenario's d_safety (1 m), a near miss one "
        "within 0.25 m above it.", "",
        f"## 1. Nominal: {missions} missions per case and sigma", "",
        f"All: {n['missions']} missions, **{n['collisions']} collisions**, "
        f"{n['violations']} violations, {n['errors']} errors. Per case, over the three noise "
        f"levels (sigma <= 0.1 m), the largest upper 95 % bound of P(collision) is "
        f"{worst_hi:.4f} (target: P(collision) <= {TARGET_P:.2f}, "
        f"{'shown by the bound' if worst_hi <= TARGET_P else 'not shown by the bound'}).",
        "", *pooled, "", "Per noise level:", "", *rows, "",
        f"## 2. Deviating obstacles: {deviating} missions per case", "",
        f"{d['missions']} missions: **{d['collisions']} collisions** (target 0), "
        f"{d['violations']} violations, {d['near_misses']} near misses, {d['completed']} "
        f"completed, {d['aborted']} aborted, {d['errors']} errors, "
        f"{d['replans_per_mission']:.2f} replans per mission. Causes of the violations "
        f"(`jaxavoid.campaign.cause`): {d['causes']}: *inside the reaction time* means the "
        "change came too late for any planner (3 sensor periods to notice plus braking from "
        "v_max); *late detection* that a prompt detection would have left time to brake but "
        "the runner noticed the change too late; *unexplained* that it noticed in time.", "",
        f"Oracle verdicts (`jaxavoid.campaign.oracle`, from the UAV's state 3 sensor periods "
        f"after the change, knowing the true motion): collisions {_verdicts(d['collision_oracle'])}"
        f", violations {_verdicts(d['violation_oracle'])} (unavoidable / avoidable / "
        "undecided). *Unavoidable* is certified: no flight within a_max keeps the distance. "
        "*Avoidable* means a steer-and-brake maneuver clear of the prisms keeps it, so the "
        "runner's reaction is to blame. From the runner's first reaction to the change (its "
        "corridor exit, conflict or new track), the collisions are "
        f"{_verdicts(d['collision_oracle_noticed'])} / {d['collision_oracle_noticed']['unnoticed']}"
        " (unavoidable / avoidable / undecided / never noticed): an unavoidable one there was "
        "lost to the detection, which needs samples that the noise lets through, not to the "
        "reaction.", "",
        *kinds, "",
        "## Missions with a collision, a violation or an error", "", *listing, "",
        f"![closest approach]({figure_name})", ""])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--missions", type=int, default=130,
                        help="nominal seeds per case and sigma (130: 390 per case, enough for "
                             "a 95 %% upper bound under 1 %% with no collision)")
    parser.add_argument("--deviating", type=int, default=60, help="deviating missions per case")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="2 + 4 missions (prints only)")
    parser.add_argument("--fit-ambiguity", action="store_true",
                        help="MissionOptions(fit_ambiguity=True); writes closed_loop_ambiguity.*")
    args = parser.parse_args()
    missions, deviating = (2, 4) if args.quick else (args.missions, args.deviating)
    out = run(missions, deviating, args.seed, args.fit_ambiguity)
    command = "python bench/closed_loop.py" + (" --quick" if args.quick else "") + (
        " --fit-ambiguity" if args.fit_ambiguity else "")
    stem = _stem(args.fit_ambiguity)
    text = markdown(out, command, missions, deviating, args.fit_ambiguity)
    print(text)
    if args.quick:
        return
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{stem}.json").write_text(json.dumps(compact(out), indent=1) + "\n")
    figure(out, RESULTS / f"{stem}_margins.png")
    (RESULTS / f"{stem}.md").write_text(text)


if __name__ == "__main__":
    main()
