"""Batch throughput, iteration policy and multi-start: jaxavoid.batch against CasADi + IPOPT.

Three studies, all on seeded random problems (:func:`jaxavoid.batch.random_problems`: random
rooms with columns and low furniture, a leg across, one crossing obstacle; 3D flight) so that
every batch member is a different problem of one static shape:

1. **throughput**: solves per second of :func:`jaxavoid.batch.solve_batch` against the batch size
   (1, 4, 16, ... up to ``--max-batch``, at most 4096) at each ``--nstep`` (25, 50, 100), next
   to sequential IPOPT solves (:func:`jaxavoid.reference.solve_ipopt`, straight-line start) of
   the first ``--ipopt-count`` problems of the same batch, timed in the same run. Compilation
   is measured apart: every lane-pool shape is compiled first by solving obstacle-free copies
   of the problems (``compile_s``), then the real batch is timed (``wall_s``, from the call
   to numpy results). ``peak_mb`` is the process's ``ru_maxrss`` after the row; each nstep
   runs in its own subprocess with batch sizes in increasing order, so the value is the peak
   of that nstep's runs so far, which the largest batch dominates;
2. **policy**: the lane scheduler at several slice lengths against a plain ``vmap`` of the
   solve (``while_loop`` until the slowest member is done, in chunks of the same width): lane
   iterations executed, iterations needed, wall time, converged fraction, and the fraction a
   fixed iteration cap would leave unconverged;
3. **multistart**: the best verified plan of :func:`jaxavoid.batch.multistart` (line, left,
   right, over, slow) against one IPOPT solve from the straight line on the same NLP; an IPOPT
   answer counts only if it passes :func:`jaxavoid.verify.verify` at tolerance 1e-4 (jaxavoid's
   own plans pass at 1e-5); objectives within 1e-4 (relative) count as equal. These problems
   put the furniture near the leg (``clutter="leg"``), where the side of a detour matters.

Threads: ``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`` and
``OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=MKL_NUM_THREADS=1`` are set before jax is imported (in
this process and the subprocesses), so XLA and IPOPT/MUMPS each compute on one thread and the
comparison is one core against one core. ``--host-devices N`` adds
``--xla_force_host_platform_device_count=N`` to shard the batch over N CPU devices.

    python bench/batch.py --quick                  # reduced run (minutes)
    python bench/batch.py --max-batch 4096         # full run (hours on a CPU)
"""

from __future__ import annotations

import os
import sys

_THREADS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def _set_threads(host_devices: int = 1) -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if "intra_op_parallelism_threads" not in flags:
        flags = f"{flags} {_THREADS}".strip()
    if host_devices > 1 and "xla_force_host_platform_device_count" not in flags:
        flags = f"{flags} --xla_force_host_platform_device_count={host_devices}"
    os.environ["XLA_FLAGS"] = flags
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


if __name__ == "__main__":
    _hd = 1
    for i, a in enumerate(sys.argv):
        if a == "--host-devices" and i + 1 < len(sys.argv):
            _hd = int(sys.argv[i + 1])
    _set_threads(_hd)

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
BATCHES = (1, 4, 16, 64, 256, 1024, 4096)
IPOPT_VERIFY_TOL = 1e-4  # IPOPT's own constraint tolerance is looser than jaxavoid's 1e-5
EQUAL_RTOL = 1e-4  # objectives closer than this (relative) count as equal: both stop at ~1e-5


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _free(problems):
    """Obstacle-free copies (quick to solve): used to compile every lane-pool shape."""
    obs = problems.obstacles
    return problems._replace(obstacles=obs._replace(mask=np.zeros_like(obs.mask)))


def _ipopt_runs(problems, config, count):
    from jaxavoid import batch
    from jaxavoid.nlp.verifier import verify
    from jaxavoid.solver import reference

    jax = _jax()
    check = jax.jit(lambda p, x, t: verify(p, x, t, tol=IPOPT_VERIFY_TOL,
                                           rel_tol=IPOPT_VERIFY_TOL).passed)
    out = []
    for i in range(count):
        p = batch.take(problems, i)
        t0 = time.perf_counter()
        sol = reference.solve_ipopt(p, config)
        wall = time.perf_counter() - t0
        ok = bool(check(p, sol.positions, sol.tf)) if sol.success else False
        out.append(dict(success=bool(sol.success), verified=ok, objective=float(sol.objective),
                        solve_s=float(sol.solve_time_s), wall_s=wall,
                        build_s=float(sol.build_time_s), iterations=int(sol.iterations)))
    return out


# ----------------------------------------------------------------------------- 1. throughput


def throughput_rows(nstep, batches, ipopt_count, seed, slice_iters, devices):
    """Rows of study 1 for one nstep (run in a subprocess: clean ru_maxrss)."""
    from jaxavoid import batch

    jax = _jax()
    top = max(batches)
    problems, config, _ = batch.random_problems(top, seed=seed, nstep=nstep)
    ipopt = _ipopt_runs(problems, config, min(ipopt_count, top))
    ipopt_build = max(r["build_s"] for r in ipopt)
    rows = []
    for size in batches:
        sub = batch.take(problems, np.arange(size))
        policy = batch.IterationPolicy(chunk_size=size, slice_iters=slice_iters, min_lanes=1)
        t0 = time.perf_counter()
        free = _free(sub)
        for lanes in policy.ladder(len(jax.local_devices()) if devices is None else devices):
            warm = batch.take(free, np.arange(lanes) % size)
            batch.solve_batch(warm, config, policy=batch.IterationPolicy(
                chunk_size=lanes, slice_iters=slice_iters, compact_below=0.0), devices=devices)
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = batch.solve_batch(sub, config, policy=policy, devices=devices)
        wall = time.perf_counter() - t0
        k = min(size, len(ipopt))
        ip = ipopt[:k]
        ip_rate = k / sum(r["solve_s"] for r in ip)
        ip_wall_rate = k / sum(r["wall_s"] for r in ip)
        conv = res.converged
        st = res.stats
        rows.append(dict(
            nstep=nstep, batch=size, solves_per_s=size / wall, wall_s=wall, compile_s=compile_s,
            ipopt_solves_per_s=ip_rate, ipopt_wall_solves_per_s=ip_wall_rate, ipopt_count=k,
            ipopt_build_s=ipopt_build, speedup=(size / wall) / ip_rate, peak_mb=_rss_mb(),
            converged_fraction=float(conv.mean()),
            ipopt_success_fraction=float(np.mean([r["success"] for r in ip])),
            ipopt_verified_fraction=float(np.mean([r["verified"] for r in ip])),
            mean_iterations=float(np.mean(res.solution.iterations)),
            ipopt_mean_iterations=float(np.mean([r["iterations"] for r in ip])),
            calls=st.calls, lane_efficiency=st.efficiency, pools=list(st.pools),
            devices=len(jax.local_devices()) if devices is None else devices,
        ))
        print(json.dumps(rows[-1]), flush=True)
    return rows


# ----------------------------------------------------------------------------- 2. policy


def policy_study(nstep, count, lanes, slices, seed):
    import jax.numpy as jnp

    from jaxavoid import batch
    from jaxavoid.solver import interior as solver
    from jaxavoid.solver.solution import SolverOptions, Status

    jax = _jax()
    problems, config, _ = batch.random_problems(count, seed=seed, nstep=nstep)
    options = SolverOptions()
    out = {"nstep": nstep, "members": count, "lanes": lanes, "runs": []}

    plain = jax.jit(jax.vmap(lambda p: solver._solve(p, config, options, None)))
    # compile on obstacle-free copies, then time
    plain(jax.tree_util.tree_map(jnp.asarray, batch.take(_free(problems), np.arange(lanes))))
    t0 = time.perf_counter()
    its, sts, objs, trips = [], [], [], 0
    for a in range(0, count, lanes):
        idx = np.arange(a, a + lanes) % count
        sol = jax.device_get(plain(jax.tree_util.tree_map(jnp.asarray, batch.take(problems, idx))))
        n_real = min(lanes, count - a)
        it = np.asarray(sol.iterations)[:n_real]
        st = np.asarray(sol.status)[:n_real]
        need = np.asarray(sol.iterations) + (np.asarray(sol.status) == Status.CONVERGED)
        trips += lanes * int(min(need.max(), options.max_iter))
        its.append(it)
        sts.append(st)
        objs.append(np.asarray(sol.objective)[:n_real])
    wall = time.perf_counter() - t0
    it = np.concatenate(its)
    st = np.concatenate(sts)
    obj = np.concatenate(objs)
    conv = st == Status.CONVERGED
    useful = int(np.sum(it + conv))
    caps = {}
    for cap in (20, 30, 40, 50, 75, 100):  # among the members the full budget converges
        caps[str(cap)] = float(np.mean(it[conv] >= cap)) if conv.any() else None
    out["plain_status_counts"] = {Status(k).name: int(np.sum(st == k)) for k in np.unique(st)}
    out["runs"].append(dict(method="plain vmap (one while_loop per chunk)", slice_iters=None,
                            wall_s=wall, lane_iterations=trips, useful_iterations=useful,
                            efficiency=useful / trips, converged_fraction=float(conv.mean()),
                            max_objective_diff=0.0))
    out["unconverged_at_fixed_cap"] = caps
    out["iterations"] = dict(median=float(np.median(it[conv])) if conv.any() else None,
                             p90=float(np.percentile(it[conv], 90)) if conv.any() else None,
                             max=int(it[conv].max()) if conv.any() else None)
    print(json.dumps(out["runs"][-1]), flush=True)
    # Cost of one call beyond its iterations (start, objective, exact verification), in
    # iterations: time k1 and k2 iterations of the vmapped solve on the same lanes.
    sub = jax.tree_util.tree_map(jnp.asarray, batch.take(problems, np.arange(lanes) % count))
    times = {}
    for k in (1, 6):
        opts_k = SolverOptions(max_iter=k, stall_iters=1000)
        fk = jax.jit(jax.vmap(lambda p, o=opts_k: solver._solve(p, config, o, None)))
        jax.block_until_ready(fk(sub))
        reps = []
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(fk(sub))
            reps.append(time.perf_counter() - t0)
        times[k] = min(reps)
    per_iter = (times[6] - times[1]) / 5
    out["call_overhead_iterations"] = (times[1] - per_iter) / per_iter
    out["seconds_per_lane_iteration"] = per_iter / lanes
    print(json.dumps({"call_overhead_iterations": out["call_overhead_iterations"],
                      "seconds_per_lane_iteration": out["seconds_per_lane_iteration"]}), flush=True)
    for sl in slices:
        policy = batch.IterationPolicy(chunk_size=lanes, slice_iters=sl, min_lanes=1)
        free = _free(problems)
        for size in policy.ladder():
            batch.solve_batch(batch.take(free, np.arange(size) % count), config,
                              policy=batch.IterationPolicy(chunk_size=size, slice_iters=sl,
                                                           compact_below=0.0))
        t0 = time.perf_counter()
        res = batch.solve_batch(problems, config, policy=policy)
        wall = time.perf_counter() - t0
        ok = res.converged & conv
        diff = float(np.max(np.abs(res.solution.objective[ok] - obj[ok]) /
                            np.maximum(1.0, np.abs(obj[ok])))) if ok.any() else None
        s = res.stats
        out["runs"].append(dict(method=f"scheduler, slice {sl}", slice_iters=sl, wall_s=wall,
                                lane_iterations=s.lane_iterations,
                                useful_iterations=s.useful_iterations, efficiency=s.efficiency,
                                converged_fraction=float(res.converged.mean()),
                                max_objective_diff=diff, calls=s.calls, pools=list(s.pools),
                                status_changes=int(np.sum(res.solution.status != st)),
                                status_counts={Status(k).name: int(np.sum(res.solution.status == k))
                                               for k in np.unique(res.solution.status)}))
        print(json.dumps(out["runs"][-1]), flush=True)
    return out


# ----------------------------------------------------------------------------- 3. multistart


def multistart_study(nstep, count, lanes, seed, slice_iters, clutter, horizontal_only):
    from jaxavoid import batch

    problems, config, scenes = batch.random_problems(count, seed=seed, nstep=nstep,
                                                     clutter=clutter,
                                                     horizontal_only=horizontal_only)
    t0 = time.perf_counter()
    ms = batch.multistart(problems, config, policy=batch.IterationPolicy(
        chunk_size=lanes, slice_iters=slice_iters, min_lanes=1))
    ms_wall = time.perf_counter() - t0
    ip = _ipopt_runs(problems, config, count)
    rows = []
    cats = dict(better=0, equal=0, worse=0, ms_only=0, ipopt_only=0, both_failed=0)
    gains = []
    for i in range(count):
        obj_ms = float(ms.best.objective[i]) if ms.converged[i] else None
        r = ip[i]
        obj_ip = r["objective"] if r["verified"] else None
        if obj_ms is None and obj_ip is None:
            cat = "both_failed"
        elif obj_ip is None:
            cat = "ms_only"
        elif obj_ms is None:
            cat = "ipopt_only"
        else:
            tol = EQUAL_RTOL * max(1e-3, abs(obj_ip))
            cat = ("better" if obj_ms < obj_ip - tol else
                   "worse" if obj_ms > obj_ip + tol else "equal")
            if cat == "better":
                gains.append((obj_ip - obj_ms) / max(abs(obj_ip), 1e-9))
        cats[cat] += 1
        rows.append(dict(problem=i, category=cat, multistart_objective=obj_ms,
                         winning_seed=ms.seeds[ms.best_seed[i]] if ms.best_seed[i] >= 0 else None,
                         line_objective=(None if np.isnan(ms.line_objective[i])
                                         else float(ms.line_objective[i])),
                         ipopt_objective=r["objective"], ipopt_success=r["success"],
                         ipopt_verified=r["verified"], obstacle_speed=scenes[i].obstacle_speed))
    seeds_won = {s: int(np.sum(ms.best_seed == k)) for k, s in enumerate(ms.seeds)}
    line_conv = float(np.mean(np.isfinite(ms.line_objective)))
    return dict(nstep=nstep, problems=count, seeds=list(ms.seeds), categories=cats,
                horizontal_only=horizontal_only,
                relative_gain=dict(mean=float(np.mean(gains)) if gains else None,
                                   median=float(np.median(gains)) if gains else None,
                                   max=float(np.max(gains)) if gains else None),
                seeds_won=seeds_won, line_seed_converged_fraction=line_conv,
                multistart_converged_fraction=float(ms.converged.mean()),
                ipopt_verified_fraction=float(np.mean([r["verified"] for r in ip])),
                multistart_wall_s=ms_wall, multistart_stats=ms.batch.stats._asdict(),
                ipopt_total_solve_s=float(sum(r["solve_s"] for r in ip)), rows=rows)


# ----------------------------------------------------------------------------- report


def _markdown(report) -> str:
    lines = ["# Batch benchmark (`bench/batch.py`)", ""]
    m = report["meta"]
    lines += [f"Machine: {m['machine']}, {m['cpus']} CPUs visible, load average at start "
              f"{m['load_start']}, at end {m['load_end']}. JAX {m['jax']}, devices "
              f"{m['devices']}, code {m.get('git')}. Threads: {m['threads']}. Command: "
              f"`{m['command']}`.", ""]
    if m["load_start"] and m["load_start"][0] > m["cpus"]:
        lines += ["**The machine was shared and oversubscribed during this run: absolute times "
                  "are inflated; ratios measured in the same run are the meaningful figures.**", ""]
    rows = report.get("throughput", [])
    if rows:
        lines += ["## 1. Throughput", "",
                  "Random 3D problems, one different problem per batch member; IPOPT on the "
                  "first `ipopt_count` of them, sequentially, solver call only (its graph "
                  "build is excluded, as the JAX compile is).", "",
                  "| nstep | batch | solves/s | IPOPT solves/s | speedup | converged "
                  "| IPOPT verified | wall s | compile s | peak MB | lane eff. "
                  "| mean iters (IPOPT) |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in rows:
            lines.append(
                f"| {r['nstep']} | {r['batch']} | {r['solves_per_s']:.2f} | "
                f"{r['ipopt_solves_per_s']:.2f} | {r['speedup']:.2f} | "
                f"{r['converged_fraction']:.3f} | {r['ipopt_verified_fraction']:.3f} | "
                f"{r['wall_s']:.1f} | {r['compile_s']:.1f} | {r['peak_mb']:.0f} | "
                f"{r['lane_efficiency']:.2f} | {r['mean_iterations']:.1f} "
                f"({r['ipopt_mean_iterations']:.1f}) |")
        lines.append("")
    pol = report.get("policy")
    if pol:
        lines += ["## 2. Iteration policy", "",
                  f"{pol['members']} random problems at nstep {pol['nstep']}, {pol['lanes']} "
                  f"lanes. Iterations of the converged members: median "
                  f"{pol['iterations']['median']}, 90th percentile {pol['iterations']['p90']}, "
                  f"max {pol['iterations']['max']}.", "",
                  "| method | wall s | lane iterations | needed | efficiency | converged | "
                  "max rel. objective diff to plain |", "|---|---:|---:|---:|---:|---:|---:|"]
        for r in pol["runs"]:
            d = r["max_objective_diff"]
            lines.append(f"| {r['method']} | {r['wall_s']:.1f} | {r['lane_iterations']} | "
                         f"{r['useful_iterations']} | {r['efficiency']:.2f} | "
                         f"{r['converged_fraction']:.3f} | "
                         f"{'-' if d is None else f'{d:.1e}'} |")
        if "call_overhead_iterations" in pol:
            lines += ["", f"One call of the vmapped `solver._solve` costs, beyond its iterations, "
                      f"as much as {pol['call_overhead_iterations']:.1f} iterations (start, "
                      f"objective, exact verification): the scheduler therefore iterates in "
                      f"slices and verifies each member once. One lane-iteration takes "
                      f"{1e3 * pol['seconds_per_lane_iteration']:.2f} ms."]
        lines += ["", "Of the members the plain run converges, the fraction a fixed iteration cap "
                  "would cut off: " + ", ".join(
                      f"{k}: {v:.1%}" for k, v in pol["unconverged_at_fixed_cap"].items()) +
                  f". Plain run statuses: {pol.get('plain_status_counts')}.", ""]
    for key, title in (("multistart", "3D flight"), ("multistart_2d", "horizontal-only flight")):
        ms = report.get(key)
        if not ms:
            continue
        c = ms["categories"]
        g = ms["relative_gain"]
        lines += [f"## 3. Multi-start against one IPOPT start ({title})", "",
                  f"{ms['problems']} random problems at nstep {ms['nstep']}, seeds "
                  f"{', '.join(ms['seeds'])}. IPOPT from the straight line, counted only when "
                  "verified.", "",
                  "| multi-start better | equal | worse | only multi-start verified | only IPOPT "
                  "| both failed |", "|---:|---:|---:|---:|---:|---:|",
                  f"| {c['better']} | {c['equal']} | {c['worse']} | {c['ms_only']} | "
                  f"{c['ipopt_only']} | {c['both_failed']} |", ""]
        if g["mean"] is not None:
            lines.append(f"Where multi-start is better, the objective is lower by "
                         f"{g['median']:.1%} (median), {g['mean']:.1%} (mean), "
                         f"{g['max']:.1%} (max) of IPOPT's.")
        for r in ms["rows"]:
            if r["category"] != "equal":
                lines.append(f"- problem {r['problem']} ({r['category']}): multi-start "
                             f"{r['multistart_objective']} (seed {r['winning_seed']}), line seed "
                             f"{r['line_objective']}, IPOPT {r['ipopt_objective']:.6g} "
                             f"(verified {r['ipopt_verified']})")
        lines += ["", f"Converged: multi-start {ms['multistart_converged_fraction']:.1%}, its line "
                  f"seed alone {ms['line_seed_converged_fraction']:.1%}, IPOPT verified "
                  f"{ms['ipopt_verified_fraction']:.1%}. Winning seeds: {ms['seeds_won']}. "
                  f"Wall: multi-start batch {ms['multistart_wall_s']:.1f} s (its compilation "
                  f"included), IPOPT {ms['ipopt_total_solve_s']:.1f} s for one start each.", ""]
    return "\n".join(lines) + "\n"


def _git_state() -> str:
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root,
                              capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "jaxavoid/solver.py",
                                "jaxavoid/solution.py", "jaxavoid/stencil.py"], cwd=root,
                               capture_output=True, text=True).stdout.split()
        return head + (" (solver files modified: " + ", ".join(dirty[1::2]) + ")" if dirty else "")
    except OSError:
        return "unknown"


def _load():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="reduced run: nstep 25 and 50, batches up to 64, smaller studies")
    parser.add_argument("--max-batch", type=int, default=None, help="largest batch (<= 4096)")
    parser.add_argument("--nstep", type=int, nargs="+", default=None)
    parser.add_argument("--ipopt-count", type=int, default=None,
                        help="IPOPT solves per nstep (default 16 quick, 64 full)")
    parser.add_argument("--slice", type=int, default=25, help="scheduler slice length")
    parser.add_argument("--host-devices", type=int, default=1,
                        help="CPU devices to simulate and shard over (XLA flag)")
    parser.add_argument("--skip", nargs="*", default=[], choices=["throughput", "policy",
                                                                   "multistart"],
                        help="studies not to run (their results in --out are kept)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--_rows", nargs=2, metavar=("NSTEP", "BATCHES"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args._rows:  # subprocess: one nstep of study 1
        nstep, batches = int(args._rows[0]), [int(b) for b in args._rows[1].split(",")]
        rows = throughput_rows(nstep, batches, args.ipopt_count, args.seed + nstep, args.slice,
                               None)
        print("ROWS " + json.dumps(rows), flush=True)
        return 0

    quick = args.quick
    max_batch = args.max_batch or (64 if quick else 4096)
    nsteps = args.nstep or ([25, 50] if quick else [25, 50, 100])
    ipopt_count = args.ipopt_count or (16 if quick else 64)
    batches = [b for b in BATCHES if b <= min(max_batch, 4096)]
    jax = _jax()
    report = {"meta": dict(
        machine=platform.platform(), cpus=os.cpu_count(), load_start=_load(), jax=jax.__version__,
        devices=[str(d) for d in jax.local_devices()], git=_git_state(),
        threads=f"XLA_FLAGS={os.environ.get('XLA_FLAGS')!r}, OPENBLAS/OMP/MKL_NUM_THREADS="
                f"{os.environ.get('OPENBLAS_NUM_THREADS')}",
        command="python bench/batch.py " + " ".join(argv if argv is not None else sys.argv[1:]),
    )}
    args.out.mkdir(parents=True, exist_ok=True)
    previous = args.out / "batch.json"
    if args.skip and previous.exists():  # a partial run keeps the other studies' results
        old = json.loads(previous.read_text())
        for key in ("throughput", "policy", "multistart"):
            if key in args.skip and key in old:
                report[key] = old[key]
                report["meta"].setdefault("earlier_runs", []).append(
                    {"study": key, "command": old["meta"].get("command"),
                     "load_start": old["meta"].get("load_start")})

    def save():
        report["meta"]["load_end"] = _load()
        (args.out / "batch.json").write_text(json.dumps(report, indent=1))
        (args.out / "batch.md").write_text(_markdown(report))

    if "throughput" not in args.skip:
        report["throughput"] = []
        for nstep in nsteps:
            cmd = [sys.executable, __file__, "--_rows", str(nstep), ",".join(map(str, batches)),
                   "--ipopt-count", str(ipopt_count), "--slice", str(args.slice),
                   "--seed", str(args.seed), "--host-devices", str(args.host_devices)]
            proc = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
            sys.stderr.write(proc.stderr[-2000:])
            line = [ln for ln in proc.stdout.splitlines() if ln.startswith("ROWS ")]
            if proc.returncode != 0 or not line:
                raise RuntimeError(
                    f"throughput run for nstep {nstep} failed:\n{proc.stderr[-4000:]}")
            report["throughput"] += json.loads(line[-1][5:])
            save()
    if "policy" not in args.skip:
        count, lanes = (32, 8) if quick else (256, 64)
        report["policy"] = policy_study(25 if quick else 50, count, lanes,
                                        (15, 25, 50) if quick else (15, 25, 50, 75), args.seed + 1)
        save()
    if "multistart" not in args.skip:
        count = 24 if quick else 128
        report["multistart"] = multistart_study(25 if quick else 50, count, 20 if quick else 64,
                                                args.seed + 2, args.slice, "leg", False)
        save()
        report["multistart_2d"] = multistart_study(25 if quick else 50, count,
                                                   16 if quick else 64, args.seed + 3,
                                                   args.slice, "leg", True)
        save()
    save()
    print(_markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
