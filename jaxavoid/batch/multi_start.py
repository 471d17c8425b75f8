"""Multi-start: several initial guesses per problem solved in parallel, the best verified kept.

Seeds are those of :mod:`jaxavoid.nlp.seeds` (``line``, ``left``, ``right``, ``over``,
``slow``), built by :func:`jaxavoid.nlp.seeds.seed_guesses`. The problems that none of them
solves get a second round from the fall-back seeds (the wider and slower detours,
:func:`jaxavoid.nlp.seeds.fallback_seeds`): the usual failure there is a moving obstacle that
the default detours meet on the wrong side or at the wrong time.

``detour`` defaults to 1.5 times the largest safety distance of the active obstacles (1 m
without obstacles). All seeds of all problems run through one batch
(:func:`jaxavoid.batch.solve_batch`); per problem the CONVERGED seed of least objective
wins. Because the ``line`` seed is the single-start solve, a multi-start result is never worse
than it. A member restarts (``SolverOptions.restart_seeds``) only from the seeds that neither
round holds: with the default seeds, no member restarts.

:func:`random_problems` generates seeded random rooms, legs and crossing obstacles (all of one
static shape, so they batch together) for benchmarks such as ``bench/batch.py``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import jax
import numpy as np
import numpy.typing as npt

from ..errors import InvalidProblemError
from ..nlp.seeds import check_seeds, fallback_seeds, seed_guesses
from ..nlp.verifier import segment_enters_box
from ..problem import Config, Problem, make_leg, make_obstacles, make_problem, make_room
from ..solver.solution import SolverOptions, Status
from ..validate import check_problem
from .devices import Devices
from .lanes import BatchResult, Progress, default_options, solve_batch
from .policy import IterationPolicy
from .trees import batch_size, broadcast, to_host


class MultiStartResult(NamedTuple):
    """Result of :func:`multistart` (numpy, leading axis N problems, S seeds in all).

    Attributes:
      best: the winning :class:`~jaxavoid.solver.solution.Solution` per problem (NaN plan fields and
        the line seed's failure status where no seed converged).
      best_seed: ``(N,)`` index into ``seeds`` of the winner, -1 where none converged.
      seeds: seed names: the first round's, then the fall-back round's.
      status: ``(N, S)`` final status per seed, :data:`NOT_TRIED` where a fall-back seed did
        not run (a first-round seed had converged). objective: ``(N, S)`` (NaN where not
        converged or not tried).
      batch: the :class:`~jaxavoid.batch.BatchResult` of the first round's N x S1 solves.
      fallback_batch: that of the fall-back round (None where it did not run).
    """

    best: object
    best_seed: np.ndarray
    seeds: tuple
    status: np.ndarray
    objective: np.ndarray
    batch: BatchResult
    fallback_batch: BatchResult | None = None

    @property
    def converged(self) -> np.ndarray:
        return self.best_seed >= 0

    @property
    def line_objective(self) -> np.ndarray:
        """``(N,)`` objective of the single-start (``line``) solve, NaN where it failed."""
        return self.objective[:, self.seeds.index("line")] if "line" in self.seeds else None


NOT_TRIED = -1
"""Status of a seed that did not run (:attr:`MultiStartResult.status`)."""


def multistart(
    problems: Problem,
    config: Config,
    options: SolverOptions | None = None,
    *,
    seeds: Sequence[str] | None = None,
    fallback: Sequence[str] | None = None,
    detour: npt.ArrayLike | None = None,
    slow: float = 1.5,
    policy: IterationPolicy = IterationPolicy(),
    devices: Devices = None,
    progress: Progress = None,
) -> MultiStartResult:
    """Solves every problem from several seeds in one batch and keeps the best verified plan.

    The problems that no seed solves are solved again from the ``fallback`` seeds, in a
    second batch; the best verified plan of both rounds wins.

    Args:
      problems: a :class:`Problem` with a leading axis N (an unbatched one is taken as N = 1).
      seeds: seed names (default :func:`default_seeds`); ``line`` starts exactly as ``solve``.
      fallback: seed names of the second round (default :func:`fallback_seeds`: the wider and
        slower detours); ``()`` turns it off.
      detour: lateral / vertical bump of the detour seeds, metres (default 1.5 x d_safety).
      slow: duration factor of the ``slow`` and ``slow_*`` seeds.
    """
    problems = to_host(problems)
    single = np.ndim(problems.leg.tf_sched) == 0
    if single:
        problems = broadcast(problems, 1)
    n = batch_size(problems)
    check_problem(problems, config)
    seeds = check_seeds(seeds, config)
    fallback = check_seeds(fallback_seeds(config) if fallback is None else fallback, config)
    options = options or default_options(problems)
    options = dataclasses.replace(options, restart_seeds=tuple(
        k for k in options.restart_seeds if k not in seeds + fallback))

    def run(members, kinds):
        """Status and objective ``(len(members), len(kinds))`` and the batch result."""
        part = jax.tree_util.tree_map(lambda x: np.asarray(x)[members], problems)
        part_detour = None if detour is None else np.broadcast_to(detour, (n,))[members]
        guesses = seed_guesses(part, config, kinds, detour=part_detour, slow=slow,
                               perturbation=options.perturbation)
        k, m = len(kinds), len(members)
        rep = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), k, axis=0), part)
        init = guesses.reshape(m * k, -1).copy()
        if "line" in kinds:  # the line seed starts exactly as solve() does
            init[np.arange(m) * k + kinds.index("line"), 0] = np.nan
        batch = solve_batch(rep, config, options, init, policy=policy, devices=devices,
                            progress=progress)
        status = np.asarray(batch.solution.status).reshape(m, k)
        obj = np.asarray(batch.solution.objective, float).reshape(m, k)
        return status, obj, batch

    status, obj, batch = run(np.arange(n), seeds)
    unsolved = np.flatnonzero(~(status == Status.CONVERGED).any(axis=1))
    solutions = [batch.solution]
    status = np.concatenate([status, np.full((n, len(fallback)), NOT_TRIED)], axis=1)
    obj = np.concatenate([obj, np.full((n, len(fallback)), np.nan)], axis=1)
    fallback_batch = None
    if fallback and unsolved.size:
        more_status, more_obj, fallback_batch = run(unsolved, fallback)
        status[unsolved, len(seeds):] = more_status
        obj[unsolved, len(seeds):] = more_obj
        solutions.append(fallback_batch.solution)
    all_seeds = seeds + fallback
    ok = status == Status.CONVERGED
    best_seed = np.where(ok.any(axis=1), np.argmin(np.where(ok, obj, np.inf), axis=1), -1)
    best = _pick(solutions, best_seed, len(seeds), len(fallback), unsolved,
                 seeds.index("line") if "line" in seeds else 0)
    return MultiStartResult(best, best_seed, all_seeds, status, np.where(ok, obj, np.nan),
                            batch, fallback_batch)


def _pick(solutions: list, best_seed: np.ndarray, first: int, second: int,
          unsolved: np.ndarray, fallback_index: int):
    """The winning solution per problem from the first round's ``(N * first)`` solutions and
    the fall-back round's ``(len(unsolved) * second)``, if any (``fallback_index``: the
    first-round seed whose solution stands where none converged)."""
    n = best_seed.shape[0]
    rows = np.where(best_seed >= 0, best_seed, fallback_index)
    late = n * first + np.searchsorted(unsolved, np.arange(n)) * second + rows - first
    index = np.where(rows < first, np.arange(n) * first + rows, late)
    return jax.tree_util.tree_map(
        lambda *parts: np.concatenate([np.asarray(p) for p in parts])[index], *solutions)


# ----------------------------------------------------------------------------- random scenes


class RandomScene(NamedTuple):
    """Description of one random problem (host values, metres / seconds)."""

    room_size: tuple
    h_max: float
    boxes: int
    obstacle_speed: float
    crossing_fraction: float
    line_blocked: bool = False


CLUTTER = ("room", "leg")


def _random_scene(rng, nstep, horizontal_only, min_boxes, max_boxes, dtype, pad, clutter,
                  blocked):
    w = rng.uniform(12.0, 17.0)
    ly = rng.uniform(8.0, 13.0)
    h_max = 2.5 if horizontal_only else rng.uniform(3.0, 4.5)
    wall_h = h_max + 0.5
    centers = [[w / 2, -0.1, wall_h / 2], [w / 2, ly + 0.1, wall_h / 2],
               [-0.1, ly / 2, wall_h / 2], [w + 0.1, ly / 2, wall_h / 2]]
    halves = [[w / 2 + 0.2, 0.1, wall_h / 2], [w / 2 + 0.2, 0.1, wall_h / 2],
              [0.1, ly / 2, wall_h / 2], [0.1, ly / 2, wall_h / 2]]
    z = rng.uniform(1.0, 1.8) if not horizontal_only else 1.2
    start = np.array([rng.uniform(1.5, 2.5), rng.uniform(1.5, ly - 1.5), z])
    end = np.array([rng.uniform(w - 2.5, w - 1.5), rng.uniform(1.5, ly - 1.5), z])
    nb = int(rng.integers(min_boxes, max_boxes + 1))
    clearance = 0.3
    normal = np.array([start[1] - end[1], end[0] - start[0], 0.0])
    normal /= np.linalg.norm(normal)
    block = rng.uniform() < blocked
    for ib in range(nb):
        for _attempt in range(50):
            if block and ib == 0:  # on the straight line: the start passes through a box
                xy = (start + rng.uniform(0.3, 0.7) * (end - start)
                      + rng.uniform(-0.2, 0.2) * normal)[:2]
            elif clutter == "leg":  # beside the leg's middle part: the side of a detour matters
                xy = (start + rng.uniform(0.25, 0.75) * (end - start)
                      + rng.choice([-1.0, 1.0]) * rng.uniform(1.2, 2.5) * normal)[:2]
            else:
                xy = np.array([rng.uniform(1.0, w - 1.0), rng.uniform(1.0, ly - 1.0)])
            if rng.uniform() < 0.5:  # column, floor to ceiling
                half = [rng.uniform(0.2, 0.4), rng.uniform(0.2, 0.4), wall_h / 2]
                c = [xy[0], xy[1], wall_h / 2]
            else:  # low furniture: a desk or crates that can be flown over in 3D
                hz = rng.uniform(0.3, 0.7)
                half = [rng.uniform(0.3, 1.2), rng.uniform(0.3, 1.2), hz]
                c = [xy[0], xy[1], hz]
            c, half = np.asarray(c), np.asarray(half)
            clear = all(np.any(np.abs(p - c) > half + clearance + 0.5) for p in (start, end))
            if clear:
                centers.append(c.tolist())
                halves.append(half.tolist())
                break
    room = make_room(np.asarray(centers), np.asarray(halves), clearance=clearance, h_max=h_max,
                     pad_to=pad, dtype=dtype)
    v_max, a_max = 2.0, 1.0
    length = float(np.linalg.norm(end - start))
    tf_sched = length / v_max * rng.uniform(1.0, 1.15)
    hover = rng.uniform() < 0.5
    leg = make_leg(start, end, tf_sched, v_start=np.zeros(3) if hover else None, dtype=dtype)
    u = rng.uniform(0.35, 0.65)
    cross = start + u * (end - start)
    t_cross = u * tf_sched
    speed = 0.0 if rng.uniform() < 0.2 else rng.uniform(0.5, 1.5)
    heading = rng.uniform(0.0, 2 * np.pi)
    vel = speed * np.array([np.cos(heading), np.sin(heading), 0.0])
    spread = 0.05 if clutter == "leg" else 0.2
    offset = rng.normal(0.0, spread, 3) * np.array([1.0, 1.0, 0.0])
    p0 = cross - vel * t_cross + offset
    coeffs = np.stack([p0, vel, np.zeros(3)], axis=1)
    obstacles = make_obstacles([coeffs], [1.0], dtype=dtype)
    problem = make_problem(room, leg, v_max=v_max, a_max=a_max, a=1.0,
                           b=float(rng.choice([1.0, 3.0, 10.0])), obstacles=obstacles, dtype=dtype)
    desc = RandomScene((w, ly), h_max, nb, speed, u)
    return problem, desc


_MAX_REJECTED_PER_PROBLEM = 50
"""Draws that may fail validation per accepted problem before :func:`random_problems` gives up."""


def random_problems(n: int, seed: int = 0, *, nstep: int = 50, horizontal_only: bool = False,
                    max_boxes: int = 5, clutter: str = "room", dtype: str = "float64",
                    min_boxes: int = 1,
                    blocked: float = 0.0) -> tuple[Problem, Config, list[RandomScene]]:
    """``n`` seeded random problems of one static shape, as ``(batched Problem, Config, scenes)``.

    Each: a rectangular room 12-17 m x 8-13 m (ceiling 3-4.5 m, or 2.5 m with
    ``horizontal_only``) with four walls and 1..``max_boxes`` columns or low furniture, a leg
    across it (2 m/s, 1 m/s^2, scheduled duration 1-1.15 x the fastest), half of them starting
    from hover, and one obstacle (20 % static, else 0.5-1.5 m/s in a random direction) that
    reaches the leg within ~0.2 m of the UAV's scheduled crossing point when the UAV gets
    there (so the straight line conflicts), safety distance 1 m; weights a = 1, b in
    {1, 3, 10} (b > 0 keeps the optimum unique; in 3D flying over costs nothing, as the cost
    only counts horizontal deviation). With ``clutter="leg"`` the boxes stand 1.2-2.5 m beside
    the middle of the leg (either side) and the obstacle crosses within ~0.05 m of the UAV's
    scheduled position, so detours to either side, over, or a wait are all candidates. With
    probability ``blocked`` the first box stands on the straight line (within 0.2 m of it, in
    its middle 40 %), so the straight-line start passes through an inflated box. The number of
    boxes (walls excluded) is uniform in ``min_boxes .. max_boxes``. Draws that fail
    :func:`jaxavoid.validate.check_problem` are redrawn.
    """
    if not isinstance(n, int) or n < 1:
        raise InvalidProblemError("n", n, "must be an integer >= 1")
    if not 0 <= min_boxes <= max_boxes:
        raise InvalidProblemError("min_boxes", min_boxes, f"must be in [0, max_boxes={max_boxes}]")
    if not 0.0 <= blocked <= 1.0:
        raise InvalidProblemError("blocked", blocked, "must be a probability in [0, 1]")
    if clutter not in CLUTTER:
        raise InvalidProblemError("clutter", clutter, f"must be one of {CLUTTER}")
    rng = np.random.default_rng(seed)
    config = Config(nstep=nstep, horizontal_only=horizontal_only)
    pad = 4 + max_boxes
    out, scenes, rejected = [], [], 0
    while len(out) < n:
        problem, desc = _random_scene(rng, nstep, horizontal_only, min_boxes, max_boxes, dtype,
                                      pad, clutter, blocked)
        try:
            check_problem(problem, config)
        except InvalidProblemError as error:
            rejected += 1
            if rejected > _MAX_REJECTED_PER_PROBLEM * (len(out) + 1):
                raise InvalidProblemError(
                    "nstep", nstep, f"gives valid random problems too rarely ({len(out)} of "
                    f"{len(out) + rejected} draws); the last draw failed with: {error}") from None
            continue
        out.append(to_host(problem))
        scenes.append(desc)
    stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *out)
    room, leg = stacked.room, stacked.leg
    inflated = room.halves + room.clearance[:, None, None]
    hits = segment_enters_box(leg.start[:, None], leg.end[:, None], room.centers, inflated)
    blocked_line = np.asarray(np.any(np.asarray(hits) & room.mask, axis=1))
    scenes = [sc._replace(line_blocked=bool(b)) for sc, b in zip(scenes, blocked_line,
                                                                  strict=True)]
    return stacked, config, scenes
