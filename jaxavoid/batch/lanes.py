"""Batched solves: a pool of lanes stepped with the solver's public ``init / step / finish``.

A *member* is one problem to solve; a *lane* is a slot of the compiled, vmapped solver. A
:class:`LanePool` keeps ``policy.chunk_size`` lanes in flight (a batch of fewer members starts in
the smallest pool size of ``policy.ladder`` that holds them all) and repeats:

1. **fill**: lanes without a member take the next waiting members; their solver state starts
   with :func:`jaxavoid.solver.init` inside the same compiled call (no extra round trip);
2. **step**: one compiled call advances every lane by at most ``policy.slice_iters``
   :func:`jaxavoid.solver.step` calls, in tiles of lanes (``policy.tile_lanes``), each a
   ``while_loop`` that stops when its lanes are done (a finished lane's step is a no-op, so it
   never changes);
3. **retire**: lanes whose state is done hand it to the *finisher queue* and become free;
4. **compact**: when no member waits and few lanes are busy, the busy lanes move to a smaller
   pool (one more compiled shape), so the tail does not keep a wide batch busy;
5. **speculate** (where ``policy.speculate_after`` is set): when no member waits, free lanes take
   later starts of members that have run that many steps (:mod:`.ranges`): where a member's
   start fails, the next one is already under way;
6. **finish**: queued states pass through :func:`jaxavoid.solver.finish` (the exact verifier)
   and the caller's ``evaluate`` in batches of the pool width.

A member's state carries every counter of the solver (iterations, stall and acceptable-level
counts), so its iterates, iterations and result are those of :func:`jaxavoid.solve` on its own,
whichever lanes it shared and however its steps were sliced; where its starts ran beside each
other, the host adds the iterations of the failed ones before the start that ended it (up to
XLA's rounding in other lanes and pool sizes, see :class:`IterationPolicy`). Only the ``done``
flags, start numbers and iteration counts travel to the host after a call; :class:`BatchStats`
records the host time per call beside the device time.

The pieces it is built from live beside it and are re-exported here: :mod:`.policy`
(:class:`IterationPolicy`, :class:`BatchStats`), :mod:`.programs` (the compiled start, advance
and finish programs, ``MODE_DEFAULT`` / ``MODE_GUESS``), :mod:`.trees` (pytree helpers to
stack, broadcast and index batched problems, numpy on the host) and :mod:`.devices` (sharding
over local devices). Also here: :func:`solve_batch`, the batched counterpart of
:func:`jaxavoid.solve`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import jax
import numpy as np

from ..errors import InvalidProblemError
from ..nlp.model import num_variables
from ..problem import Config, Problem
from ..solver.solution import Solution, SolverOptions, Status
from ..solver.starts import restart_kinds
from ..validate import check_problem
from .devices import (
    Devices,
    local_members as local_members,
    local_mesh as local_mesh,
    put_lanes,
    put_replicated,
    usable_cores,
)
from .policy import BatchStats as BatchStats, IterationPolicy as IterationPolicy
from .programs import (
    MODE_DEFAULT as MODE_DEFAULT,
    MODE_GUESS as MODE_GUESS,
    Build as Build,
    Evaluate as Evaluate,
    Programs as Programs,
    programs as programs,
    tile_width,
)
from .ranges import StartRanges
from .trees import (
    PyTree as PyTree,
    batch_size as batch_size,
    broadcast as broadcast,
    concat as concat,
    stack as stack,
    take as take,
    to_host as to_host,
)


class ProgressBar(Protocol):
    """What a batch reports progress to (a tqdm bar is one)."""

    def update(self, n: int) -> Any:
        """``n`` more members are finished."""

    def close(self) -> Any:
        """The run is over."""


Progress = bool | ProgressBar | Callable[[int], Any] | None
"""True for a tqdm bar, a :class:`ProgressBar`, a callable ``f(n_finished_now)``, or None."""

# ----------------------------------------------------------------------------- the pool


class LaneRun(NamedTuple):
    """Raw outputs of :func:`run_lanes`: per-member numpy arrays (leading axis N)."""

    solution: Solution
    extras: Any
    iterations: np.ndarray
    slices: np.ndarray
    stats: BatchStats


class _Callback:
    def __init__(self, fn):
        self.fn = fn

    def update(self, k):
        self.fn(k)

    def close(self):
        pass


def _progress_bar(progress, total, desc):
    """A tqdm bar (``progress=True``), a wrapped callback ``f(k)``, or None."""
    if progress is None or progress is False:
        return None
    if progress is True:
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, unit="solve", leave=False)
    if hasattr(progress, "update"):
        return progress
    return _Callback(progress)


@jax.jit
def _gather(tree: PyTree, index: jax.Array) -> PyTree:
    return jax.tree_util.tree_map(lambda a: a[index], tree)


def lanes_to_host(states: PyTree, lanes: np.ndarray, on_device: bool | None = None) -> PyTree:
    """The rows ``lanes`` (an int array) of batched device ``states``, as numpy arrays.

    On an accelerator the rows are gathered there and only they travel (the whole pool's states
    would be a large copy per call); the index is padded to a power of two, so the gather
    compiles for a few widths only. On the CPU the host already holds the buffers, and the rows
    are indexed in numpy. ``on_device`` forces either way (None: by the states' platform)."""
    if on_device is None:
        first = jax.tree_util.tree_leaves(states)[0]
        on_device = any(d.platform != "cpu" for d in first.devices())
    if not on_device:
        return jax.tree_util.tree_map(lambda a: np.asarray(a)[lanes], jax.device_get(states))
    n = int(lanes.size)
    width = 1 << max(n - 1, 0).bit_length()
    index = np.concatenate([lanes, np.full(width - n, lanes[0])]).astype(np.int32)
    return jax.tree_util.tree_map(lambda a: a[:n], jax.device_get(_gather(states, index)))


@dataclasses.dataclass
class _Counters:
    calls: int = 0
    lane_iterations: int = 0
    useful_iterations: int = 0
    device_s: float = 0.0


class LanePool:
    """A pool of solver lanes over a queue of members (see the module docstring).

    Args:
      context: pytree shared by all members (replicated on every device).
      members: pytree with a leading axis N; row i describes member i.
      build: ``build(context, member_row) -> (problem, guess or None, aux)``, pure and jittable;
        ``guess`` is an initial decision vector (used where ``modes == MODE_GUESS``), ``aux``
        anything ``evaluate`` needs. Must be a module-level function (it keys the compile cache).
      evaluate: optional ``evaluate(context, member_row, aux, problem, solution) -> pytree``,
        computed with the finish.
      modes: ``(N,)`` MODE_DEFAULT / MODE_GUESS per member.
      devices: as :func:`~jaxavoid.batch.devices.local_mesh`; None takes as many local
        devices as there are members, at most all of them.
    """

    def __init__(self, context: PyTree, members: PyTree, build: Build, config: Config,
                 options: SolverOptions, policy: IterationPolicy, *,
                 evaluate: Evaluate | None = None, modes: np.ndarray | None = None,
                 devices: Devices = None, keep_state: bool = False):
        self.n = batch_size(members)
        if policy.max_iter is not None:
            options = dataclasses.replace(options, max_iter=policy.max_iter)
        self.members, self.context = members, context
        self.build, self.evaluate, self.keep_state = build, evaluate, keep_state
        if devices is None:  # a device per member at most: one member takes one device
            devices = min(self.n, len(jax.local_devices()))
        self.mesh = local_mesh(devices)
        ndev = 1 if self.mesh is None else self.mesh.devices.size
        self.ladder = policy.ladder(ndev)
        self.policy = policy
        platform = (jax.local_devices() if self.mesh is None
                    else list(self.mesh.devices.flat))[0].platform
        self.ndev = ndev
        self.tile_lanes = policy.tile_for(platform, ndev, usable_cores())
        self.programs = programs(config, options, build, evaluate, policy.slice_iters,
                                 self.mesh, self.tile_lanes)
        first = take(members, 0)
        has_guess = jax.eval_shape(lambda m: build(context, m)[1], first) is not None
        if modes is None:
            modes = np.full(self.n, MODE_GUESS if has_guess else MODE_DEFAULT, np.int32)
        self.modes = np.asarray(modes, np.int32)
        if self.modes.shape != (self.n,):
            raise InvalidProblemError("modes", self.modes.shape, f"must have shape ({self.n},)")
        self.context_dev = put_replicated(context, self.mesh)
        # a batch smaller than the pool starts in the smallest pool size that holds it
        self.lanes = min((size for size in self.ladder if size >= self.n),
                         default=self.ladder[0])
        self.width = self.lanes  # the finish program's batch
        self.lane_member = np.full(self.lanes, -1, np.int64)
        # per lane: the range of starts it runs (first, last) and its start number and steps
        # after the last call (:mod:`.ranges`); the lanes to start in the next call
        self.lane_first = np.zeros(self.lanes, np.int32)
        self.lane_last = np.zeros(self.lanes, np.int32)
        self.lane_start = np.zeros(self.lanes, np.int32)
        self.lane_steps = np.zeros(self.lanes, np.int64)
        self.lane_begun = np.zeros(self.lanes, np.int64)
        self.refill = np.zeros(self.lanes, bool)
        self.ranges = StartRanges(self.n, len(restart_kinds(config, options)))
        self.states = None
        self.next_member = 0
        self.finished: list = []  # (member, host state) awaiting finish
        self.iterations = np.zeros(self.n, np.int64)
        self.slices = np.zeros(self.n, np.int64)
        self.counters = _Counters()
        self.pools = [self.lanes]
        self.store = None
        self.treedef = None

    # -- the steps of the loop --------------------------------------------------------------

    def fill(self) -> None:
        """Assigns waiting members to free lanes, from their first start."""
        free = np.flatnonzero(self.lane_member < 0)
        count = min(len(free), self.n - self.next_member)
        for lane, member in zip(free[:count], range(self.next_member, self.next_member + count),
                                strict=True):
            self._assign(lane, member, 0)
        self.next_member += count

    def _assign(self, lane: int, member: int, first: int) -> None:
        """``lane`` starts running ``member`` from start number ``first`` in the next call."""
        self.lane_member[lane] = member
        self.lane_first[lane] = self.lane_start[lane] = first
        self.lane_steps[lane] = self.lane_begun[lane] = 0
        self.refill[lane] = True
        self.ranges.begin(member, first)
        self._set_last(member)

    def _set_last(self, member: int) -> None:
        """Each running lane of ``member`` runs up to the start before the next range."""
        for lane in np.flatnonzero(self.lane_member == member):
            self.lane_last[lane] = self.ranges.last_of(member, int(self.lane_first[lane]))

    def _lane_rows(self):
        """Member row per lane (idle lanes repeat a busy lane's member, so they cost no extra
        loop trips), and the mode per lane."""
        busy = np.flatnonzero(self.lane_member >= 0)
        src = np.where(self.lane_member >= 0, self.lane_member, self.lane_member[busy[0]])
        return take(self.members, src), self.modes[src]

    def step(self) -> np.ndarray:
        """One compiled call: starts the refilled lanes and advances every lane by at most
        ``slice_iters`` steps (idle lanes are done at once). Returns the ``(lanes,)`` done
        flags."""
        rows, modes = self._lane_rows()
        refill, self.refill = self.refill, np.zeros(self.lanes, bool)
        last = np.where(self.lane_member >= 0, self.lane_last, -1).astype(np.int32)
        t0 = time.perf_counter()
        if self.states is None:  # the first call: every lane starts here, not again in advance
            self.states = self.programs.start(
                self.context_dev, *put_lanes((rows, modes, self.lane_first), self.mesh))
            refill = np.zeros_like(refill)
        self.states, trips = self.programs.advance(
            self.context_dev, self.states,
            *put_lanes((rows, modes, refill, self.lane_first, last), self.mesh))
        done, steps, start, begun, trips = jax.device_get(
            (self.states.done, self.states.iteration, self.states.start,
             self.states.start_iteration, trips))
        self.counters.device_s += time.perf_counter() - t0
        busy = np.flatnonzero(self.lane_member >= 0)
        self.counters.calls += 1
        self.counters.lane_iterations += int(np.sum(trips))
        self.slices[np.unique(self.lane_member[busy])] += 1
        self.lane_steps[busy] = steps[busy]
        self.lane_start[busy] = start[busy]
        self.lane_begun[busy] = begun[busy]
        return done

    def retire(self, done: np.ndarray) -> None:
        """Frees the lanes that are done, and moves the state of every member whose ranges of
        starts now give its result to the finisher queue (its other lanes stop)."""
        ended = np.flatnonzero(done & (self.lane_member >= 0))
        if ended.size == 0:
            return
        solved = ended[self.lane_start[ended] <= self.lane_last[ended]]
        host = lanes_to_host(self.states, solved) if solved.size else None
        row_of = {int(lane): row for row, lane in enumerate(solved)}
        members = set()
        for lane in ended:
            member = int(self.lane_member[lane])
            row = row_of.get(int(lane))
            state = (None if row is None else
                     jax.tree_util.tree_map(lambda a, i=row: a[i], host))
            self.ranges.end(member, int(self.lane_first[lane]), int(self.lane_start[lane]),
                            int(self.lane_steps[lane]), int(self.lane_begun[lane]),
                            int(self.lane_last[lane]), state)
            self.lane_member[lane] = -1
            members.add(member)
        for member in sorted(members):
            self._resolve(member)

    def _resolve(self, member: int) -> None:
        result = self.ranges.result(member)
        if result is None:
            return
        total, state = result
        state = state.replace(iteration=np.asarray(total, np.int32))
        self.finished.append((member, state))
        self.iterations[member] = total
        self.counters.useful_iterations += total + int(state.status == Status.CONVERGED)
        self.lane_member[self.lane_member == member] = -1
        self.ranges.forget(member)

    def _optional(self, lane: int) -> bool:
        """Whether a busy lane runs later starts that the lane before would take on."""
        return self.ranges.droppable(int(self.lane_member[lane]), int(self.lane_first[lane]))

    def compact(self) -> None:
        """Moves the busy lanes to a smaller pool when no member waits and few of them are
        needed (speculative lanes are not: the first that do not fit stop)."""
        busy = np.flatnonzero(self.lane_member >= 0)
        if self.next_member < self.n or busy.size == 0 or len(self.ladder) == 1:
            return
        optional = np.array([self._optional(lane) for lane in busy], bool)
        needed = busy[~optional]
        target = min((size for size in self.ladder if size >= needed.size), default=self.lanes)
        if target >= self.lanes or needed.size > self.policy.compact_below * self.lanes:
            return
        extra = busy[optional]
        extra = extra[np.argsort(self.lane_first[extra], kind="stable")]
        kept = np.sort(np.concatenate([needed, extra[: target - needed.size]]))
        for lane in extra[target - needed.size:]:
            self.ranges.drop(int(self.lane_member[lane]), int(self.lane_first[lane]))
        keep = np.concatenate([kept, np.full(target - kept.size, kept[0])])
        self.states = put_lanes(lanes_to_host(self.states, keep), self.mesh)
        pad = target - kept.size
        for name in ("lane_first", "lane_last", "lane_start", "lane_steps", "lane_begun"):
            values = getattr(self, name)
            setattr(self, name, np.concatenate([values[kept], np.zeros(pad, values.dtype)]))
        self.lane_member = np.concatenate([self.lane_member[kept], np.full(pad, -1)])
        self.refill = np.zeros(target, bool)
        self.lanes = target
        self.pools.append(target)
        for member in np.unique(self.lane_member[: kept.size]):
            self._set_last(int(member))

    def _usable(self, free: np.ndarray) -> np.ndarray:
        """The free lanes a speculative start may take without adding a tile to a device's
        work: those in a tile with a busy lane, or on a device with none."""
        per_device = self.lanes // self.ndev
        width = tile_width(per_device, self.tile_lanes)
        busy = self.lane_member >= 0
        tile_busy = busy.reshape(-1, width).any(axis=1)
        device_busy = busy.reshape(self.ndev, -1).any(axis=1)
        return free[tile_busy[free // width] | ~device_busy[free // per_device]]

    def speculate(self) -> None:
        """When no member waits, free lanes take the next start of members that have run
        ``policy.speculate_after`` steps, one member after the other (most steps first)."""
        after = self.policy.speculate_after
        if after is None or self.ranges.last_start == 0 or self.next_member < self.n:
            return
        busy = self.lane_member >= 0
        steps: dict[int, int] = {}
        for lane in np.flatnonzero(busy):
            member = int(self.lane_member[lane])
            steps[member] = max(steps.get(member, 0), int(self.lane_steps[lane]))
        order = sorted((m for m in steps
                        if steps[m] + self.ranges.ended_iterations(m) >= after),
                       key=lambda m: -(steps[m] + self.ranges.ended_iterations(m)))
        while order:
            for member in list(order):
                usable = self._usable(np.flatnonzero(self.lane_member < 0))
                if usable.size == 0:
                    return
                first = self.ranges.splittable(member)
                lane = np.flatnonzero((self.lane_member == member)
                                      & (self.lane_first == first))
                start = None if first is None else int(self.lane_start[lane[0]])
                if start is None or start >= self.ranges.last_start:
                    order.remove(member)
                    continue
                self._assign(int(usable[0]), member, start + 1)

    def gather(self, final: bool = False) -> int:
        """Finishes queued states in batches of the pool width; returns how many."""
        count = 0
        while len(self.finished) >= self.width or (final and self.finished):
            group, self.finished = self.finished[: self.width], self.finished[self.width :]
            k = len(group)
            src = np.arange(self.width) % k  # pad by repeating
            ids = np.array([g[0] for g in group])[src]
            states = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *[g[1] for g in group])
            states = jax.tree_util.tree_map(lambda a: a[src], states)
            sol, extra = self.programs.finish(
                self.context_dev, *put_lanes((take(self.members, ids), states), self.mesh))
            sol, extra = jax.device_get((sol, extra))
            self._record(ids[:k], sol, extra, k)
            count += k
        return count

    def _record(self, ids, sol, extra, k):
        kept = sol if self.keep_state else sol._replace(slacks=None, multipliers=None,
                                                         candidates=None)
        leaves, treedef = jax.tree_util.tree_flatten((kept, extra))
        if self.store is None:
            self.treedef = treedef
            self.store = [np.zeros((self.n,) + np.shape(leaf)[1:], np.asarray(leaf).dtype)
                          for leaf in leaves]
        for buf, leaf in zip(self.store, leaves, strict=True):
            buf[ids] = np.asarray(leaf)[:k]

    def run(self, progress: Progress = None, desc: str = "solve") -> LaneRun:
        """Fills, steps, retires, compacts and finishes until every member is done."""
        t_start = time.perf_counter()
        bar = _progress_bar(progress, self.n, desc)
        try:
            while True:
                self.fill()
                if not np.any(self.lane_member >= 0):
                    break
                self.retire(self.step())
                self.compact()
                self.speculate()
                done = self.gather()
                if bar is not None and done:
                    bar.update(done)
            done = self.gather(final=True)
            if bar is not None and done:
                bar.update(done)
        finally:
            if bar is not None and progress is True:
                bar.close()
        wall = time.perf_counter() - t_start
        sol, extras = jax.tree_util.tree_unflatten(self.treedef, self.store)
        c = self.counters
        stats = BatchStats(self.n, c.calls, c.lane_iterations, c.useful_iterations, wall,
                           tuple(dict.fromkeys(self.pools)), c.device_s, wall - c.device_s)
        return LaneRun(sol, extras, self.iterations.copy(), self.slices.copy(), stats)


def run_lanes(context: PyTree, members: PyTree, build: Build, config: Config,
              options: SolverOptions, policy: IterationPolicy, *,
              evaluate: Evaluate | None = None, modes: np.ndarray | None = None,
              devices: Devices = None, keep_state: bool = False, progress: Progress = None,
              desc: str = "solve") -> LaneRun:
    """Solves every member with a :class:`LanePool`; the engine behind the batch functions.

    See :class:`LanePool` for the arguments; ``progress`` is True for a tqdm bar, a callable
    ``f(n_finished_now)``, or None.
    """
    pool = LanePool(context, members, build, config, options, policy, evaluate=evaluate,
                    modes=modes, devices=devices, keep_state=keep_state)
    return pool.run(progress, desc)


# ----------------------------------------------------------------------------- results


_PLAN_FIELDS = (
    "positions", "times", "tf", "objective", "violation", "min_prism_clearance",
    "min_obstacle_clearance", "kkt_error", "x",
)


def mask_unconverged(sol: Solution) -> Solution:
    """NaN in every plan field of members whose status is not CONVERGED (numpy)."""
    ok = np.asarray(sol.status) == Status.CONVERGED
    out = {}
    for name in _PLAN_FIELDS:
        v = np.array(getattr(sol, name), dtype=float, copy=True)
        v[~ok] = np.nan
        out[name] = v
    return sol._replace(**out)


class BatchResult(NamedTuple):
    """Result of :func:`solve_batch` (numpy arrays with a leading batch axis N).

    Attributes:
      solution: stacked :class:`~jaxavoid.solver.solution.Solution`. Only CONVERGED members carry a
        plan: for the others ``positions``, ``times``, ``tf``, ``objective``, ``violation``,
        ``kkt_error``, ``x`` and the clearances are NaN, and ``status`` says why (``report``
        keeps the verifier's findings on the last iterate). ``iterations`` is the
        member's total over all slices. ``slacks``/``multipliers`` are None unless
        ``keep_state``.
      last_x: ``(N, nvar)`` last iterate of every member, converged or not (diagnosis only).
      extras: outputs of the batch function's own evaluation, if any.
      stats: :class:`BatchStats`.
    """

    solution: Solution
    last_x: np.ndarray
    extras: Any
    stats: BatchStats

    @property
    def converged(self) -> np.ndarray:
        """``(N,)`` bool, status CONVERGED."""
        return np.asarray(self.solution.status) == Status.CONVERGED


def _finish(run: LaneRun) -> BatchResult:
    return BatchResult(
        solution=mask_unconverged(run.solution),
        last_x=np.asarray(run.solution.x),
        extras=run.extras,
        stats=run.stats,
    )


# ----------------------------------------------------------------------------- solve_batch


def _build_problem(context, member):
    return member["problem"], member.get("x"), None


def default_options(problems: Problem) -> SolverOptions:
    """Solver options for the dtype of ``problems`` (batched or not)."""
    dtype = np.asarray(problems.leg.start).dtype
    return SolverOptions.for_dtype(dtype)


def solve_batch(
    problems: Problem,
    config: Config,
    options: SolverOptions | None = None,
    init: np.ndarray | None = None,
    *,
    policy: IterationPolicy = IterationPolicy(),
    devices: Devices = None,
    keep_state: bool = False,
    progress: Progress = None,
    evaluate: Evaluate | None = None,
) -> BatchResult:
    """Solves N problems (a :class:`Problem` whose leaves carry a leading axis N).

    Each member is solved as :func:`jaxavoid.solver.solve` would (same start, same iterations
    while it converges within the first slice); see :class:`IterationPolicy` for how slow
    members continue. Problems are checked on the host first (errors name the batch index).

    Args:
      init: ``None`` (the scheduled straight line, like ``solve``) or ``(N, nvar)`` decision
        vectors; rows with NaN in their first entry use the default start.
      evaluate: optional ``evaluate(context, member, aux, problem, solution) -> pytree``
        (module-level function) computed in the compiled program; ``member["problem"]`` is the
        member's problem.
    """
    problems = to_host(problems)
    n = batch_size(problems)
    check_problem(problems, config)
    if options is None:
        options = default_options(problems)
    dtype = np.asarray(problems.leg.start).dtype
    nvar = num_variables(config.nstep)
    # Always carry a guess slot, so default and guessed starts share one compiled program.
    if init is None:
        x = np.full((n, nvar), np.nan, dtype)
    else:
        x = np.asarray(init, dtype=dtype)
        if x.shape != (n, nvar):
            raise InvalidProblemError("init", x.shape,
                                      f"must be (N={n}, nvar={nvar}) decision vectors")
    use = np.isfinite(x[:, 0])
    members = {"problem": problems, "x": np.where(use[:, None], x, 0.0)}
    modes = np.where(use, MODE_GUESS, MODE_DEFAULT).astype(np.int32)
    run = run_lanes(
        None, members, _build_problem, config, options, policy, evaluate=evaluate, modes=modes,
        devices=devices, keep_state=keep_state, progress=progress,
    )
    return _finish(run)
