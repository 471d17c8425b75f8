"""Batches of solves: parametric sweeps, Monte Carlo, multi-start, over every local device.

Public surface (implementation in ``lanes`` with ``policy``, ``programs``, ``trees`` and
``devices``, then ``weight_sweep``, ``monte_carlo``, ``multi_start``, ``plots``):

* :func:`solve_batch` ``(problems, config, options=None, init=None, *, policy, devices)`` solves
  a :class:`~jaxavoid.problem.Problem` whose leaves carry a leading axis N and returns a
  :class:`BatchResult` (a stacked :class:`~jaxavoid.solver.solution.Solution` in numpy);
* :func:`sweep` ``(scenario, a_values, b_values)`` solves one scenario for a grid of Eq. (5)
  weights and returns a :class:`SweepResult` whose ``table`` (dict of numpy arrays:
  ``pandas.DataFrame(result.table)``) holds weights, status, tf, objective, max lateral
  deviation, path length, clearances and iterations; :func:`save_sweep` writes CSV and NPZ;
* :func:`collision_curve` / :func:`montecarlo` sample the sensor window N times (seeded), fit
  tracks, solve and score each plan against the obstacle's true motion (violation of the safety
  distance, physical collision), with binomial confidence intervals;
* :func:`multistart` solves from the straight line, left/right/over detours and a slowed-down
  profile, then the problems none of them solves from wider and slower detours, keeping the
  best verified plan; :func:`random_problems` makes seeded test problems;
* figures: :func:`save_sweep_figures`, :func:`collision_plot`.

Iteration policy
----------------
Under ``vmap`` a ``while_loop`` runs until its slowest member is done, so one straggler keeps
the whole batch iterating, while a fixed iteration cap reports the stragglers unconverged. The
batch functions therefore run a *lane scheduler* (:func:`jaxavoid.batch.run_lanes`,
:class:`IterationPolicy`):

1. ``chunk_size`` lanes are in flight; one call of the compiled, vmapped *iterate* program
   advances every lane by at most ``slice_iters`` iterations;
2. after the call, lanes whose member ended (:func:`jaxavoid.solver.terminate` says done:
   CONVERGED, NONFINITE, INFEASIBLE by the solver's stall rule, or out of its budget) are
   refilled with waiting members; members stopped only by the slice cap continue in the next
   call from their :class:`jaxavoid.solver.State`, exactly where they stopped;
3. when no member waits and at most ``compact_below`` of the lanes are busy, the busy ones move
   to a smaller lane pool (one more compiled shape per level), so the tail is cheap;
4. with ``speculate_after`` set, when no member waits, free lanes that add no tile to a
   device's work run the next starts of members that have taken that many steps
   (:mod:`jaxavoid.batch.ranges`), so a member whose start fails has its restart already
   under way;
5. ended members pass once through the *finish* program: the exact verification (a plan that
   fails it becomes UNVERIFIED), objective and clearances, in batches of ``chunk_size``.

A member's budget is ``options.max_iter`` Newton steps, as a single solve, and every member
follows exactly the iterates of :func:`jaxavoid.solver.solve`, whichever lanes it shared.
Only CONVERGED members carry a plan in the results: the plan fields of the others are NaN and
their ``status`` says why. :class:`BatchStats` records the lane-iterations spent against the
iterations the members needed.

Devices and sharding
--------------------
``devices=None`` spreads the lanes over every local device (``jax.local_devices()``; no more
devices than members): a 1-D :class:`jax.sharding.Mesh` with axis ``"lanes"`` and
:func:`jax.shard_map`, so each device runs its own ``while_loop`` over its share of the lanes
and finishes as soon as its own members are done. ``chunk_size`` is rounded up to a multiple
of the device count. Each device steps its lanes in tiles (``IterationPolicy.tile_lanes``),
each tile to its own slice end.

On a CPU, JAX makes one device, which runs a program on one core and splits only its large
loops over the others. :func:`use_cpu_cores`, called right after ``import jax``, makes one CPU
device per core instead (every CLI command does): the lanes are then spread over the cores and
stepped in tiles of 16, whose arrays stay in the core's cache. On a 2-core CPU that solved
256 random rooms 1.38 times as fast as one device, and 64 rooms 1.23 times
(``python bench/cores.py``).
Results agree with the single-device run to the solver's tolerance (the vmapped width changes
XLA's rounding).

Several hosts: every process calls :func:`jax.distributed.initialize` (coordinator address,
process count and id, or the cluster's auto-detection) before using JAX, then solves its own
share of the members on its local devices and the results are gathered::

    import jax
    jax.distributed.initialize()                      # one call per process
    from jaxavoid import batch
    mine = batch.local_members(n)                     # i with i % process_count == process_index
    res = batch.solve_batch(batch.take(problems, mine), config)
    from jax.experimental import multihost_utils
    status = multihost_utils.process_allgather(res.solution.status)   # (process_count, n_local)

Members are independent, so no cross-host communication is needed while solving; the lanes
of a process are sharded over its local devices as above. (A single global mesh over
``jax.devices()`` would force every process through the same slice schedule, which the
scheduler avoids.)
"""

from __future__ import annotations

from ..nlp.seeds import (
    default_seeds as default_seeds,
    fallback_seeds as fallback_seeds,
    seed_guesses as seed_guesses,
)
from .devices import (
    local_members as local_members,
    local_mesh as local_mesh,
    usable_cores as usable_cores,
    use_cpu_cores as use_cpu_cores,
)
from .lanes import (
    BatchResult as BatchResult,
    run_lanes as run_lanes,
    solve_batch as solve_batch,
)
from .monte_carlo import (
    MonteCarloResult as MonteCarloResult,
    binomial_ci as binomial_ci,
    collision_curve as collision_curve,
    draw as draw,
    draw_problem as draw_problem,
    monte_carlo_context as monte_carlo_context,
    montecarlo as montecarlo,
    save_montecarlo as save_montecarlo,
    true_distance as true_distance,
    warp_motion as warp_motion,
)
from .monte_carlo_settings import (
    MonteCarloSettings as MonteCarloSettings,
    Perturbation as Perturbation,
    Scoring as Scoring,
    SensorFaults as SensorFaults,
)
from .multi_start import (
    NOT_TRIED as NOT_TRIED,
    MultiStartResult as MultiStartResult,
    multistart as multistart,
    random_problems as random_problems,
)
from .plots import (
    collision_plot as collision_plot,
    save_sweep_figures as save_sweep_figures,
    sweep_heatmap as sweep_heatmap,
)
from .policy import BatchStats as BatchStats, IterationPolicy as IterationPolicy
from .trees import broadcast as broadcast, stack as stack, take as take
from .weight_sweep import (
    SweepResult as SweepResult,
    parse_values as parse_values,
    plan_metrics as plan_metrics,
    read_csv as read_csv,
    save_sweep as save_sweep,
    save_table as save_table,
    sweep as sweep,
    weight_pairs as weight_pairs,
    with_weights as with_weights,
    write_csv as write_csv,
)
