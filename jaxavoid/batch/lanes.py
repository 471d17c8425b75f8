"""Batched solves: a lane scheduler with an iteration policy, sharded over local devices.

See :mod:`jaxavoid.batch` for the user-facing description. This module holds the machinery:

* :class:`IterationPolicy` and the host-side scheduler :func:`run_lanes`;
* :func:`solve_batch`, the batched counterpart of :func:`jaxavoid.solver.solve`;
* pytree helpers to stack, broadcast and index batched problems (numpy on the host).

A *member* is one problem to solve. The scheduler keeps ``lanes`` members in flight; each call
of the compiled *iterate* program advances every lane by at most ``slice_iters`` interior-point
iterations (``jax.vmap`` of the solver's start :func:`jaxavoid.solver._initial_point` and loop
:func:`jaxavoid.solver._iterate` with ``max_iter = slice_iters``) and returns. Lanes whose
member ended (converged, failed for good, or out of total budget) are refilled from the queue;
the others continue warm-started from their iterate, slacks and multipliers, exactly as
``solve(..., init=Solution)`` continues. When the queue is empty and few lanes are still
busy, they are compacted into a smaller lane pool (one more compiled shape), so the tail does
not keep a wide batch busy for one slow member. Ended members go through the *finish* program
(:func:`finalize`: the exact verification of :func:`jaxavoid.solver.finish`)
once, in batches of ``chunk_size``, instead of at every slice (a verification costs about
1.3 iterations, measured by ``bench/batch.py``).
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
from ..problem import Config, Problem
from ..solver import interior as solver
from ..solver.solution import Solution, SolverOptions, Status
from ..validate import check_problem

# Lane modes passed to the compiled program.
MODE_DEFAULT = 0  # start from the scheduled straight line (slightly perturbed), like solve()
MODE_GUESS = 1  # start from the member's own decision vector
MODE_CONTINUE = 2  # continue from the lane's (x, slacks, multipliers)

_STATE_FIELDS = ("slacks", "multipliers")


# ----------------------------------------------------------------------------- policy


@dataclasses.dataclass(frozen=True)
class IterationPolicy:
    """How a batch spends its iterations (static, hashable).

    Under ``vmap`` a ``while_loop`` runs until its slowest lane is done, and a fixed iteration
    cap leaves slow members unconverged. The scheduler therefore runs *slices*: every call of
    the compiled solve advances each lane by at most ``slice_iters`` iterations; finished lanes
    are refilled with waiting members, unfinished ones continue warm-started (their iterate,
    slacks and multipliers). A member is only ever reported as a result when its final status is
    ``CONVERGED`` (solved and verified); a member that fails keeps its failure status.

    Attributes:
      chunk_size: lanes in flight (the batch shape of the compiled solve); bounds the memory of
        one call. Rounded up to a multiple of the number of devices.
      slice_iters: iteration cap of one call (``SolverOptions.max_iter`` of the compiled solve).
        It must exceed ``options.acceptable_iter`` (10): the solver's counters restart with
        every slice (the stall count is carried across slices by the scheduler, the count of
        consecutive acceptable iterations is not).
      max_iter: total iteration budget of a member (default: ``options.max_iter``, as a single
        :func:`~jaxavoid.solver.solve`). A member gets whole slices until its total reaches it,
        so the effective budget is ``max_iter`` rounded up to a multiple of ``slice_iters``.
      compact_below: when no member waits and at most this fraction of the lanes is busy, the
        busy lanes move to a pool ``1 / compact_below`` times smaller (0 disables compaction).
      min_lanes: smallest pool compaction goes down to.
    """

    chunk_size: int = 64
    slice_iters: int = 25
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
        """Total iterations a member may use (a multiple of ``slice_iters``)."""
        budget = options.max_iter if self.max_iter is None else self.max_iter
        return self.slice_iters * max(1, math.ceil(budget / self.slice_iters))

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
      calls: calls of the compiled solve.
      lane_iterations: iterations executed, summed over lanes (padding lanes included): the
        cost of the run on hardware where a lane costs the same busy or idle.
      useful_iterations: iterations the members themselves needed (sum of their counts, plus
        the converging iteration, which runs but is not counted in ``Solution.iterations``).
      wall_s: wall time of the run, seconds (compilation included on first use).
      pools: lane-pool sizes used.
    """

    members: int
    calls: int
    lane_iterations: int
    useful_iterations: int
    wall_s: float
    pools: tuple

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


class LaneState(NamedTuple):
    """What the iterate program returns per lane (the solver's state after the slice)."""

    x: jnp.ndarray
    s: jnp.ndarray
    lam: jnp.ndarray
    iteration: jnp.ndarray
    status: jnp.ndarray
    kkt: jnp.ndarray
    best_violation: jnp.ndarray
    stall: jnp.ndarray


def _solution_init(x, s, lam):
    """A :class:`Solution` carrying only a warm start (the fields ``_initial_point`` reads)."""
    empty = dict.fromkeys(Solution._fields)
    empty.update(x=x, slacks=s, multipliers=lam)
    return Solution(**empty)


def _lane_iterate(config, options, build, context, member, x, s, lam, mode):
    """One lane, one slice: build the member's problem, start or continue it, iterate.

    Starts as :func:`jaxavoid.solver._solve` does: the default start (``init=None``), the
    member's guess (``init=x``) or the warm start ``init=Solution`` of a continued lane.
    """
    problem, guess, _ = build(context, member)
    xd, sd, ld = solver._initial_point(problem, config, options, None)
    if guess is not None:
        xg, sg, lg = solver._initial_point(problem, config, options, guess)
        use = mode == MODE_GUESS
        xd, sd, ld = (jnp.where(use, a, b) for a, b in ((xg, xd), (sg, sd), (lg, ld)))
    xc, sc, lc = solver._initial_point(problem, config, options, _solution_init(x, s, lam))
    cont = mode == MODE_CONTINUE
    x0, s0, l0 = (jnp.where(cont, a, b) for a, b in ((xc, xd), (sc, sd), (lc, ld)))
    st = solver._iterate(problem, config, options, x0, s0, l0)
    return LaneState(st.x, st.s, st.lam, st.iteration, st.status, st.kkt, st.best_violation,
                     st.stall)


def finalize(problem, config, options, state: LaneState) -> Solution:
    """The :class:`Solution` of a finished lane: :func:`jaxavoid.solver.finish`."""
    return solver.finish(problem, config, options, state)


def _lane_finish(config, options, build, evaluate, context, member, state):
    problem, _, aux = build(context, member)
    sol = finalize(problem, config, options, state)
    extra = None if evaluate is None else evaluate(context, member, aux, problem, sol)
    return sol, extra


_PROGRAMS: dict = {}


def _shard(fn, mesh, n_args):
    """``shard_map`` over the lane axis of every argument but the first (the context)."""
    if mesh is None:
        return fn
    P = jax.sharding.PartitionSpec
    return jax.shard_map(fn, mesh=mesh, in_specs=(P(),) + (P("lanes"),) * n_args,
                         out_specs=P("lanes"), check_vma=False)


def _programs(config, options, build, evaluate, mesh):
    """The jitted, vmapped (and, over several devices, shard_mapped) iterate / finish programs."""
    key = (config, options, build, evaluate, None if mesh is None else tuple(mesh.devices.flat))
    progs = _PROGRAMS.get(key)
    if progs is not None:
        return progs

    def iterate(context, member, x, s, lam, mode):
        one = lambda m, xx, ss, ll, md: _lane_iterate(  # noqa: E731
            config, options, build, context, m, xx, ss, ll, md
        )
        return jax.vmap(one)(member, x, s, lam, mode)

    def finish(context, member, state):
        def one(m, st):
            return _lane_finish(config, options, build, evaluate, context, m, st)

        return jax.vmap(one)(member, state)

    progs = (jax.jit(_shard(iterate, mesh, 5)), jax.jit(_shard(finish, mesh, 2)))
    _PROGRAMS[key] = progs
    return progs


def state_shapes(config, options, build, context, member_row):
    """``(nvar, m, dtype)``: sizes of the decision vector and of the slack vector of a member."""

    def f(member):
        problem, _, _ = build(context, member)
        x0, s0, _ = solver._initial_point(problem, config, options, None)
        return x0, s0

    x0, s0 = jax.eval_shape(f, member_row)
    return x0.shape[0], s0.shape[0], x0.dtype


# ----------------------------------------------------------------------------- scheduler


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


def run_lanes(
    context,
    members,
    build: Callable,
    config: Config,
    options: SolverOptions,
    policy: IterationPolicy,
    *,
    evaluate: Callable | None = None,
    modes=None,
    devices=None,
    keep_state: bool = False,
    progress=None,
    desc: str = "solve",
) -> LaneRun:
    """Solves every member under ``policy``; the generic engine behind the batch functions.

    Two compiled programs: *iterate* (one slice of interior-point iterations on every lane,
    at each lane-pool size) and *finish* (exact verification, objective, ``evaluate``; once per
    member, in batches of ``chunk_size``), so the verification is not paid at every slice.

    Args:
      context: pytree shared by all members (replicated on every device).
      members: pytree with a leading axis N; row i describes member i.
      build: ``build(context, member_row) -> (problem, guess or None, aux)``, pure and jittable;
        ``guess`` is an initial decision vector (used where ``modes == MODE_GUESS``), ``aux``
        anything ``evaluate`` needs. Must be a module-level function (it keys the compile cache).
      evaluate: optional ``evaluate(context, member_row, aux, problem, solution) -> pytree``,
        computed in the finish program.
      modes: ``(N,)`` MODE_DEFAULT / MODE_GUESS per member (default: all MODE_DEFAULT, or all
        MODE_GUESS when ``build`` returns a guess).
      devices: see :func:`local_mesh`.
      keep_state: keep the slacks and multipliers of every member (memory: N x m).
      progress: True for a tqdm bar, a callable ``f(n_finished_now)``, or None.
    """
    t_start = time.perf_counter()
    n = batch_size(members)
    mesh = local_mesh(devices)
    ndev = 1 if mesh is None else mesh.devices.size
    ladder = policy.ladder(ndev)
    budget = policy.total_budget(options)
    if policy.slice_iters <= getattr(options, "acceptable_iter", 0):
        raise InvalidProblemError(
            "policy.slice_iters", policy.slice_iters,
            f"must exceed options.acceptable_iter = {options.acceptable_iter}: the solver's "
            "acceptable-level stop counts consecutive iterations within one slice",
        )
    slice_opts = dataclasses.replace(options, max_iter=policy.slice_iters)
    iterate, finish = _programs(config, slice_opts, build, evaluate, mesh)
    first = take(members, 0)
    nvar, m, dtype = state_shapes(config, slice_opts, build, context, first)
    has_guess = jax.eval_shape(lambda mm: build(context, mm)[1], first) is not None
    if modes is None:
        modes = np.full(n, MODE_GUESS if has_guess else MODE_DEFAULT, np.int32)
    modes = np.asarray(modes, np.int32)
    if modes.shape != (n,):
        raise InvalidProblemError("modes", modes.shape, f"must have shape ({n},)")

    if mesh is not None:
        lane_sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("lanes"))
        context_dev = jax.device_put(
            context, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
        )
    else:
        lane_sharding = None
        context_dev = jax.device_put(context)

    def put(args):
        return args if lane_sharding is None else jax.device_put(args, lane_sharding)

    lanes = ladder[0]
    width = ladder[0]  # the finish program's batch
    lane_member = np.full(lanes, -1, np.int64)
    lane_x = np.zeros((lanes, nvar), dtype)
    lane_s = np.ones((lanes, m), dtype)
    lane_l = np.ones((lanes, m), dtype)
    lane_mode = np.zeros(lanes, np.int32)
    total = np.zeros(n, np.int64)
    slices = np.zeros(n, np.int64)
    best_violation = np.full(n, np.inf)
    since = np.zeros(n, np.int64)
    pending = []  # finished members awaiting finish: (member, x, s, lam, status, kkt)
    store = None
    treedef = None
    next_member = 0
    calls = 0
    lane_iterations = 0
    useful_iterations = 0
    pools = [lanes]
    bar = _progress_bar(progress, n, desc)

    def record(idx, sol_host, extra_host, rows):
        nonlocal store, treedef
        sol_kept = sol_host if keep_state else sol_host._replace(slacks=None, multipliers=None)
        leaves, td = jax.tree_util.tree_flatten((sol_kept, extra_host))
        if store is None:
            treedef = td
            store = [np.zeros((n,) + leaf.shape[1:], leaf.dtype) for leaf in leaves]
        for buf, leaf in zip(store, leaves, strict=True):
            buf[idx] = leaf[rows]

    def flush(final=False):
        while len(pending) >= width or (final and pending):
            group, pending[:] = pending[:width], pending[width:]
            k = len(group)
            src = np.arange(width) % k  # pad by repeating
            idx = np.array([g[0] for g in group])[src]
            state = LaneState(
                x=np.stack([g[1] for g in group])[src],
                s=np.stack([g[2] for g in group])[src],
                lam=np.stack([g[3] for g in group])[src],
                iteration=total[idx].astype(np.int32),
                status=np.array([g[4] for g in group], np.int32)[src],
                kkt=np.array([g[5] for g in group], dtype)[src],
                best_violation=np.zeros(width, dtype),
                stall=np.zeros(width, np.int32),
            )
            sol, extra = finish(context_dev, *put((take(members, idx), state)))
            sol, extra = jax.device_get((sol, extra))
            record(idx[:k], sol, extra, np.arange(k))
            if bar is not None:
                bar.update(int(k))

    try:
        while True:
            free = np.flatnonzero(lane_member < 0)
            take_n = min(len(free), n - next_member)
            if take_n:
                slots = free[:take_n]
                lane_member[slots] = np.arange(next_member, next_member + take_n)
                lane_mode[slots] = modes[next_member : next_member + take_n]
                next_member += take_n
            busy = np.flatnonzero(lane_member >= 0)
            if busy.size == 0:
                break
            if next_member >= n and len(ladder) > 1:
                target = min((size for size in ladder if size >= busy.size), default=lanes)
                if target < lanes and busy.size <= policy.compact_below * lanes:
                    keep = np.concatenate([busy, np.full(target - busy.size, -1)])
                    sel = np.where(keep >= 0, keep, 0)
                    lane_x, lane_s, lane_l, lane_mode = (
                        a[sel] for a in (lane_x, lane_s, lane_l, lane_mode)
                    )
                    lane_member = np.where(keep >= 0, lane_member[sel], -1)
                    lanes = target
                    pools.append(lanes)
                    busy = np.flatnonzero(lane_member >= 0)
            # Idle lanes repeat a busy lane, so they never lengthen the call's while_loop.
            src = np.where(lane_member >= 0, np.arange(lanes), busy[0])
            args = (take(members, lane_member[src]), lane_x[src], lane_s[src], lane_l[src],
                    lane_mode[src])
            st = jax.device_get(iterate(context_dev, *put(args)))
            calls += 1
            it = np.asarray(st.iteration, np.int64)[busy]
            status = np.asarray(st.status)[busy]
            # Loop trips of this call: the converging iteration runs but is not counted.
            need = it + (status == Status.CONVERGED)
            lane_iterations += lanes * int(min(need.max(), policy.slice_iters))
            useful_iterations += int(need.sum())
            mids = lane_member[busy]
            total[mids] += it
            slices[mids] += 1
            # The solver's stall test (no 10 % drop of the violation for stall_iters
            # iterations) restarts with every slice; keep its count across slices here.
            sb = np.asarray(st.best_violation)[busy]
            improved = (sb < 0.9 * best_violation[mids]) | (sb < options.tol)
            since[mids] = np.where(improved, np.asarray(st.stall)[busy], since[mids] + it)
            best_violation[mids] = np.minimum(best_violation[mids], sb)
            stalled = (since[mids] >= options.stall_iters) & (status != Status.CONVERGED)
            hit_cap = it >= policy.slice_iters
            resumable = np.isin(status, (Status.ITERATION_LIMIT, Status.INFEASIBLE))
            again = hit_cap & resumable & (total[mids] < budget) & ~stalled
            final_status = np.where(stalled & resumable, Status.INFEASIBLE, status)
            for j, lane in enumerate(busy):
                if again[j]:
                    continue
                pending.append((lane_member[lane], st.x[lane], st.s[lane], st.lam[lane],
                                final_status[j], st.kkt[lane]))
                lane_member[lane] = -1
            cont = busy[again]
            lane_x[cont] = st.x[cont]
            lane_s[cont] = st.s[cont]
            lane_l[cont] = st.lam[cont]
            lane_mode[cont] = MODE_CONTINUE
            flush()
        flush(final=True)
    finally:
        if bar is not None and progress is True:
            bar.close()

    sol_all, extras = jax.tree_util.tree_unflatten(treedef, store)
    stats = BatchStats(
        members=n,
        calls=calls,
        lane_iterations=lane_iterations,
        useful_iterations=useful_iterations,
        wall_s=time.perf_counter() - t_start,
        pools=tuple(dict.fromkeys(pools)),
    )
    return LaneRun(sol_all, extras, total, slices, stats)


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
    nvar = 3 * (config.nstep - 2) + 1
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


def chunks(n: int, size: int):
    """``[(start, stop), ...]`` covering ``range(n)`` in blocks of ``size``."""
    return [(i, min(i + size, n)) for i in range(0, n, size)]
