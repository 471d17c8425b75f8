"""Initial guesses (seeds) of the collocation NLP, shared by the solver, multi-start and mission.

Every seed is a decision vector in the layout of :mod:`jaxavoid.nlp.model` (interior points,
then tf). Kinds, with ``s = 0..1`` along the leg:

* ``line``: the scheduled straight line flown in ``tf_sched``, shifted sideways by
  ``perturbation * sin(pi s)`` so that no node sits exactly on an obstacle's centre (where the
  distance has no gradient). This is the default start of :func:`jaxavoid.solve`;
* ``left`` / ``right``: the line bent by ``detour * sin(pi s)`` to the left / right of the
  direction of travel (:func:`jaxavoid.nlp.numerics.leg_frame`), flown in ``tf_sched`` times
  the length ratio, so the scheduled speed is kept;
* ``over``: the line bent upwards by the same bump, clipped to the height band (3D only);
* ``slow``: the perturbed line flown in ``slow * tf_sched`` (lets a crossing obstacle pass).

Every seed is the straight line bent along one direction (:func:`bent_line`), which the
mission runner also builds its starts from. Everything is jittable and works on one unbatched
problem; :func:`seed_guesses` maps it over a batch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InvalidProblemError
from ..problem import Config, Problem
from .model import pack
from .numerics import leg_frame

SEEDS_3D = ("line", "left", "right", "over", "slow")
SEEDS_2D = ("line", "left", "right", "slow")


def default_seeds(config: Config) -> tuple:
    """The seed kinds used by default: with ``over`` unless ``config.horizontal_only``."""
    return SEEDS_2D if config.horizontal_only else SEEDS_3D


def check_seeds(seeds, config: Config) -> tuple:
    """The seed kinds as a tuple; :class:`InvalidProblemError` for unknown or unusable ones."""
    seeds = default_seeds(config) if seeds is None else tuple(seeds)
    bad = [s for s in seeds if s not in SEEDS_3D]
    if bad:
        raise InvalidProblemError("seeds", bad, f"unknown; expected names from {SEEDS_3D}")
    if config.horizontal_only and "over" in seeds:
        raise InvalidProblemError("seeds", "over", "needs 3D flight (config.horizontal_only is set)")
    return seeds


def straight_line(problem: Problem, config: Config):
    """The scheduled straight leg at ``nstep`` evenly spaced points, ``(nstep, 3)`` metres."""
    leg = problem.leg
    s = jnp.linspace(0.0, 1.0, config.nstep, dtype=leg.start.dtype)[:, None]
    return leg.start[None] + s * (leg.end - leg.start)[None]


def bump(config: Config, dtype):
    """``sin(pi s)`` at the collocation points, ``(nstep, 1)``: zero at both end points."""
    s = jnp.linspace(0.0, 1.0, config.nstep, dtype=dtype)
    return jnp.sin(jnp.pi * s)[:, None]


def bent_line(problem: Problem, config: Config, direction, amplitude) -> jax.Array:
    """The scheduled straight line bent by ``amplitude * sin(pi s)`` along ``direction``.

    ``direction`` is a ``(3,)`` vector (a unit one makes ``amplitude`` the bump in metres);
    returns ``(nstep, 3)`` positions, metres, with the leg's end points unchanged.
    """
    dtype = problem.leg.start.dtype
    direction = jnp.asarray(direction, dtype)
    return straight_line(problem, config) + amplitude * bump(config, dtype) * direction[None]


def seed(problem: Problem, config: Config, kind: str, *, detour=1.0, slow=1.5,
         perturbation=1e-2):
    """One seed's decision vector, ``(3 (nstep - 2) + 1,)``.

    Args:
      kind: one of :data:`SEEDS_3D`.
      detour: bump of the ``left``, ``right`` and ``over`` seeds, metres.
      slow: duration factor of the ``slow`` seed.
      perturbation: sideways bump of the ``line`` and ``slow`` seeds, metres.
    """
    leg = problem.leg
    _, side, up = leg_frame(leg.start, leg.end)
    tf = leg.tf_sched
    if kind in ("line", "slow"):
        factor = 1.0 if kind == "line" else slow
        return pack(bent_line(problem, config, side, perturbation), factor * tf)
    if kind in ("left", "right"):
        sign = 1.0 if kind == "left" else -1.0
        pos = bent_line(problem, config, side, sign * detour)
    elif kind == "over":
        pos = bent_line(problem, config, up, detour)
        pos = pos.at[:, 2].set(jnp.clip(pos[:, 2], 0.0, problem.room.h_max))
    else:
        raise InvalidProblemError("seed", kind, f"must be one of {SEEDS_3D}")
    length = jnp.sum(jnp.linalg.norm(jnp.diff(pos, axis=0), axis=-1))
    ratio = length / jnp.maximum(jnp.linalg.norm(leg.end - leg.start), 1e-9)
    return pack(pos, tf * jnp.maximum(ratio, 1.0))


def default_detour(problem: Problem):
    """1.5 x the largest active safety distance (1 m without obstacles), metres, ``(...)``."""
    obs = problem.obstacles
    d = jnp.where(obs.mask, obs.d_safety, 0.0)
    return jnp.where(jnp.any(obs.mask, axis=-1), 1.5 * jnp.max(d, axis=-1), 1.0)


def seed_guesses(problems: Problem, config: Config, seeds=None, *, detour=None, slow=1.5,
                 perturbation=1e-2) -> np.ndarray:
    """``(N, S, nvar)`` seeds for batched ``problems`` (leading axis N) and the named kinds."""
    seeds = check_seeds(seeds, config)
    if not slow > 0:
        raise InvalidProblemError("slow", slow, "must be > 0")

    def one(problem, det):
        return jnp.stack([seed(problem, config, k, detour=det, slow=slow,
                               perturbation=perturbation) for k in seeds])

    problems = jax.tree_util.tree_map(jnp.asarray, problems)
    det = default_detour(problems) if detour is None else jnp.broadcast_to(
        jnp.asarray(detour, problems.leg.start.dtype), problems.leg.tf_sched.shape)
    return np.asarray(jax.jit(jax.vmap(one))(problems, det))
