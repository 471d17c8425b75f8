"""Fuzzed inputs: how many corrupt files get a clear typed error (:mod:`jaxavoid.campaign.inputs`).

Corrupt variants of every shipped scenario (paper cases and ``extra/``) and corrupt point
clouds go through what the project does before it flies or scans: ``load_scenario``, the
pre-flight route check and the problem checks; ``read_cloud``. Each answer is classified as
accepted, a typed error (a ``JaxavoidError`` naming the file and field), or an untyped error
(a defect). Target: 100 % typed errors or valid accepts, no untyped error.

    python bench/inputs.py                 # 300 variants per scenario file, 1000 clouds
    python bench/inputs.py --quick         # 30 and 100 (prints only)

Writes ``bench/results/inputs.md``. Inputs not tried: 50 M-point clouds (memory, not parsing),
CSV and JSON inputs (the project reads none from users yet).
"""

from __future__ import annotations

import argparse
import collections
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"


def run(per_file: int, clouds: int, seed: int) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxavoid.campaign import inputs
    from jaxavoid.world.scenario import SCENARIO_DIR

    files = sorted(p for p in SCENARIO_DIR.glob("**/*.toml")
                   if not {"rooms", "vehicles", "fleet"} & set(p.parts))
    rng = np.random.default_rng(seed)
    kinds: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    untyped, accepted = [], collections.Counter()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "fuzzed.toml"
        for path in files:
            for label, text in inputs.scenario_mutants(path, rng, per_file):
                out.write_text(text)
                error = inputs.check_scenario(out)
                outcome = inputs.classify(error)
                kind = label.split(" at ")[0].split(" beside ")[0]
                kind = "waypoint inside a prism" if "inside prism" in kind else kind
                kind = "syntax error" if kind.startswith("syntax") else kind
                kind = "truncated" if kind.startswith("truncated") else kind
                kind = "deleted key" if kind.startswith("deleted") else kind
                kinds["scenario: " + kind][outcome] += 1
                if outcome == "untyped error":
                    untyped.append(f"{path.name}: {label}: {error!r}")
                elif outcome == "accepted":
                    accepted[f"{kind}"] += 1
        for i, (label, suffix, data) in enumerate(inputs.cloud_mutants(rng, clouds)):
            path = Path(tmp) / f"cloud{i}{suffix}"
            path.write_bytes(data)
            error = inputs.check_cloud(path)
            outcome = inputs.classify(error)
            kinds["cloud: " + label][outcome] += 1
            if outcome == "untyped error":
                untyped.append(f"cloud {label}: {error!r}")
            path.unlink()
    return dict(kinds=kinds, untyped=untyped, files=[p.name for p in files],
                wall_s=time.perf_counter() - t0)


def markdown(out: dict, command: str) -> str:
    total = collections.Counter()
    for c in out["kinds"].values():
        total.update(c)
    n = sum(total.values())
    rows = ["| input | tried | accepted | typed error | untyped error |",
            "|---|---:|---:|---:|---:|"]
    for kind in sorted(out["kinds"]):
        c = out["kinds"][kind]
        rows.append(f"| {kind} | {sum(c.values())} | {c['accepted']} | {c['typed error']} | "
                    f"{c['untyped error']} |")
    clear = (total["accepted"] + total["typed error"]) / max(n, 1)
    return "\n".join([
        "# Fuzzed inputs (`bench/inputs.py`)", "",
        f"`{command}` on {platform.platform()}, {out['wall_s']:.1f} s: {n} inputs, variants of "
        f"{len(out['files'])} scenario files and corrupt point clouds. **{clear:.1%} answered "
        f"clearly** (accepted as valid, or a typed error naming the file and field; target "
        f"100 %), {total['untyped error']} untyped errors.", "",
        "Accepted variants are valid files: a deleted key with a default, a truncation or a "
        "syntax error inside a comment or string that leaves valid TOML, a zero or negative "
        "velocity, an empty obstacle list, or a cloud whose NaN rows leave enough finite "
        "points.", "",
        *rows, "",
        "## Untyped errors", "", *([f"- {u}" for u in out["untyped"]] or ["- none"]), ""])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-file", type=int, default=300)
    parser.add_argument("--clouds", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    per_file, clouds = (30, 100) if args.quick else (args.per_file, args.clouds)
    out = run(per_file, clouds, args.seed)
    command = "python bench/inputs.py" + (" --quick" if args.quick else "")
    text = markdown(out, command)
    print(text)
    if not args.quick:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "inputs.md").write_text(text)
        (RESULTS / "inputs.json").write_text(json.dumps(
            {k: v for k, v in out.items() if k != "files"} | {"command": command},
            indent=1, default=dict) + "\n")


if __name__ == "__main__":
    main()
