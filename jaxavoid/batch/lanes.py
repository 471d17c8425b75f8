"""Batched solves: a pool of lanes stepped with the solver's public ``init / step / finish``.

A *member* is one problem to solve; a *lane* is a slot of the compiled, vmapped solver. A
:class:`LanePool` keeps ``policy.chunk_size`` lanes in flight and repeats:

1. **fill**: lanes without a member take the next waiting members; their solver state starts
   with :func:`jaxavoid.solver.init` inside the same compiled call (no extra round trip);
2. **step**: one compiled call advances every lane by at most ``policy.slice_iters``
   :func:`jaxavoid.solver.step` calls (a ``while_loop`` that stops when every lane is done; a
   finished lane's step is a no-op, so it never changes);
3. **retire**: lanes whose state is done hand it to the *finisher queue* and become free;
4. **compact**: when no member waits and few lanes are busy, the busy lanes move to a smaller
   pool (one more compiled shape), so the tail does not keep a wide batch busy;
5. **finish**: queued states pass through :func:`jaxavoid.solver.finish` (the exact verifier)
   and the caller's ``evaluate`` in batches of the pool width.

A member's state carries every counter of the solver (iterations, stall and acceptable-level
counts), so its iterates, iterations and result are those of :func:`jaxavoid.solve` on its own,
whichever lanes it shared and however its steps were sliced. Only the ``done`` flags and
iteration counts travel to the host after a call; :class:`BatchStats` records the host time per
call beside the device time.

Also here: :func:`solve_batch`, the batched counterpart of :func:`jaxavoid.solve`, pytree
helpers to stack, broadcast and index batched problems (numpy on the host), and sharding over
local devices.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InvalidProblemError
from ..nlp.model import num_variables
from ..problem import Config, Problem
from ..solver import interior
from ..solver.solution import Solution, SolverOptions, Status
from ..solver.state import where as state_where
from ..validate import check_problem

MODE_DEFAULT = 0
"""Lane mode: start from the solver's default seed, like ``solve(init=None)``."""
MODE_GUESS = 1
"""Lane mode: start from the member's own decision vector."""


# ----------------------------------------------------------------------------- policy


@dataclasses.dataclass(frozen=True)
class IterationPolicy:
    """How a batch spends its iterations (static, hashable).

    Attributes:
      chunk_size: lanes in flight (the batch shape of the compiled step); bounds the memory of
        one call. Rounded up to a multiple of the number of devices.
      slice_iters: steps per compiled call; after each call finished lanes are refilled. Short
        slices keep lanes busy, long ones save host round trips.
      max_iter: iteration budget of a member (default: ``options.max_iter``, as a single solve).
      compact_below: when no member waits and at most this fraction of the lanes is busy, the
        busy lanes move to a pool ``1 / compact_below`` times smaller (0 disables compaction).
      min_lanes: smallest pool compaction goes down to.
    """

    chunk_size: int = 64
    slice_iters: int = 10
    max_iter: int | None = None
    compact_below: float = 0.5
    min_lanes: int = 4

    def __post_init__(self):
        for name in ("chunk_size", "slice_iters", "min_lanes"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise InvalidProblemError(f"policy.{name}", v, "must be an integer >= 1")
        if self.max_iter is not None and (not isinstance(self.max_iter, int) or self.max_iter < 1):
            raise InvalidProblemError("policy.max_iter", self.max_iter, "must be None or >= 1")
        if not 0.0 <= float(self.compact_below) < 1.0:
            raise InvalidProblemError("policy.compact_below", self.compact_below,
                                      "must be in [0, 1)")

    def total_budget(self, options: SolverOptions) -> int:
        """Iterations a member may use."""
        return options.max_iter if self.max_iter is None else self.max_iter

    def ladder(self, ndev: int = 1) -> tuple:
        """Pool sizes, largest first: ``chunk_size`` shrunk by the compaction factor."""
        def up(n):
            return max(ndev, ndev * math.ceil(n / ndev))

        sizes = [up(self.chunk_size)]
        if self.compact_below > 0:
            factor = 1.0 / self.compact_below
            while True:
                nxt = up(max(self.min_lanes, int(sizes[-1] / factor)))
                if nxt >= sizes[-1]:
                    break
                sizes.append(nxt)
        return tuple(sizes)


class BatchStats(NamedTuple):
    """Work done by one batched run.

    Attributes:
      members: problems solved.
      calls: calls of the compiled step program.
      lane_iterations: steps executed, summed over lanes (idle lanes included): the cost of
        the run on hardware where a lane costs the same busy or idle.
      useful_iterations: steps the members themselves needed (their iterations, plus the
        converging step, which runs but is not counted in ``Solution.iterations``).
      wall_s: wall time of the run, seconds (compilation included on first use).
      pools: lane-pool sizes used.
      device_s: time spent inside the compiled step calls, seconds.
      host_s: time spent between them (filling, retiring, finishing), seconds.
    """

    members: int
    calls: int
    lane_iterations: int
    useful_iterations: int
    wall_s: float
    pools: tuple
    device_s: float = 0.0
    host_s: float = 0.0

    @property
    def efficiency(self) -> float:
        """``useful_iterations / lane_iterations`` (1 is no waste)."""
        return self.useful_iterations / max(self.lane_iterations, 1)


# ----------------------------------------------------------------------------- pytree helpers


def batch_size(tree) -> int:
    """Length of the leading axis shared by every leaf of ``tree``."""
    sizes = {np.shape(x)[0] for x in jax.tree_util.tree_leaves(tree)}
    if len(sizes) != 1:
        raise InvalidProblemError("batch", sorted(sizes), "leaves disagree on the batch size")
    return sizes.pop()


def take(tree, index):
    """Rows ``index`` of every leaf (numpy on the host)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[index], tree)


def stack(trees):
    """Stacks equal-shaped pytrees (e.g. problems) along a new leading axis (numpy)."""
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *trees)


def broadcast(tree, n: int):
    """``n`` copies of an unbatched pytree along a new leading axis (numpy)."""
    def rep(x):
        x = np.asarray(x)
        return np.broadcast_to(x, (n,) + x.shape).copy()

    return jax.tree_util.tree_map(rep, tree)


def to_host(tree):
    """Every leaf as a numpy array."""
    return jax.tree_util.tree_map(np.asarray, tree)


def concat(trees):
    """Concatenates batched pytrees along the leading axis (numpy)."""
    return jax.tree_util.tree_map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *trees)


# ----------------------------------------------------------------------------- devices


def local_mesh(devices=None):
    """A 1-D :class:`jax.sharding.Mesh` with axis ``"lanes"`` over ``devices``.

    ``devices=None`` takes every local device; an int takes the first that many; a sequence is
    used as given. Returns ``None`` for a single device (no sharding needed).
    """
    if devices is None:
        devs = jax.local_devices()
    elif isinstance(devices, int):
        devs = jax.local_devices()[:devices]
        if len(devs) < devices:
            raise InvalidProblemError("devices", devices,
                                      f"only {len(jax.local_devices())} local devices")
    else:
        devs = list(devices)
    if len(devs) <= 1:
        return None
    return jax.sharding.Mesh(np.asarray(devs), ("lanes",))


def local_members(n: int) -> np.ndarray:
    """Indices of the members this process solves in a multi-host run (round robin)."""
    return np.arange(jax.process_index(), n, jax.process_count())


# ----------------------------------------------------------------------------- the programs


def _lane_start(config, options, build, context, member, mode):
    """The solver state of a member at its start (default seed, or its guess)."""
    problem, guess, _ = build(context, member)
    state = interior.init(problem, config, options, None)
    if guess is None:
        return state
    guessed = interior.init(problem, config, options, guess)
    return state_where(mode == MODE_GUESS, guessed, state)


def _shard(fn, mesh, n_args):
    """``shard_map`` over the lane axis of every argument but the first (the context)."""
    if mesh is None:
        return fn
    spec = jax.sharding.PartitionSpec
    return jax.shard_map(fn, mesh=mesh, in_specs=(spec(),) + (spec("lanes"),) * n_args,
                         out_specs=spec("lanes"), check_vma=False)


class Programs(NamedTuple):
    """The compiled programs of a lane pool (one set per configuration, cached)."""

    start: Callable  # (context, members, modes) -> states
    advance: Callable  # (context, states, members, modes, refill) -> (states, trips)
    finish: Callable  # (context, members, states) -> (solutions, extras)


_PROGRAMS: dict = {}


def programs(config: Config, options: SolverOptions, build, evaluate, slice_iters: int,
             mesh=None) -> Programs:
    """The jitted (and, over several devices, shard_mapped) programs of a lane pool."""
    key = (config, options, build, evaluate, slice_iters,
           None if mesh is None else tuple(mesh.devices.flat))
    progs = _PROGRAMS.get(key)
    if progs is not None:
        return progs

    def start(context, members, modes):
        return jax.vmap(lambda m, md: _lane_start(config, options, build, context, m, md))(
            members, modes)

    def advance(context, states, members, modes, refill):
        fresh = start(context, members, modes)
        states = jax.vmap(state_where)(refill, fresh, states)

        def cond(carry):
            k, st = carry
            return (k < slice_iters) & ~jnp.all(st.done)

        def body(carry):
            k, st = carry
            return k + 1, jax.vmap(interior.step)(st)

        trips, states = jax.lax.while_loop(cond, body, (jnp.asarray(0), states))
        return states, jnp.broadcast_to(trips, refill.shape)

    def finish(context, members, states):
        def one(member, state):
            sol = interior.finish(state)
            if evaluate is None:
                return sol, None
            problem, _, aux = build(context, member)
            return sol, evaluate(context, member, aux, problem, sol)

        return jax.vmap(one)(members, states)

    progs = Programs(jax.jit(_shard(start, mesh, 2)), jax.jit(_shard(advance, mesh, 4)),
                     jax.jit(_shard(finish, mesh, 2)))
    _PROGRAMS[key] = progs
    return progs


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
    """

    def __init__(self, context, members, build: Callable, config: Config,
                 options: SolverOptions, policy: IterationPolicy, *, evaluate=None, modes=None,
                 devices=None, keep_state: bool = False):
        self.n = batch_size(members)
        if policy.max_iter is not None:
            options = dataclasses.replace(options, max_iter=policy.max_iter)
        self.members, self.context = members, context
        self.build, self.evaluate, self.keep_state = build, evaluate, keep_state
        self.mesh = local_mesh(devices)
        ndev = 1 if self.mesh is None else self.mesh.devices.size
        self.ladder = policy.ladder(ndev)
        self.policy = policy
        self.programs = programs(config, options, build, evaluate, policy.slice_iters,
                                 self.mesh)
        first = take(members, 0)
        has_guess = jax.eval_shape(lambda m: build(context, m)[1], first) is not None
        if modes is None:
            modes = np.full(self.n, MODE_GUESS if has_guess else MODE_DEFAULT, np.int32)
        self.modes = np.asarray(modes, np.int32)
        if self.modes.shape != (self.n,):
            raise InvalidProblemError("modes", self.modes.shape, f"must have shape ({self.n},)")
        self.context_dev = self._put_replicated(context)
        self.lanes = self.ladder[0]
        self.width = self.ladder[0]  # the finish program's batch
        self.lane_member = np.full(self.lanes, -1, np.int64)
        self.states = None
        self.next_member = 0
        self.finished: list = []  # (member, host state) awaiting finish
        self.iterations = np.zeros(self.n, np.int64)
        self.slices = np.zeros(self.n, np.int64)
        self.counters = _Counters()
        self.pools = [self.lanes]
        self.store = None
        self.treedef = None

    # -- devices --------------------------------------------------------------------------

    def _put_replicated(self, tree):
        if self.mesh is None:
            return jax.device_put(tree)
        spec = jax.sharding.PartitionSpec()
        return jax.device_put(tree, jax.sharding.NamedSharding(self.mesh, spec))

    def _put_lanes(self, tree):
        if self.mesh is None:
            return tree
        spec = jax.sharding.PartitionSpec("lanes")
        return jax.device_put(tree, jax.sharding.NamedSharding(self.mesh, spec))

    # -- the steps of the loop --------------------------------------------------------------

    def fill(self) -> np.ndarray:
        """Assigns waiting members to free lanes; returns the ``(lanes,)`` refill mask."""
        free = np.flatnonzero(self.lane_member < 0)
        count = min(len(free), self.n - self.next_member)
        slots = free[:count]
        self.lane_member[slots] = np.arange(self.next_member, self.next_member + count)
        self.next_member += count
        refill = np.zeros(self.lanes, bool)
        refill[slots] = True
        return refill

    def _lane_rows(self):
        """Member row per lane (idle lanes repeat a busy lane's member, so they cost no extra
        loop trips), and the mode per lane."""
        busy = np.flatnonzero(self.lane_member >= 0)
        src = np.where(self.lane_member >= 0, self.lane_member, self.lane_member[busy[0]])
        return take(self.members, src), self.modes[src]

    def step(self, refill: np.ndarray) -> np.ndarray:
        """One compiled call: refills the marked lanes and advances every lane by at most
        ``slice_iters`` steps. Returns the ``(lanes,)`` done flags."""
        rows, modes = self._lane_rows()
        t0 = time.perf_counter()
        if self.states is None:
            self.states = self.programs.start(self.context_dev, *self._put_lanes((rows, modes)))
        self.states, trips = self.programs.advance(
            self.context_dev, self.states, *self._put_lanes((rows, modes, refill)))
        done, iteration, status, trips = jax.device_get(
            (self.states.done, self.states.iteration, self.states.status, trips))
        self.counters.device_s += time.perf_counter() - t0
        busy = np.flatnonzero(self.lane_member >= 0)
        trips = int(np.max(trips))
        self.counters.calls += 1
        self.counters.lane_iterations += self.lanes * trips
        ids = self.lane_member[busy]
        self.slices[ids] += 1
        self.iterations[ids] = iteration[busy]
        return done

    def retire(self, done: np.ndarray) -> None:
        """Moves the states of finished lanes to the finisher queue and frees the lanes."""
        ended = np.flatnonzero(done & (self.lane_member >= 0))
        if ended.size == 0:
            return
        host = jax.device_get(self.states)
        status = np.asarray(host.status)
        for lane in ended:
            member = self.lane_member[lane]
            self.finished.append((member, jax.tree_util.tree_map(lambda a, i=lane: a[i], host)))
            self.counters.useful_iterations += int(self.iterations[member]) + int(
                status[lane] == Status.CONVERGED)
            self.lane_member[lane] = -1

    def compact(self) -> None:
        """Moves the busy lanes to a smaller pool when no member waits and few are busy."""
        busy = np.flatnonzero(self.lane_member >= 0)
        if self.next_member < self.n or busy.size == 0 or len(self.ladder) == 1:
            return
        target = min((size for size in self.ladder if size >= busy.size), default=self.lanes)
        if target >= self.lanes or busy.size > self.policy.compact_below * self.lanes:
            return
        keep = np.concatenate([busy, np.full(target - busy.size, busy[0])])
        host = jax.device_get(self.states)
        self.states = self._put_lanes(jax.tree_util.tree_map(lambda a: np.asarray(a)[keep],
                                                             host))
        self.lane_member = np.concatenate([self.lane_member[busy],
                                           np.full(target - busy.size, -1)])
        self.lanes = target
        self.pools.append(target)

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
            sol, extra = self.programs.finish(self.context_dev,
                                              *self._put_lanes((take(self.members, ids), states)))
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

    def run(self, progress=None, desc: str = "solve") -> LaneRun:
        """Fills, steps, retires, compacts and finishes until every member is done."""
        t_start = time.perf_counter()
        bar = _progress_bar(progress, self.n, desc)
        try:
            while True:
                refill = self.fill()
                if not np.any(self.lane_member >= 0):
                    break
                self.retire(self.step(refill))
                self.compact()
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


def run_lanes(context, members, build: Callable, config: Config, options: SolverOptions,
              policy: IterationPolicy, *, evaluate: Callable | None = None, modes=None,
              devices=None, keep_state: bool = False, progress=None,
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
      solution: stacked :class:`~jaxavoid.solution.Solution`. Only CONVERGED members carry a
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


def default_options(problems) -> SolverOptions:
    dtype = np.asarray(problems.leg.start).dtype
    return SolverOptions.for_dtype(dtype)


def solve_batch(
    problems: Problem,
    config: Config,
    options: SolverOptions | None = None,
    init=None,
    *,
    policy: IterationPolicy = IterationPolicy(),
    devices=None,
    keep_state: bool = False,
    progress=None,
    evaluate: Callable | None = None,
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
