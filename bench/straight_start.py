"""Reliability of the straight-line start against IPOPT's, on seeded random rooms.

The labelled set is ``random_problems(N, seed, min_boxes=3, max_boxes=15, blocked=0.3)`` at
nstep 50: 3-15 boxes beside four walls, about 30 % of the legs with the straight line through
an inflated box, one crossing obstacle. ``--label`` solves each with CasADi+IPOPT
(:func:`jaxavoid.solver.reference.solve_ipopt`, straight-line start, 1000 iterations) and
writes whether the plan passes the exact verifier (tolerance 1e-4) to
``tests/data/reliability_labels.json``, with a fingerprint of every problem (leg end points,
box count) so a change of the generator is caught. IPOPT takes 10-100 s per problem.

Without ``--label`` the labelled set is solved in one ``solve_batch`` call and compared:

- the fraction of the IPOPT-verified problems our straight-line start solves (CONVERGED), on
  all of them and on those whose straight line passes through a box;
- false successes: CONVERGED members whose plan fails the exact verifier (must be 0);
- the objective against IPOPT's where both succeed (different local optima are possible:
  detours to the other side of a box).

    python bench/straight_start.py            # compare; writes bench/results/straight_start.md
    python bench/straight_start.py --label    # relabel with IPOPT (about an hour)
    python bench/straight_start.py --candidate-prisms 4   # another broad phase; prints only
    python bench/straight_start.py --no-restarts          # one start per problem; prints only

The straight-line start is ``solve``'s default: a start that ends INFEASIBLE restarts from the
detour seeds (``SolverOptions.restart_seeds``); the table counts the members that needed it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
LABELS = ROOT / "tests" / "data" / "reliability_labels.json"
RESULTS = ROOT / "bench" / "results"
TARGET = 0.97


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def labelled_problems(count: int, seed: int):
    """The seeded problem set, its config and scenes."""
    from jaxavoid import batch

    return batch.random_problems(count, seed=seed, nstep=50, min_boxes=3, max_boxes=15,
                                 blocked=0.3)


def fingerprint(problems, i: int) -> list[float]:
    """Leg start and end (m) and the number of boxes of member ``i``, rounded to 1e-9."""
    leg, room = problems.leg, problems.room
    values = [*np.asarray(leg.start[i]), *np.asarray(leg.end[i]), float(room.mask[i].sum())]
    return [round(float(v), 9) for v in values]


def label(count: int, seed: int) -> None:
    """Solves every problem with IPOPT and writes the labels."""
    from jaxavoid import batch, verify
    from jaxavoid.solver import reference

    _jax()
    problems, config, scenes = labelled_problems(count, seed)
    rows = []
    for i in range(count):
        p = batch.take(problems, i)
        t0 = time.perf_counter()
        sol = reference.solve_ipopt(p, config, max_iter=1000)
        report = verify(p, sol.positions, sol.tf, tol=1e-4, rel_tol=1e-4)
        rows.append(dict(i=i, fingerprint=fingerprint(problems, i), success=bool(sol.success),
                         verified=bool(report.passed), objective=float(sol.objective),
                         blocked=bool(scenes[i].line_blocked),
                         seconds=round(time.perf_counter() - t0, 1)))
        print(json.dumps(rows[-1]), flush=True)
    LABELS.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(count=count, seed=seed, nstep=config.nstep, generator=(
        "jaxavoid.batch.random_problems(count, seed, nstep=50, min_boxes=3, max_boxes=15, "
        "blocked=0.3)"), reference="solve_ipopt(max_iter=1000), verify(tol=1e-4)")
    LABELS.write_text(json.dumps(dict(meta=meta, rows=rows), indent=1) + "\n")


def compare(candidate_prisms: int | None = None, restarts: bool = True) -> dict:
    """Solves the labelled set in one batch and compares with the labels (with
    ``candidate_prisms`` broad-phase candidates per segment instead of the default, and without
    restarts unless ``restarts``)."""
    from jaxavoid import SolverOptions, batch, verify

    jax = _jax()
    data = json.loads(LABELS.read_text())
    meta, rows = data["meta"], data["rows"]
    problems, config, scenes = labelled_problems(meta["count"], meta["seed"])
    for row in rows:
        if fingerprint(problems, row["i"]) != row["fingerprint"]:
            raise SystemExit(f"problem {row['i']} differs from its label: the generator changed;"
                             " relabel with --label")
    if candidate_prisms is not None:
        config = dataclasses.replace(config, candidate_prisms=candidate_prisms)
    t0 = time.perf_counter()
    options = None if restarts else SolverOptions(restart_seeds=())
    res = batch.solve_batch(problems, config, options)
    wall = time.perf_counter() - t0
    sol = res.solution
    status = np.asarray(sol.status)
    converged = status == 0
    check = jax.jit(jax.vmap(lambda p, x, t: verify(p, x, t).passed))
    passed = np.asarray(check(problems, np.nan_to_num(sol.positions), np.nan_to_num(sol.tf)))
    verified = np.array([r["verified"] for r in rows])
    blocked = np.array([r["blocked"] for r in rows])
    ipopt_obj = np.array([r["objective"] for r in rows])
    both = converged & verified
    gap = (np.asarray(sol.objective)[both] - ipopt_obj[both]) / np.maximum(np.abs(ipopt_obj[both]),
                                                                          1e-9)
    from jaxavoid import Status

    out = dict(
        problems=len(rows), ipopt_verified=int(verified.sum()),
        ours_on_verified=int((converged & verified).sum()),
        rate=float((converged & verified).sum() / verified.sum()),
        blocked_verified=int((verified & blocked).sum()),
        ours_on_blocked=int((converged & verified & blocked).sum()),
        false_successes=int((converged & ~passed).sum()),
        ours_where_ipopt_failed=int((converged & ~verified).sum()),
        converged_after_restart=int((converged & (np.asarray(sol.starts) > 1)).sum()),
        failures=[dict(i=int(i), status=Status(int(status[i])).name, blocked=bool(blocked[i]))
                  for i in np.flatnonzero(verified & ~converged)],
        statuses=dict(Counter(Status(int(s)).name for s in status)),
        objective_worse_than_ipopt=int(np.sum(gap > 1e-3)),
        objective_better_than_ipopt=int(np.sum(gap < -1e-3)),
        objective_within_0p1_percent=int(np.sum(np.abs(gap) <= 1e-3)),
        wall_s=wall, target=TARGET)
    return out


def markdown(out: dict, command: str) -> str:
    fails = ", ".join(f"{f['i']} ({f['status']}{', line blocked' if f['blocked'] else ''})"
                      for f in out["failures"]) or "none"
    return "\n".join([
        "# Reliability of the straight-line start (`bench/straight_start.py`)", "",
        f"`{command}`: {out['problems']} seeded random rooms "
        "(`random_problems(120, seed=11, min_boxes=3, max_boxes=15, blocked=0.3)`, nstep 50), "
        "IPOPT labels in `tests/data/reliability_labels.json`.", "",
        "| measure | value | target |", "|---|---:|---:|",
        f"| IPOPT straight start verified | {out['ipopt_verified']} / {out['problems']} | |",
        f"| ours CONVERGED on those | {out['ours_on_verified']} / {out['ipopt_verified']} = "
        f"**{out['rate']:.1%}** | ≥ {out['target']:.0%} |",
        f"| of which the straight line passes through a box | {out['ours_on_blocked']} / "
        f"{out['blocked_verified']} | |",
        f"| false successes (CONVERGED, exact verifier fails) | {out['false_successes']} | 0 |",
        f"| ours CONVERGED where IPOPT's plan failed | {out['ours_where_ipopt_failed']} | |",
        f"| CONVERGED after a restart from a detour seed | {out['converged_after_restart']} | |",
        f"| objective within 0.1 % of IPOPT / better / worse | "
        f"{out['objective_within_0p1_percent']} / {out['objective_better_than_ipopt']} / "
        f"{out['objective_worse_than_ipopt']} | |",
        f"| wall time of the batch (compile included) | {out['wall_s']:.1f} s | |", "",
        f"Statuses: {out['statuses']}. Not solved: {fails}.", ""])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--label", action="store_true", help="relabel with IPOPT")
    parser.add_argument("--no-restarts", action="store_true",
                        help="one start per problem (prints only)")
    parser.add_argument("--count", type=int, default=120)
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--candidate-prisms", type=int, default=None,
                        help="broad-phase candidates per segment (prints only; the results "
                             "files keep the default configuration)")
    args = parser.parse_args()
    if args.label:
        label(args.count, args.seed)
        return
    out = compare(args.candidate_prisms, restarts=not args.no_restarts)
    print(json.dumps(out, indent=1))
    if args.candidate_prisms is not None or args.no_restarts:
        return
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "straight_start.json").write_text(json.dumps(out, indent=1) + "\n")
    (RESULTS / "straight_start.md").write_text(markdown(out, "python bench/straight_start.py"))


if __name__ == "__main__":
    main()
