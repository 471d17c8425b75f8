"""IPOPT labels for the solver campaign's generated cases, appended one case per line.

The campaign (``bench/solver_campaign.py``) draws its cases with
:func:`jaxavoid.campaign.generator.generate` (seed 0, one stream per group, so the first N
cases of a 5,000-case group are the N cases of a smaller draw). This script labels them in
order, alternating the horizontal-only and 3D groups, and appends one JSON line per case to
``bench/results/campaign_labels.jsonl``. A run resumes after the last labelled case, so the
labelling (about 10-60 s per case on this machine) can be spread over several runs.

A case is labelled with CasADi+IPOPT (:func:`jaxavoid.solver.reference.solve_ipopt`,
``max_iter`` 1000 and, for the labels written after the first 247, ``max_wall_time`` 60 s per
start; each row records the limit it ran under) from the starts of
:func:`jaxavoid.nlp.seeds.default_seeds` in their order (``line`` first, then ``left``,
``right``, ``over`` in 3D, ``slow``). Every result is checked by the exact verifier
(:func:`jaxavoid.verify`, tolerance 1e-4 m and relative 1e-4). The starts stop at the first
verified plan, so a label's objective is IPOPT's best over the starts tried, not over all five;
a case none of them verifies is labelled ``verified: false`` after every start was tried. Cases
infeasible by construction (every tenth) carry their ground truth and are not solved.

Each line holds the group, the index, a fingerprint of the case (leg end points and box count)
so that a change of the generator is caught, and per start the IPOPT status, the verifier's
verdict, the objective and the seconds. ``--shard K/N`` labels only the cases whose index is K
modulo N, so N processes can label in parallel; each appends whole lines to the same file.

    python bench/campaign_labels.py --cases 1000        # label up to 1,000 per group
    python bench/campaign_labels.py --hours 2           # stop after two hours
    python bench/campaign_labels.py --shard 1/2 &       # one of two parallel labellers
    python bench/campaign_labels.py --compare           # our solver on the labelled cases

``--compare`` solves every labelled case with ``solve_batch`` (the straight-line start with
the solver's restarts) and ``multistart``, checks every CONVERGED plan with
:func:`jaxavoid.campaign.dense.dense_check`, and writes ``bench/results/campaign_labels.md``
(and the rows, ``campaign_labels.json``):
success where IPOPT verified (targets: 97 % single start, 99 % multi-start), false successes
(target 0), the statuses on the infeasible-by-construction cases and the objective gap against
IPOPT's label.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

ROOT = Path(__file__).resolve().parent.parent
LABELS = ROOT / "bench" / "results" / "campaign_labels.jsonl"
GROUPS = ("horizontal-only", "3D")
MAX_ITER = 1000
WALL_TIME_S = 60.0


def fingerprint(problems, i: int) -> list[float]:
    """Leg start and end (m) and the number of real prisms of member ``i``, rounded."""
    leg, room = problems.leg, problems.room
    import numpy as np

    values = [*np.asarray(leg.start[i]), *np.asarray(leg.end[i]), float(room.mask[i].sum())]
    return [round(float(v), 9) for v in values]


def read_labels(path: Path = LABELS) -> dict[tuple[str, int], dict]:
    """The labels written so far, keyed by ``(group, index)``."""
    if not path.exists():
        return {}
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {(r["group"], int(r["index"])): r for r in rows}


def label_case(problem, config, group: str, index: int, info, fingerprint_: list,
               wall_time_s: float | None = WALL_TIME_S) -> dict:
    """One case's label (see the module docstring); ``wall_time_s`` limits each start."""
    import numpy as np

    from jaxavoid import verify
    from jaxavoid.nlp import seeds
    from jaxavoid.solver import reference

    row = dict(group=group, index=index, fingerprint=fingerprint_,
               expectation=info.expectation, max_wall_time_s=wall_time_s, starts=[])
    if info.expectation == "infeasible":
        row.update(verified=False, objective=None, best_start=None)
        return row
    guesses = seeds.seed_guesses(_batched(problem), config)[0]
    best = None
    for kind, guess in zip(seeds.default_seeds(config), guesses, strict=True):
        t0 = time.perf_counter()
        sol = reference.solve_ipopt(problem, config, init=guess, max_iter=MAX_ITER,
                                    max_wall_time=wall_time_s)
        report = verify(problem, sol.positions, sol.tf, tol=1e-4, rel_tol=1e-4)
        ok = bool(report.passed) and bool(np.isfinite(sol.objective))
        row["starts"].append(dict(start=kind, status=sol.status, verified=ok,
                                  objective=float(sol.objective), iterations=sol.iterations,
                                  seconds=round(time.perf_counter() - t0, 2)))
        if ok:
            best = (kind, float(sol.objective))
            break
    row.update(verified=best is not None, objective=None if best is None else best[1],
               best_start=None if best is None else best[0])
    return row


def _batched(problem):
    import jax

    return jax.tree_util.tree_map(lambda a: a[None], problem)


def compare(labels: dict) -> dict:
    """Our solver on the labelled cases: one row per case and mode (see the module docstring)."""
    import numpy as np

    from jaxavoid import batch
    from jaxavoid.batch.trees import take
    from jaxavoid.campaign import dense, generator
    from jaxavoid.solver.solution import Status

    rows = []
    for group in GROUPS:
        index = sorted(i for g, i in labels if g == group)
        if not index:
            continue
        problems, config, infos = generator.generate(max(index) + 1, 0,
                                                     horizontal_only=group != "3D")
        problems = take(problems, np.asarray(index))
        for mode in ("single", "multi"):
            t0 = time.perf_counter()
            sol = (batch.solve_batch(problems, config).solution if mode == "single"
                   else batch.multistart(problems, config).best)
            seconds = (time.perf_counter() - t0) / len(index)
            for j, i in enumerate(index):
                label = labels[(group, i)]
                status = Status(int(np.asarray(sol.status)[j])).name
                ok = None
                if status == "CONVERGED":
                    report = dense.dense_check(take(problems, j), np.asarray(sol.positions)[j],
                                               float(np.asarray(sol.tf)[j]))
                    ok = report.passed(1e-3)
                rows.append(dict(group=group, mode=mode, index=i, status=status, dense_ok=ok,
                                 expectation=infos[i].expectation,
                                 ipopt_verified=label["verified"],
                                 ipopt_objective=label["objective"],
                                 objective=float(np.asarray(sol.objective)[j]),
                                 seconds=seconds))
    return dict(rows=rows)


def _share(k: int, n: int) -> str:
    return f"{k} / {n}" + (f" = {k / n:.1%}" if n else "")


def markdown(out: dict, labels: dict) -> str:
    """The report of :func:`compare`."""
    import numpy as np

    lines = ["# Solver campaign against IPOPT labels (`bench/campaign_labels.py --compare`)", "",
             f"{len(labels)} labelled cases of `bench/solver_campaign.py`'s draw "
             f"(`bench/results/campaign_labels.jsonl`; IPOPT from the seeds in order, stopping "
             f"at the first verified plan, {MAX_ITER} iterations each). Every CONVERGED plan is "
             "checked by `jaxavoid.campaign.dense` (tolerance 1e-3 m).", "",
             "| group | mode | labelled | IPOPT verified | ours CONVERGED there | target | "
             "false successes | infeasible by construction: statuses | objective vs IPOPT: "
             "within 0.1 % / better / worse | median gap | s per case (compile included) |",
             "|---|---|---:|---:|---:|---:|---:|---|---|---:|---:|"]
    for group in GROUPS:
        for mode, target in (("single", "97 %"), ("multi", "99 %")):
            rows = [r for r in out["rows"] if r["group"] == group and r["mode"] == mode]
            if not rows:
                continue
            verified = [r for r in rows if r["ipopt_verified"]]
            ours = [r for r in verified if r["status"] == "CONVERGED"]
            false = [r for r in rows if r["status"] == "CONVERGED"
                     and (r["expectation"] == "infeasible" or not r["dense_ok"])]
            infeasible = {}
            for r in rows:
                if r["expectation"] == "infeasible":
                    infeasible[r["status"]] = infeasible.get(r["status"], 0) + 1
            gaps = np.array([(r["objective"] - r["ipopt_objective"])
                             / max(abs(r["ipopt_objective"]), 1e-9) for r in ours])
            near = int(np.sum(np.abs(gaps) <= 1e-3))
            better = int(np.sum(gaps < -1e-3))
            worse = int(np.sum(gaps > 1e-3))
            median = f"{np.median(gaps):+.2%}" if gaps.size else "-"
            lines.append(f"| {group} | {mode} | {len(rows)} | {len(verified)} | "
                         f"{_share(len(ours), len(verified))} | {target} | {len(false)} | "
                         f"{infeasible or '-'} | {near} / {better} / {worse} | {median} | "
                         f"{rows[0]['seconds']:.3f} |")
    missed = [r for r in out["rows"] if r["ipopt_verified"] and r["status"] != "CONVERGED"]
    lines += ["", "Cases IPOPT verified that ours did not solve (group, mode, index, status):",
              ""] + [f"- {r['group']} {r['mode']} {r['index']}: {r['status']}"
                     for r in missed] + (["- none"] if not missed else []) + [""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=1000, help="cases to label per group")
    parser.add_argument("--hours", type=float, default=24.0, help="stop after this long")
    parser.add_argument("--out", type=Path, default=LABELS)
    parser.add_argument("--shard", default="0/1",
                        help="K/N: label only the cases whose index is K modulo N")
    parser.add_argument("--compare", action="store_true",
                        help="solve the labelled cases; write campaign_labels.md and .json")
    args = parser.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    if args.compare:
        labels = read_labels(args.out)
        out = compare(labels)
        text = markdown(out, labels)
        print(text)
        (args.out.parent / "campaign_labels.md").write_text(text)
        (args.out.parent / "campaign_labels.json").write_text(json.dumps(out, indent=1) + "\n")
        return
    from jaxavoid.batch.trees import take
    from jaxavoid.campaign import generator

    try:
        shard, shards = (int(v) for v in args.shard.split("/"))
    except ValueError:
        parser.error(f"--shard {args.shard!r}: expected K/N, two integers")
    if not 0 <= shard < shards:
        parser.error(f"--shard {args.shard!r}: K must be in 0..N-1")
    draws = {g: generator.generate(args.cases, 0, horizontal_only=g != "3D") for g in GROUPS}
    done = read_labels(args.out)
    t_end = time.perf_counter() + 3600.0 * args.hours
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for index in range(shard, args.cases, shards):
        for group in GROUPS:
            problems, config, infos = draws[group]
            fp = fingerprint(problems, index)
            old = done.get((group, index))
            if old is not None:
                if old["fingerprint"] != fp:
                    raise SystemExit(f"{args.out}: case {group} {index} has another "
                                     "fingerprint: the generator changed; relabel")
                continue
            if time.perf_counter() > t_end:
                return
            row = label_case(take(problems, index), config, group, index, infos[index], fp)
            with args.out.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(group, index, row["verified"], row["best_start"],
                  sum(s["seconds"] for s in row["starts"]), flush=True)


if __name__ == "__main__":
    main()
