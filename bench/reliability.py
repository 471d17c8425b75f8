"""The reliability campaign's report (issue 13): solver, closed loop and inputs in one place.

Each part has its own benchmark, which writes its results to ``bench/results/``; this script
reads them, sets every count against its target and writes ``bench/results/reliability.md``
and ``reliability.json``. It also draws the objective gap against IPOPT
(``reliability_gap.png``) and re-flies the worst missions from their seeds to draw them in top
view (``reliability_worst.png``). The parts, and the commands that refresh them:

* (a) solver: ``python bench/solver_campaign.py`` (10,000 generated cases, single start and
  multi-start, every CONVERGED plan checked by the dense check) and ``python
  bench/campaign_labels.py --compare`` (our solver where IPOPT labelled a case);
* (b) closed loop: ``python bench/closed_loop.py`` (the paper's six cases) and ``python
  bench/closed_loop_generated.py`` (generated rooms);
* (c) inputs: ``python bench/inputs.py`` (fuzzed scenario files and point clouds).

    python bench/reliability.py            # the report from the last results (a minute)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import subprocess
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
SOURCES = {
    "solver": ("python bench/solver_campaign.py", "solver_campaign.json"),
    "labels": ("python bench/campaign_labels.py --compare", "campaign_labels.json"),
    "paper": ("python bench/closed_loop.py", "closed_loop.json"),
    "generated": ("python bench/closed_loop_generated.py", "closed_loop_generated.json"),
    "inputs": ("python bench/inputs.py", "inputs.json"),
}
WORST = 4


def load() -> dict:
    """Every part's results, with the commit that last wrote each file."""
    out = {}
    for name, (command, file) in SOURCES.items():
        path = RESULTS / file
        data = json.loads(path.read_text()) if path.exists() else None
        commit = subprocess.run(["git", "log", "-1", "--format=%h %cs", "--", str(path)],
                                cwd=ROOT, capture_output=True, text=True).stdout.strip()
        out[name] = dict(command=command, file=file, data=data, commit=commit or "uncommitted")
    return out


def _row(part: str, measure: str, value, target: str = "", met: bool | None = None) -> str:
    flag = "" if met is None else ("met" if met else "**NOT met**")
    return f"| {part} | {measure} | {value} | {target} | {flag} |"


def solver_rows(solver: dict | None, labels: dict | None) -> list[str]:
    if solver is None:
        return [_row("(a)", "solver campaign", "no results: run `bench/solver_campaign.py`")]
    groups = solver["groups"].values()
    cases = sum(g["cases"] for g in groups)
    false = sum(g[m]["false_successes"] for g in groups for m in ("single", "multi"))
    infeasible = {}
    for g in groups:
        for status, n in g["single"]["infeasible"].items():
            infeasible[status] = infeasible.get(status, 0) + n
    per_case = sum(g["single_s"] for g in groups) / max(cases, 1)
    rows = [_row("(a)", "generated cases, single start", cases, ">= 10,000", cases >= 10_000),
            _row("(a)", "false successes (single and multi-start)", false, "0", false == 0),
            _row("(a)", "statuses on the infeasible-by-construction cases", infeasible,
                 "never CONVERGED", "CONVERGED" not in infeasible),
            _row("(a)", "time per case, single start (batch)", f"{per_case * 1e3:.0f} ms")]
    if labels is None:
        return rows + [_row("(a)", "IPOPT labels", "no comparison: run `bench/campaign_labels.py "
                            "--compare`", ">= 1,000", False)]
    label_rows = labels["rows"]
    n = len({(r["group"], r["index"]) for r in label_rows})
    rows.append(_row("(a)", "cases labelled by IPOPT", n, ">= 1,000", n >= 1000))
    for mode, target in (("single", 0.97), ("multi", 0.99)):
        verified = [r for r in label_rows if r["mode"] == mode and r["ipopt_verified"]]
        ours = sum(r["status"] == "CONVERGED" for r in verified)
        rate = ours / max(len(verified), 1)
        rows.append(_row("(a)", f"success where IPOPT verified, {mode} start",
                         f"{ours} / {len(verified)} = {rate:.1%}", f">= {target:.0%}",
                         bool(verified) and rate >= target))
    return rows


def gaps(labels: dict | None) -> np.ndarray:
    """Relative objective gaps (ours - IPOPT) / |IPOPT| where both solved, multi-start."""
    if labels is None:
        return np.zeros(0)
    return np.array([(r["objective"] - r["ipopt_objective"]) / max(abs(r["ipopt_objective"]),
                                                                  1e-9)
                     for r in labels["rows"] if r["mode"] == "multi" and r["ipopt_verified"]
                     and r["status"] == "CONVERGED"])


def closed_loop_rows(paper: dict | None, generated: dict | None) -> list[str]:
    rows = []
    missions = 0
    if paper is not None:
        nominal, deviating = paper["nominal_all"], paper["deviating"]
        missions += nominal["missions"] + deviating["missions"]
        worst = max(s["p_collision"][2] for s in paper["nominal_case"].values())
        rows += [
            _row("(b)", "paper cases, nominal: collisions / violations",
                 f"{nominal['collisions']} / {nominal['violations']} of {nominal['missions']}",
                 "0 collisions", nominal["collisions"] == 0),
            _row("(b)", "paper cases, nominal: largest upper 95 % bound of P(collision) per case",
                 f"{worst:.4f}", "<= 0.01", worst <= 0.01),
            _row("(b)", "paper cases, deviating: collisions / violations",
                 f"{deviating['collisions']} / {deviating['violations']} of "
                 f"{deviating['missions']}", "0 collisions", deviating["collisions"] == 0),
            _row("(b)", "paper cases, deviating: causes of the violations", deviating["causes"],
                 "every one explained", deviating["causes"]["unexplained"] == 0)]
    if generated is not None:
        a = generated["all"]
        missions += a["missions"]
        rows += [_row("(b)", "generated rooms: collisions / violations",
                      f"{a['collisions']} / {a['violations']} of {a['missions']}",
                      "0 collisions", a["collisions"] == 0),
                 _row("(b)", "generated rooms: causes of the violations", a["causes"],
                      "every one explained", a["causes"]["unexplained"] == 0),
                 _row("(b)", "generated rooms: infeasible by construction",
                      f"{generated['infeasible_status']}, {generated['infeasible_collisions']} "
                      "collisions", "0 collisions", generated["infeasible_collisions"] == 0)]
    rows.append(_row("(b)", "missions flown", missions, ">= 1,000", missions >= 1000))
    return rows


def input_rows(inputs: dict | None) -> list[str]:
    if inputs is None:
        return [_row("(c)", "fuzzed inputs", "no results: run `bench/inputs.py`")]
    kinds = inputs["kinds"].values()
    tried = sum(sum(k.values()) for k in kinds)
    untyped = sum(k.get("untyped error", 0) for k in kinds)
    share = (tried - untyped) / max(tried, 1)
    return [_row("(c)", "fuzzed inputs answered clearly (valid, or a typed error naming the "
                 "file and field)", f"{tried - untyped} / {tried} = {share:.1%}", "100 %",
                 untyped == 0 and tried > 0)]


def worst_missions(paper: dict | None, generated: dict | None) -> list[dict]:
    """The :data:`WORST` collided or violating missions with the smallest contact margin."""
    flagged = [dict(m, source="paper") for m in (paper or {}).get("flagged_missions", [])]
    flagged += [dict(m, source="generated") for m in (generated or {}).get("flagged", [])]
    flagged = [m for m in flagged if math.isfinite(m["min_contact_margin"])]
    return sorted(flagged, key=lambda m: m["min_contact_margin"])[:WORST]


def replay(mission: dict):
    """Re-flies a flagged mission from the seeds its benchmark drew it with; returns the
    :class:`~jaxavoid.mission.MissionResult`."""
    from closed_loop import CASES, deviating_draw

    from jaxavoid import campaign
    from jaxavoid.campaign import missions
    from jaxavoid.mission import MissionOptions, run_mission
    from jaxavoid.world.scenario import load_scenario

    seed = int(mission["seed"])
    if mission["source"] == "paper":
        scenario, options = load_scenario(mission["scenario"]), MissionOptions()
        deviation = campaign.Deviation()
        if mission["kind"] != "none":
            deviation = deviating_draw(scenario, 0, CASES.index(mission["scenario"]),
                                       seed - 100_000)[1]
    else:
        horizontal = mission["mode"] == "horizontal-only"
        i = int(mission["scenario"].rsplit(":", 1)[1])
        scenarios, _ = missions.generated_scenarios(i + 1, seed=0, horizontal_only=horizontal)
        scenario, options = scenarios[i], MissionOptions(preflight="plan")
        drawn = missions.draw_flight(scenario, 0, horizontal, i)[1]
        deviation = drawn if mission["part"] == "deviating" else campaign.Deviation()
    flown = campaign.deviate(campaign.with_sigma(scenario, mission["sigma"]), deviation)
    return run_mission(flown, dataclasses.replace(options, seed=seed))


def figures(gap: np.ndarray, worst: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxavoid.output.plot import plot_top_view

    fig, ax = plt.subplots(figsize=(6, 3))
    ax.hist(100.0 * gap, bins=30)
    ax.set_xlabel("objective gap against the best IPOPT label (%), multi-start")
    ax.set_ylabel("cases")
    ax.set_title(f"{gap.size} cases where IPOPT verified and ours converged", fontsize=9)
    fig.tight_layout()
    fig.savefig(RESULTS / "reliability_gap.png", dpi=120)
    plt.close(fig)
    if not worst:
        return
    cols = 2
    rows = (len(worst) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(13, 4.8 * rows), squeeze=False)
    from jaxavoid import campaign
    from jaxavoid.mission import MissionOptions

    for ax in axes.flat[len(worst):]:
        ax.set_visible(False)
    for ax, m in zip(axes.flat, worst, strict=False):
        result = replay(m)
        again = campaign.score(result, MissionOptions())["min_contact_margin"]
        m["replayed_contact_margin"] = again
        same = "" if abs(again - m["min_contact_margin"]) < 1e-6 else " (replay differs)"
        plot_top_view(ax, [result], title=f"{m['scenario']} seed {m['seed']}\n"
                      f"{m['deviation']}, contact margin {again:.2f} m{same}")
    fig.tight_layout()
    fig.savefig(RESULTS / "reliability_worst.png", dpi=110)
    plt.close(fig)


def markdown(parts: dict, rows: list[str], worst: list[dict], gap: np.ndarray) -> str:
    sources = [f"- {name}: `{p['command']}` -> `bench/results/{p['file']}` "
               f"({'last written ' + p['commit'] if p['data'] is not None else 'missing'})"
               for name, p in parts.items()]
    listing = [f"- {m['scenario']} sigma {m['sigma']:g} seed {m['seed']} ({m['source']}): "
               f"{m['deviation']}, contact margin {m['min_contact_margin']:.3f} m, "
               f"{m['cause_class']}"
               + (f"; re-flown: {m['replayed_contact_margin']:.3f} m"
                  if "replayed_contact_margin" in m else "") for m in worst] or ["- none"]
    gap_text = (f"{gap.size} cases, median {np.median(gap):+.2%}, within 0.1 %: "
                f"{int(np.sum(np.abs(gap) <= 1e-3))}, better: {int(np.sum(gap < -1e-3))}, "
                f"worse: {int(np.sum(gap > 1e-3))}" if gap.size else "no labelled cases")
    return "\n".join([
        "# Reliability campaign (`bench/reliability.py`)", "",
        f"`python bench/reliability.py` on {platform.platform()}: the counts of issue 13 from "
        "each part's own results (below, with the commit that last wrote each file). The "
        "details, seeds and causes are in each part's report.", "", *sources, "",
        "| part | measure | value | target | |", "|---|---|---|---|---|", *rows, "",
        "## Figures", "",
        "- success against clutter and obstacle speed: "
        "![success](solver_campaign_success.png)",
        f"- objective gap against IPOPT ({gap_text}): ![gap](reliability_gap.png)",
        "- closest approach of every mission on the paper's cases, with d_safety and contact: "
        "![margins](closed_loop_margins.png)",
        "- the worst missions in top view (re-flown from their seeds): "
        "![worst](reliability_worst.png)", "", *listing, ""])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-figures", action="store_true", help="skip the re-flown figures")
    args = parser.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    parts = load()
    data = {name: p["data"] for name, p in parts.items()}
    rows = (solver_rows(data["solver"], data["labels"])
            + closed_loop_rows(data["paper"], data["generated"]) + input_rows(data["inputs"]))
    worst = worst_missions(data["paper"], data["generated"])
    gap = gaps(data["labels"])
    if not args.no_figures:
        figures(gap, worst)
    text = markdown(parts, rows, worst, gap)
    print(text)
    (RESULTS / "reliability.md").write_text(text)
    (RESULTS / "reliability.json").write_text(json.dumps(dict(
        rows=rows, worst=[{k: m[k] for k in ("source", "scenario", "sigma", "seed", "deviation",
                                              "min_contact_margin")} for m in worst],
        gaps=gap.tolist(), sources={n: dict(command=p["command"], file=p["file"],
                                            commit=p["commit"]) for n, p in parts.items()}),
        indent=1) + "\n")


if __name__ == "__main__":
    main()
