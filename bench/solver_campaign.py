"""Solver campaign: thousands of generated cases through the batch API, single start and
multi-start, with every CONVERGED plan checked by an independent dense check.

Cases come from :func:`jaxavoid.campaign.generator.generate` (rooms 8-30 m, 3-20 boxes of five
kinds, low and high ceilings, legs 4-20 m, 0-3 obstacles, every tenth infeasible by
construction), half horizontal-only and half 3D, at nstep 50. Each group is solved by
``solve_batch`` (the straight-line start, with the solver's restarts) and a subset by
``multistart``. Counted:

- statuses; CONVERGED members whose plan fails :func:`jaxavoid.campaign.dense.dense_check`
  (32 samples per segment, tolerance 1e-3 m) and CONVERGED members on an
  infeasible-by-construction case: **false successes, target 0**;
- the status distribution on the infeasible cases;
- success by clutter and by obstacle count; time per case.

IPOPT labels (the success rate where IPOPT verified, and the objective gap) are not part of
this run: IPOPT takes 10-100 s per case here (``bench/straight_start.py`` holds 120 labelled
cases).

    python bench/solver_campaign.py              # 2 x 5000 cases, multi-start on 2 x 500
    python bench/solver_campaign.py --quick      # 2 x 200, multi-start on 2 x 40 (prints)
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
sys.path.insert(0, str(ROOT / "bench"))
TOL = 1e-3


def group(count: int, multi: int, seed: int, horizontal_only: bool) -> dict:
    from jaxavoid import batch
    from jaxavoid.batch.trees import take
    from jaxavoid.campaign import dense, generator
    from jaxavoid.solver.solution import Status

    problems, config, infos = generator.generate(count, seed, horizontal_only=horizontal_only)
    t0 = time.perf_counter()
    single = batch.solve_batch(problems, config)
    t_single = time.perf_counter() - t0
    sub = take(problems, slice(0, multi))
    t0 = time.perf_counter()
    ms = batch.multistart(sub, config)
    t_multi = time.perf_counter() - t0
    out = {"cases": count, "single_s": t_single, "multi_cases": multi, "multi_s": t_multi,
           "rows": []}
    coeffs = np.asarray(problems.obstacles.coeffs)
    speeds = np.where(np.asarray(problems.obstacles.mask),
                      np.linalg.norm(coeffs[..., 1], axis=-1), 0.0).max(axis=1)  # (count,)
    for mode, sol, n in (("single", single.solution, count), ("multi", ms.best, multi)):
        status = np.asarray(sol.status)
        for i in range(n):
            info = infos[i]
            converged = status[i] == Status.CONVERGED
            report = None
            if converged:
                report = dense.dense_check(take(problems, i), np.asarray(sol.positions)[i],
                                           float(np.asarray(sol.tf)[i]))
            out["rows"].append(dict(
                mode=mode, index=i, status=Status(int(status[i])).name,
                expectation=info.expectation, boxes=len(info.boxes),
                obstacles=len([o for o in info.obstacles if o != "static in the opening"]),
                line_blocked=info.line_blocked, starts_beside=info.starts_beside,
                speed=float(speeds[i]),
                dense_ok=None if report is None else report.passed(TOL),
                dense=None if report is None else list(report),
                iterations=int(np.asarray(sol.iterations)[i])))
    return out


def summary(rows: list[dict]) -> dict:
    n = len(rows)
    statuses = collections.Counter(r["status"] for r in rows)
    false = [r for r in rows if r["status"] == "CONVERGED"
             and (r["expectation"] == "infeasible" or not r["dense_ok"])]
    infeasible = collections.Counter(r["status"] for r in rows if r["expectation"] == "infeasible")
    feasible_unknown = [r for r in rows if r["expectation"] != "infeasible"]
    conv = sum(r["status"] == "CONVERGED" for r in feasible_unknown)
    return dict(cases=n, statuses=dict(statuses), false_successes=len(false),
                false_examples=false[:10], infeasible=dict(infeasible),
                converged_not_infeasible=conv, not_infeasible=len(feasible_unknown))


def _rate(rows, key, bins):
    out = []
    for label, test in bins:
        sel = [r for r in rows if test(r[key]) and r["expectation"] != "infeasible"]
        ok = sum(r["status"] == "CONVERGED" for r in sel)
        out.append(f"{label}: {ok}/{len(sel)}" + (f" = {ok / len(sel):.1%}" if sel else ""))
    return "; ".join(out)


def markdown(res: dict, command: str) -> str:
    lines = ["# Solver campaign (`bench/solver_campaign.py`)", "",
             f"`{command}` on {platform.platform()}, {os.cpu_count()} CPUs, "
             f"{res['wall_s']:.0f} s (compiles included). Generated cases "
             "(`jaxavoid.campaign.generator`, seed 0), nstep 50, default solver options and "
             "batch policy; every CONVERGED plan is checked by `jaxavoid.campaign.dense` "
             f"(32 samples per segment, tolerance {TOL:g} m), independent of the solver.", "",
             "| group | mode | cases | s per case | CONVERGED | other statuses | false successes "
             "| infeasible by construction: statuses |", "|---|---|---:|---:|---:|---|---:|---|"]
    for name, g in res["groups"].items():
        for mode in ("single", "multi"):
            rows = [r for r in g["rows"] if r["mode"] == mode]
            s = summary(rows)
            secs = (g["single_s"] if mode == "single" else g["multi_s"]) / max(len(rows), 1)
            other = {k: v for k, v in s["statuses"].items() if k != "CONVERGED"}
            lines.append(f"| {name} | {mode} | {s['cases']} | {secs:.3f} | "
                         f"{s['statuses'].get('CONVERGED', 0)} | {other} | "
                         f"**{s['false_successes']}** | {s['infeasible']} |")
    lines += ["", "Success of the single start on the cases not infeasible by construction "
              "(no IPOPT labels: some of them are infeasible by chance):", ""]
    for name, g in res["groups"].items():
        rows = [r for r in g["rows"] if r["mode"] == "single"]
        lines.append(f"- {name}, by boxes: " + _rate(rows, "boxes", [
            ("3-7", lambda b: b <= 7), ("8-14", lambda b: 8 <= b <= 14),
            ("15-20", lambda b: b >= 15)]))
        lines.append(f"- {name}, by obstacles: " + _rate(rows, "obstacles", [
            (str(k), lambda o, k=k: o == k) for k in range(4)]))
        lines.append(f"- {name}, straight line through a box: " + _rate(
            rows, "line_blocked", [("yes", bool), ("no", lambda b: not b)]))
        lines.append(f"- {name}, starting beside a box: " + _rate(
            rows, "starts_beside", [("yes", bool), ("no", lambda b: not b)]))
        lines.append(f"- {name}, by the fastest obstacle's speed (m/s): " + _rate(
            rows, "speed", [("static or none", lambda v: v < 0.01),
                            ("0-0.8", lambda v: 0.01 <= v < 0.8),
                            ("0.8-1.1", lambda v: 0.8 <= v < 1.1),
                            ("1.1-1.5", lambda v: v >= 1.1)]))
    examples = [f"- {name} {r['mode']} case {r['index']}: {r['expectation']}, dense "
                f"{r['dense']}" for name, g in res["groups"].items()
                for r in summary(g["rows"])["false_examples"]]
    lines += ["", "![success against clutter and obstacle speed](solver_campaign_success.png)",
              "", "## False successes", "", *(examples or ["- none"]), ""]
    return "\n".join(lines)


CASE_FIELDS = ("mode", "index", "status", "expectation", "boxes", "obstacles", "speed",
               "dense_ok")


def compact(res: dict) -> dict:
    """The JSON written: per group and mode the summary and wall times, and per case only
    :data:`CASE_FIELDS` as rows of a table (every field of every row would be megabytes)."""
    groups = {}
    for name, g in res["groups"].items():
        groups[name] = {k: v for k, v in g.items() if k != "rows"}
        for mode in ("single", "multi"):
            groups[name][mode] = summary([r for r in g["rows"] if r["mode"] == mode])
        groups[name]["case_fields"] = list(CASE_FIELDS)
        groups[name]["case_rows"] = [[r[f] for f in CASE_FIELDS] for r in g["rows"]]
    return {"groups": groups, "wall_s": res["wall_s"]}


def figure(res: dict, path: Path) -> None:
    """Success of the single start (CONVERGED, on cases not infeasible by construction)
    against the number of boxes and against the fastest obstacle's speed, per mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    for name, g in res["groups"].items():
        rows = [r for r in g["rows"] if r["mode"] == "single" and r["expectation"] != "infeasible"]
        for ax, key, edges in ((axes[0], "boxes", np.arange(2.5, 21.5, 3.0)),
                               (axes[1], "speed", np.array([-0.01, 0.01, 0.5, 0.8, 1.1, 1.6]))):
            x = np.array([r[key] for r in rows])
            ok = np.array([r["status"] == "CONVERGED" for r in rows])
            idx = np.digitize(x, edges) - 1
            centres, rates = [], []
            for b in range(len(edges) - 1):
                sel = idx == b
                if sel.sum() >= 20:
                    centres.append(0.5 * (edges[b] + edges[b + 1]))
                    rates.append(ok[sel].mean())
            ax.plot(centres, rates, "o-", label=name)
    axes[0].set_xlabel("boxes in the room")
    axes[1].set_xlabel("fastest obstacle speed (m/s; 0: static or none)")
    axes[0].set_ylabel("CONVERGED (single start)")
    axes[0].set_ylim(0.0, 1.02)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=5000, help="cases per group")
    parser.add_argument("--multi", type=int, default=500, help="multi-start cases per group")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    count, multi = (200, 40) if args.quick else (args.count, args.multi)
    t0 = time.perf_counter()
    groups = {}
    for name, horizontal in (("horizontal-only", True), ("3D", False)):
        groups[name] = group(count, multi, args.seed, horizontal)
        s = summary([r for r in groups[name]["rows"] if r["mode"] == "single"])
        print(f"{name}: {s}", flush=True)
    res = dict(groups=groups, wall_s=time.perf_counter() - t0)
    command = " ".join(["python bench/solver_campaign.py", *sys.argv[1:]])
    text = markdown(res, command)
    print(text)
    if not args.quick:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "solver_campaign.md").write_text(text)
        (RESULTS / "solver_campaign.json").write_text(json.dumps(compact(res)) + "\n")
        figure(res, RESULTS / "solver_campaign_success.png")


if __name__ == "__main__":
    main()
