"""Where a solver step's time goes, by the named scopes of ``interior.step``, from XLA's
profiler inside one compiled loop of real steps.

``bench/stages.py`` times each stage as its own program (or 50 times over one state); its
stages add up to well under the step, because a stage alone fuses, hoists and lays out its
arrays differently. ``bench/kernels.py`` profiles one step as its own program (which also
copies the whole state out) by source line. Here the step itself runs: ``--steps`` consecutive
vmapped steps from the solver's start (after ``--warm-loops`` runs of the same loop), in one
``lax.scan``, with the ``done`` flags cleared so every lane works. Each event of the XLA:CPU
profile (a fusion, a copy, a loop) is charged to the innermost scope of its instruction
(``jax.named_scope`` in :mod:`jaxavoid.solver.interior`):

* ``broad_phase``, ``linearize``, ``start_rows``, ``band`` (the Newton matrix), ``newton_factor``
  (scaling and the block Cholesky), ``vjp``, ``newton_solve``, ``jvp`` (the predictor and the
  corrector: two each), ``predictor_corrector`` (the rest of those two directions, step
  bounds), ``line_search`` (every trial), ``advance``;
* ``outside the scopes``: residuals, KKT error and barrier weights between the scopes;
* ``copies XLA added``: copies and broadcasts with no source operation (layout changes).

The profiler slows the program down; the shares come from the profile and the microseconds are
the shares of the loop's time without it. Microseconds per lane and step.

    python bench/step_scopes.py --batch 1 256
"""

from __future__ import annotations

import os

os.environ.setdefault("XLA_FLAGS",
                      "--xla_cpu_multi_thread_eigen=false")
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import collections  # noqa: E402
import glob  # noqa: E402
import re  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

SCOPES = ("broad_phase", "linearize", "start_rows", "band", "newton_factor", "vjp",
          "newton_solve", "jvp", "predictor_corrector", "line_search", "advance")
OUTSIDE = "outside the scopes"
ADDED = "copies XLA added"


def _scope_of_instructions(hlo_text: str) -> dict:
    """``{instruction name: innermost scope}`` from an optimized HLO module's text."""
    owner = {}
    for line in hlo_text.splitlines():
        m = re.match(r"\s*(?:ROOT )?%?([\w.\-]+) = .*?op_name=\"([^\"]*)\"", line)
        if m:
            hits = [w for w in re.findall(r"\w+", m.group(2)) if w in SCOPES]
            owner[m.group(1)] = hits[-1] if hits else OUTSIDE
    return owner


def _loop(steps):
    from jaxavoid.solver import interior

    def run(states):
        def body(st, _):
            st = jax.vmap(interior.step)(st)
            return st.replace(done=jnp.zeros_like(st.done)), st.trials.max()
        return jax.lax.scan(body, states, None, length=steps)

    return jax.jit(run)


def scope_profile(problems, config, options, size, steps=10, warm_loops=0, reps=3):
    """``{scope: us per lane and step}``, ``total`` (the loop without the profiler, us per lane
    and step) and ``trials_max`` (the line search's trials, max over lanes, mean over steps).
    ``warm_loops`` runs of the same compiled loop move the states on before the measurement."""
    from jaxavoid.solver import interior

    sub = jax.tree_util.tree_map(lambda v: jnp.asarray(np.asarray(v)[:size]), problems)
    states = jax.jit(jax.vmap(lambda p: interior.init(p, config, options)))(sub)
    compiled = _loop(steps).lower(states).compile()
    for _ in range(warm_loops):
        states = compiled(states)[0]
    owner = _scope_of_instructions(compiled.as_text())
    _, trials = jax.block_until_ready(compiled(states))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(states))
        times.append(time.perf_counter() - t0)
    total = 1e6 * min(times) / (size * steps)
    charged = collections.Counter()
    with tempfile.TemporaryDirectory() as trace_dir:
        with jax.profiler.trace(trace_dir):
            jax.block_until_ready(compiled(states))
        path = glob.glob(os.path.join(trace_dir, "**", "*.xplane.pb"), recursive=True)[0]
        profile = jax.profiler.ProfileData.from_file(path)
    for plane in profile.planes:
        for line in plane.lines:
            if not line.name.startswith("tf_XLA"):
                continue
            for event in line.events:
                # Containers (the executor, loops) hold the events charged below them.
                if event.name.startswith(("ThunkExecutor", "while", "Slinky")):
                    continue
                # A thunk's completion is its own event, "end: NAME".
                name = event.name.removeprefix("end: ")
                charged[owner.get(name, ADDED)] += event.duration_ns
    whole = sum(charged.values())
    out = {name: total * charged[name] / whole for name in (*SCOPES, OUTSIDE, ADDED)}
    out.update(batch=size, total=total, trials_max=float(np.mean(np.asarray(trials))))
    return out


def markdown(rows) -> list:
    """The profiles as markdown table lines (one column per batch size)."""
    names = (*SCOPES, OUTSIDE, ADDED)
    lines = ["| scope (us per lane and step) | " + " | ".join(
        f"batch {r['batch']}" for r in rows) + " |", "|---|" + "---:|" * len(rows)]
    for name in names:
        lines.append(f"| {name} | " + " | ".join(
            f"{r[name]:.1f} ({100 * r[name] / r['total']:.0f} %)" for r in rows) + " |")
    lines.append("| **step** (loop without the profiler) | " + " | ".join(
        f"**{r['total']:.1f}**" for r in rows) + " |")
    lines.append("| line-search trials, max over lanes | " + " | ".join(
        f"{r['trials_max']:.2f}" for r in rows) + " |")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 256])
    parser.add_argument("--nstep", type=int, default=50)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warm-loops", type=int, default=0,
                        help="runs of the loop before the measured one")
    parser.add_argument("--candidate-prisms", type=int, default=6)
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    args = parser.parse_args(argv)
    if not hasattr(jax.profiler, "ProfileData"):
        raise SystemExit(f"jax {jax.__version__} has no jax.profiler.ProfileData; "
                         "this benchmark needs a newer jax")
    import jaxavoid as ja
    from jaxavoid import batch

    problems, _, _ = batch.random_problems(max(args.batch), seed=args.seed, nstep=args.nstep,
                                           min_boxes=3, max_boxes=15, dtype=args.dtype)
    config = ja.Config(nstep=args.nstep, dtype=args.dtype,
                       candidate_prisms=args.candidate_prisms)
    options = ja.SolverOptions.for_dtype(jnp.dtype(args.dtype))
    rows = [scope_profile(problems, config, options, size, steps=args.steps,
                               warm_loops=args.warm_loops)
            for size in args.batch]
    print(f"steps {args.warm_loops * args.steps + 1}-{(args.warm_loops + 1) * args.steps} of a "
          f"solve in one compiled loop, nstep {args.nstep}, "
          f"{args.dtype}, candidate_prisms {args.candidate_prisms}, jax {jax.__version__}, "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS')!r}")
    print("\n".join(markdown(rows)))


if __name__ == "__main__":
    main()
