"""Where the compile time of a single solve goes: lowering and XLA compile, whole and by part.

Compiles, in one fresh process with the persistent cache off, ``hall_perpendicular`` at
``--nstep`` (default 50):

- the whole single-solve program (``finish(iterate(init(...)))``, as :func:`jaxavoid.solve`);
- its parts as programs of their own: ``init``, one ``step``, ``finish``, and inside the step
  ``stencil.linearize`` and one ``stencil.values`` (a line-search trial);

and prints seconds of lowering (tracing to StableHLO) and of XLA compilation, and the lines of
the compiled HLO, for each. ``XLA_FLAGS`` from the environment are used as given (default: the
benchmarks' thread settings), so compiler options can be compared:

    python bench/compile.py
    XLA_FLAGS="--xla_backend_optimization_level=0" python bench/compile.py
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)


def measure(name: str, fn, *args) -> dict:
    """Lowering and compile seconds of ``jax.jit(fn)(*args)`` and its compiled HLO lines."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    row = dict(part=name, lower_s=t1 - t0, compile_s=t2 - t1,
               hlo_lines=compiled.as_text().count("\n"))
    print(f"| {name} | {row['lower_s']:.2f} | {row['compile_s']:.2f} | {row['hlo_lines']} |",
          flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nstep", type=int, default=50)
    args = parser.parse_args()
    import jaxavoid as ja
    from jaxavoid.nlp import stencil
    from jaxavoid.solver import finish, init, iterate, step

    scenario = ja.load_scenario("hall_perpendicular")
    problem, config = scenario.problem(a=1.0, b=1.0), scenario.config(args.nstep)
    options = ja.SolverOptions()
    state = init(problem, config, options)
    smoothing = options.smoothing
    print(f"XLA_FLAGS={os.environ['XLA_FLAGS']!r}, jax {jax.__version__}, nstep {args.nstep}")
    print("| program | lower s | compile s | HLO lines |\n|---|---:|---:|---:|")
    measure("whole solve", lambda p: finish(iterate(init(p, config, options))), problem)
    measure("init", lambda p: init(p, config, options), problem)
    measure("step", step, state)
    measure("finish", finish, state)
    measure("linearize", lambda x, p: stencil.linearize(x, p, config, smoothing,
                                                        state.candidates), state.x, problem)
    measure("values", lambda x, p: stencil.values(x, p, config, smoothing, state.candidates),
            state.x, problem)


if __name__ == "__main__":
    main()
