"""Multi-start: several initial guesses per problem solved in parallel, the best verified kept.

Seeds (decision vectors in the layout of :mod:`jaxavoid.nlp`), built by :func:`seed_guesses`:

* ``line``: the scheduled straight line, exactly the start of :func:`jaxavoid.solver.solve`;
* ``left`` / ``right``: the line bent sideways by ``detour * sin(pi s)`` (s = 0..1 along the
  leg) to the left / right of the direction of travel, flown in ``tf_sched`` times the length
  ratio (so the scheduled speed is kept);
* ``over``: the line bent upwards by the same bump, clipped to the height band (3D only: not
  generated with ``horizontal_only``);
* ``slow``: the line flown in ``slow * tf_sched`` (lets a crossing obstacle pass first).

``detour`` defaults to 1.5 times the largest safety distance of the active obstacles (1 m
without obstacles). All seeds of all problems run through one batch
(:func:`jaxavoid.batch_core.solve_batch`); per problem the CONVERGED seed of least objective
wins. Because the ``line`` seed is the single-start solve, a multi-start result is never worse
than it.

:func:`random_problems` generates seeded random rooms, legs and crossing obstacles (all of one
static shape, so they batch together) for benchmarks such as ``bench/batch.py``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import nlp, solver
from .batch_core import BatchResult, IterationPolicy, batch_size, broadcast, solve_batch, to_host
from .errors import InvalidProblemError
from .problem import Config, Problem, make_leg, make_obstacles, make_problem, make_room
from .solution import SolverOptions, Status
from .validate import check_problem

SEEDS_3D = ("line", "left", "right", "over", "slow")
SEEDS_2D = ("line", "left", "right", "slow")


def default_seeds(config: Config) -> tuple:
    """The seed names used by default: with ``over`` unless ``config.horizontal_only``."""
    return SEEDS_2D if config.horizontal_only else SEEDS_3D


def _seed_vector(problem: Problem, config: Config, name: str, detour, slow, perturbation):
    """One seed's decision vector (jittable, unbatched problem)."""
    n = config.nstep
    leg = problem.leg
    dtype = leg.start.dtype
    s = jnp.linspace(0.0, 1.0, n, dtype=dtype)
    line = leg.start[None] + s[:, None] * (leg.end - leg.start)[None]
    bump = jnp.sin(jnp.pi * s)[:, None]
    d = leg.end - leg.start
    horiz = jnp.array([-d[1], d[0], 0.0], dtype)
    hn = jnp.linalg.norm(horiz)
    left = jnp.where(hn > 1e-9, horiz / jnp.where(hn > 1e-9, hn, 1.0),
                     jnp.array([0.0, 1.0, 0.0], dtype))
    up = jnp.array([0.0, 0.0, 1.0], dtype)
    tf = leg.tf_sched
    if name == "line":
        return solver._perturb(nlp.pack(line, tf), problem, config, perturbation)
    if name == "slow":
        return solver._perturb(nlp.pack(line, slow * tf), problem, config, perturbation)
    if name in ("left", "right"):
        sign = 1.0 if name == "left" else -1.0
        pos = line + sign * detour * bump * left[None]
    elif name == "over":
        room_top = problem.room.h_max
        pos = line + detour * bump * up[None]
        pos = pos.at[:, 2].set(jnp.clip(pos[:, 2], 0.0, room_top))
    else:
        raise InvalidProblemError("seed", name, f"must be one of {SEEDS_3D}")
    length = jnp.sum(jnp.linalg.norm(jnp.diff(pos, axis=0), axis=-1))
    ratio = length / jnp.maximum(jnp.linalg.norm(d), 1e-9)
    return nlp.pack(pos, tf * jnp.maximum(ratio, 1.0))


def default_detour(problem: Problem):
    """1.5 x the largest active safety distance (1 m without obstacles), metres, ``(...)``."""
    obs = problem.obstacles
    d = jnp.where(obs.mask, obs.d_safety + 0.0 * obs.inflation, 0.0)
    big = jnp.max(d, axis=-1)
    return jnp.where(jnp.any(obs.mask, axis=-1), 1.5 * big, 1.0)


def seed_guesses(problems: Problem, config: Config, seeds=None, *, detour=None, slow=1.5,
                 options: SolverOptions | None = None) -> np.ndarray:
    """``(N, S, nvar)`` initial decision vectors for batched ``problems`` and the named seeds."""
    seeds = default_seeds(config) if seeds is None else tuple(seeds)
    bad = [s for s in seeds if s not in SEEDS_3D]
    if bad:
        raise InvalidProblemError("seeds", bad, f"unknown; expected names from {SEEDS_3D}")
    if config.horizontal_only and "over" in seeds:
        raise InvalidProblemError("seeds", "over",
                                  "needs 3D flight (config.horizontal_only is set)")
    if not slow > 0:
        raise InvalidProblemError("slow", slow, "must be > 0")
    options = options or SolverOptions()

    def one(problem, det):
        return jnp.stack([_seed_vector(problem, config, s, det, slow, options.perturbation)
                          for s in seeds])

    problems = jax.tree_util.tree_map(jnp.asarray, problems)
    det = default_detour(problems) if detour is None else jnp.broadcast_to(
        jnp.asarray(detour, problems.leg.start.dtype), problems.leg.tf_sched.shape
    )
    return np.asarray(jax.jit(jax.vmap(one))(problems, det))


class MultiStartResult(NamedTuple):
    """Result of :func:`multistart` (numpy, leading axis N problems, S seeds).

    Attributes:
      best: the winning :class:`~jaxavoid.solution.Solution` per problem (NaN plan fields and
        the line seed's failure status where no seed converged).
      best_seed: ``(N,)`` index into ``seeds`` of the winner, -1 where none converged.
      seeds: seed names.
      status: ``(N, S)`` final status per seed. objective: ``(N, S)`` (NaN where not converged).
      batch: the :class:`~jaxavoid.batch_core.BatchResult` of all N x S solves.
    """

    best: object
    best_seed: np.ndarray
    seeds: tuple
    status: np.ndarray
    objective: np.ndarray
    batch: BatchResult

    @property
    def converged(self) -> np.ndarray:
        return self.best_seed >= 0

    @property
    def line_objective(self) -> np.ndarray:
        """``(N,)`` objective of the single-start (``line``) solve, NaN where it failed."""
        return self.objective[:, self.seeds.index("line")] if "line" in self.seeds else None


def multistart(
    problems: Problem,
    config: Config,
    options: SolverOptions | None = None,
    *,
    seeds=None,
    detour=None,
    slow: float = 1.5,
    policy: IterationPolicy = IterationPolicy(),
    devices=None,
    progress=None,
) -> MultiStartResult:
    """Solves every problem from several seeds in one batch and keeps the best verified plan.

    Args:
      problems: a :class:`Problem` with a leading axis N (an unbatched one is taken as N = 1).
      seeds: seed names (default :func:`default_seeds`); ``line`` starts exactly as ``solve``.
      detour: lateral / vertical bump of the detour seeds, metres (default 1.5 x d_safety).
      slow: duration factor of the ``slow`` seed.
    """
    problems = to_host(problems)
    single = np.ndim(problems.leg.tf_sched) == 0
    if single:
        problems = broadcast(problems, 1)
    n = batch_size(problems)
    check_problem(problems, config)
    seeds = default_seeds(config) if seeds is None else tuple(seeds)
    guesses = seed_guesses(problems, config, seeds, detour=detour, slow=slow, options=options)
    s = len(seeds)
    rep = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), s, axis=0), problems)
    init = guesses.reshape(n * s, -1).copy()
    if "line" in seeds:  # the line seed starts exactly as solve() does
        init[np.arange(n) * s + seeds.index("line"), 0] = np.nan
    batch = solve_batch(rep, config, options, init, policy=policy, devices=devices,
                        progress=progress)
    status = np.asarray(batch.solution.status).reshape(n, s)
    obj = np.asarray(batch.solution.objective, float).reshape(n, s)
    ok = status == Status.CONVERGED
    masked = np.where(ok, obj, np.inf)
    best_seed = np.where(ok.any(axis=1), np.argmin(masked, axis=1), -1)
    fallback = seeds.index("line") if "line" in seeds else 0
    pick = np.arange(n) * s + np.where(best_seed >= 0, best_seed, fallback)
    best = jax.tree_util.tree_map(lambda x: np.asarray(x)[pick], batch.solution)
    return MultiStartResult(best, best_seed, seeds, status, np.where(ok, obj, np.nan), batch)


# ----------------------------------------------------------------------------- random scenes


class RandomScene(NamedTuple):
    """Description of one random problem (host values, metres / seconds)."""

    room_size: tuple
    h_max: float
    boxes: int
    obstacle_speed: float
    crossing_fraction: float


CLUTTER = ("room", "leg")


def _random_scene(rng, nstep, horizontal_only, max_boxes, dtype, pad, clutter):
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
    nb = int(rng.integers(1, max_boxes + 1))
    clearance = 0.3
    normal = np.array([start[1] - end[1], end[0] - start[0], 0.0])
    normal /= np.linalg.norm(normal)
    for _ in range(nb):
        for _attempt in range(50):
            if clutter == "leg":  # beside the leg's middle part: the side of a detour matters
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


def random_problems(n: int, seed: int = 0, *, nstep: int = 50, horizontal_only: bool = False,
                    max_boxes: int = 5, clutter: str = "room", dtype: str = "float64"):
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
    scheduled position, so detours to either side, over, or a wait are all candidates. Draws
    that fail :func:`jaxavoid.validate.check_problem` are redrawn.
    """
    if not isinstance(n, int) or n < 1:
        raise InvalidProblemError("n", n, "must be an integer >= 1")
    if clutter not in CLUTTER:
        raise InvalidProblemError("clutter", clutter, f"must be one of {CLUTTER}")
    rng = np.random.default_rng(seed)
    config = Config(nstep=nstep, horizontal_only=horizontal_only)
    pad = 4 + max_boxes
    out, scenes = [], []
    while len(out) < n:
        problem, desc = _random_scene(rng, nstep, horizontal_only, max_boxes, dtype, pad,
                                      clutter)
        try:
            check_problem(problem, config)
        except InvalidProblemError:
            continue
        out.append(to_host(problem))
        scenes.append(desc)
    stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *out)
    return stacked, config, scenes
