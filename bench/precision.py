"""float32 against float64 on the paper's six cases x b in {0, 1, 10}, at one nstep.

For each case: the float32 status and iterations, the worst node violation, the objective's
relative difference from the float64 solve, and the exact clearances of the float32 plan.

    python bench/precision.py --nstep 50     # writes bench/results/precision_50.md
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jaxavoid as ja  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nstep", type=int, default=50)
    args = parser.parse_args()
    lines = [f"# float32 against float64 (`python bench/precision.py --nstep {args.nstep}`)", "",
             "| scenario | b | float32 status | it | violation | objective vs float64 | "
             "prism clearance m | obstacle clearance m |",
             "|---|---:|---|---:|---:|---:|---:|---:|"]
    converged = total = 0
    for scenario in ja.paper_scenarios():
        config = scenario.config(args.nstep)
        for b in (0.0, 1.0, 10.0):
            single = ja.solve(scenario.problem(a=1.0, b=b, dtype="float32"), config)
            double = ja.solve(scenario.problem(a=1.0, b=b), config)
            rel = abs(float(single.objective) - float(double.objective)) / abs(
                float(double.objective))
            status = ja.Status(int(single.status)).name
            converged += status == "CONVERGED"
            total += 1
            lines.append(f"| {scenario.name} | {b:g} | {status} | {int(single.iterations)} | "
                         f"{float(single.violation):.1e} | {rel:.1e} | "
                         f"{float(single.min_prism_clearance):.4f} | "
                         f"{float(single.min_obstacle_clearance):.4f} |")
            print(lines[-1], flush=True)
    lines += ["", f"float32 converged {converged} / {total} (objective differences are of "
              "converged plans; a non-converged plan's objective is its last iterate's).", ""]
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"precision_{args.nstep}.md").write_text("\n".join(lines))


if __name__ == "__main__":
    main()
