"""Per-stage cost of one interior-point iteration, single and batched (used by the benchmarks).

Each stage is timed as its own jitted, vmapped program on solver states a few steps into a
solve (so the fusion across stages is lost: an upper bound on each share), then the whole
``step`` is timed the same way, and ``finish`` (the exact verifier, paid once per solve). Times
are microseconds per problem and iteration (per problem for ``finish``). The line
search's trial count is the mean over lanes and the mean over steps of the maximum over lanes:
under ``vmap`` a ``while_loop`` runs until its slowest lane is done, so every lane pays the
maximum.

    python bench/stages.py --batch 1 64 256        # prints the table
    python bench/stages.py --batch 256 --candidate-prisms 4 --dtype float32
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

STAGES = ("broad phase", "linearize", "values (one trial)", "Newton matrix + factor",
          "one solve", "J dx (stencil jvp)", "J^T w (stencil vjp)", "step",
          "finish (exact verifier, once per solve)")


def _timeit(fn, *args, reps=10):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _in_program(fn, *args, iters=50, reps=3):
    """Seconds per call of ``fn(*args)`` run ``iters`` times inside one compiled loop, each
    call depending on the previous one (the first argument's ``x`` moves by zero times a sum
    of every floating output), so dispatch and per-launch overhead are not counted and nothing
    is hoisted out of the loop or dropped as unused."""

    def total(out):
        leaves = [v for v in jax.tree_util.tree_leaves(out)
                  if jnp.issubdtype(jnp.asarray(v).dtype, jnp.inexact)]
        return sum(jnp.sum(v) for v in leaves)

    @jax.jit
    def loop(first, rest):
        def body(_, carry):
            state, acc = carry
            value = total(fn(state, *rest))
            state = state.replace(x=state.x + 0.0 * value, done=jnp.zeros_like(state.done))
            return state, acc + value
        return jax.lax.fori_loop(0, iters, body, (first, jnp.zeros((), first.x.dtype)))

    jax.block_until_ready(loop(args[0], args[1:]))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(loop(args[0], args[1:]))
        times.append(time.perf_counter() - t0)
    return float(np.min(times)) / iters


def stage_profile(problems, config, options, batches, warm_steps=4, reps=10, in_program=False):
    """Rows ``{batch, stage: us per problem and iteration, trials_mean, trials_max}``.

    ``in_program``: each stage runs 50 times in one compiled loop (:func:`_in_program`) instead
    of as one program per call, which leaves the per-launch overhead of a program out.
    """
    from jaxavoid.nlp import broadphase, model, stencil
    from jaxavoid.solver import interior

    rows = []
    for size in batches:
        sub = jax.tree_util.tree_map(lambda v: jnp.asarray(np.asarray(v)[:size]), problems)

        def vm(fn):
            return jax.jit(jax.vmap(fn))

        states = vm(lambda p: interior.init(p, config, options))(sub)
        step = vm(interior.step)
        trials = []
        for _ in range(warm_steps):
            states = step(states)
            trials.append(np.asarray(states.trials))
        smoothing = options.smoothing * 0.1

        def lin_fn(st):
            return stencil.linearize(st.x, st.problem, config, smoothing, st.candidates)

        def sigma_of(st):
            return jax.tree_util.tree_map(jnp.divide, st.multipliers, st.slacks)

        lin = vm(lin_fn)(states)
        fac = vm(lambda ln, st: interior.newton_factor(ln, sigma_of(st), st.multipliers, st.x,
                                                       st.problem, config, options))(lin, states)
        out = {"batch": size}

        def timed(fn, *args):
            """``fn(state, *args)`` per problem, vmapped, timed as asked."""
            batched = jax.vmap(fn)
            if in_program:
                return _in_program(batched, states, *args)
            return _timeit(jax.jit(batched), states, *args, reps=reps)

        out["broad phase"] = timed(lambda st: broadphase.select(
            model.unpack(st.x, st.problem, config)[0], st.problem.room, config))
        out["linearize"] = timed(lin_fn)
        out["values (one trial)"] = timed(lambda st: stencil.values(
            st.x, st.problem, config, smoothing, st.candidates))
        out["Newton matrix + factor"] = timed(lambda st, ln: interior.newton_factor(
            ln, sigma_of(st), st.multipliers, st.x, st.problem, config, options), lin)
        out["one solve"] = timed(lambda st, f: interior.newton_solve(*f, st.x, config), fac)
        out["J dx (stencil jvp)"] = timed(lambda st, ln: stencil.jvp(ln, st.x, st.problem,
                                                                      config), lin)
        out["J^T w (stencil vjp)"] = timed(lambda st, ln: stencil.vjp(
            ln, st.multipliers, st.problem, config), lin)
        out["step"] = timed(interior.step)
        out[STAGES[-1]] = timed(interior.finish)
        for name in STAGES:
            out[name] = 1e6 * out[name] / size
        t = np.stack(trials)
        out["trials_mean"] = float(t.mean())
        out["trials_max"] = float(t.max(axis=1).mean())
        rows.append(out)
    return rows


def markdown(rows) -> list:
    """The profile as markdown table lines."""
    lines = ["| stage (us per problem and iteration) | " + " | ".join(
        f"batch {r['batch']}" for r in rows) + " |", "|---|" + "---:|" * len(rows)]
    for name in STAGES:
        lines.append(f"| {name} | " + " | ".join(f"{r[name]:.1f}" for r in rows) + " |")
    lines.append("| line-search trials per step, mean over lanes | " + " | ".join(
        f"{r['trials_mean']:.2f}" for r in rows) + " |")
    lines.append("| line-search trials per step, max over lanes (paid by all) | " + " | ".join(
        f"{r['trials_max']:.2f}" for r in rows) + " |")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 64, 256])
    parser.add_argument("--nstep", type=int, default=50)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--candidate-prisms", type=int, default=6)
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    parser.add_argument("--in-program", action="store_true",
                        help="time each stage 50 times inside one compiled loop")
    args = parser.parse_args(argv)
    import jaxavoid as ja
    from jaxavoid import batch

    problems, _, _ = batch.random_problems(max(args.batch), seed=args.seed, nstep=args.nstep,
                                           min_boxes=3, max_boxes=15, dtype=args.dtype)
    config = ja.Config(nstep=args.nstep, dtype=args.dtype,
                       candidate_prisms=args.candidate_prisms)
    options = ja.SolverOptions.for_dtype(jnp.dtype(args.dtype))
    rows = stage_profile(problems, config, options, args.batch, in_program=args.in_program)
    print(f"{'in-program loop' if args.in_program else 'one program per call'}, "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS')!r}")
    print("\n".join(markdown(rows)))


if __name__ == "__main__":
    main()
