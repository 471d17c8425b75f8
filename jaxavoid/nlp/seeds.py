"""Initial guesses (seeds) of the collocation NLP, shared by the solver, multi-start and mission.

Every seed is a decision vector in the layout of :mod:`jaxavoid.nlp.model` (interior points,
then tf). Kinds, with ``s = 0..1`` along the leg:

* ``line``: the scheduled straight line, shifted sideways by ``perturbation * sin(pi s)`` so
  that no node sits exactly on an obstacle's centre (where the distance has no gradient),
  flown with a trapezoidal speed profile (:func:`speed_profile`) that starts and ends at the
  leg's boundary velocities within the speed and acceleration limits, in ``tf_sched`` or the
  shortest time the limits allow if that is longer. This is the default start of
  :func:`jaxavoid.solve`;
* ``left`` / ``right``: the line bent by ``detour * sin(pi s)`` to the left / right of the
  direction of travel (:func:`jaxavoid.nlp.numerics.leg_frame`), flown in ``tf_sched`` times
  the length ratio, so the scheduled speed is kept;
* ``over``: the line bent upwards by the same bump, clipped to the height band (3D only);
* ``slow``: the same line and profile flown in ``slow`` times as long (lets a crossing
  obstacle pass first);
* ``wide_left`` / ``wide_right`` / ``wide_over``: the detour seeds with a bump of
  :data:`WIDE` times ``detour``, for a gap that only a wider swing reaches;
* ``slow_left`` / ``slow_right``: the ``left`` / ``right`` seeds flown in ``slow`` times as
  long, for a moving obstacle that has to pass first on the side the detour takes.

The first five are the default starts (:func:`default_seeds`); the wider and slower detours
are the fall-back starts of multi-start (:func:`fallback_seeds`), tried on the problems that
no default start solves.

Every seed is the straight line bent along one direction (:func:`bent_line`), which the
mission runner also builds its starts from. Everything is jittable and works on one unbatched
problem; :func:`seed_guesses` maps it over a batch.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from ..errors import InvalidProblemError
from ..problem import Config, Leg, Problem
from .model import pack
from .numerics import leg_frame

SEEDS_3D = ("line", "left", "right", "over", "slow")
SEEDS_2D = ("line", "left", "right", "slow")
FALLBACK_3D = ("wide_left", "wide_right", "wide_over", "slow_left", "slow_right")
FALLBACK_2D = ("wide_left", "wide_right", "slow_left", "slow_right")
SEED_KINDS = SEEDS_3D + FALLBACK_3D
"""Every seed kind."""
VERTICAL = ("over", "wide_over")
"""The kinds that leave the horizontal plane (refused in horizontal-only mode)."""
WIDE = 2.0
"""Bump of the ``wide_*`` seeds, in multiples of ``detour``."""


def default_seeds(config: Config) -> tuple[str, ...]:
    """The seed kinds used by default: with ``over`` unless ``config.horizontal_only``."""
    return SEEDS_2D if config.horizontal_only else SEEDS_3D


def fallback_seeds(config: Config) -> tuple[str, ...]:
    """The wider and slower detours, with ``wide_over`` unless ``config.horizontal_only``."""
    return FALLBACK_2D if config.horizontal_only else FALLBACK_3D


def check_seeds(seeds: Sequence[str] | None, config: Config) -> tuple[str, ...]:
    """The seed kinds as a tuple (``None``: :func:`default_seeds`); :class:`InvalidProblemError`
    for unknown or unusable ones."""
    seeds = default_seeds(config) if seeds is None else tuple(seeds)
    bad = [s for s in seeds if s not in SEED_KINDS]
    if bad:
        raise InvalidProblemError("seeds", bad, f"unknown; expected names from {SEED_KINDS}")
    vertical = [s for s in seeds if s in VERTICAL]
    if config.horizontal_only and vertical:
        raise InvalidProblemError("seeds", vertical,
                                  "needs 3D flight (config.horizontal_only is set)")
    return seeds


def straight_line(problem: Problem, config: Config) -> jax.Array:
    """The scheduled straight leg at ``nstep`` evenly spaced points, ``(nstep, 3)`` metres."""
    leg = problem.leg
    s = jnp.linspace(0.0, 1.0, config.nstep, dtype=leg.start.dtype)[:, None]
    return leg.start[None] + s * (leg.end - leg.start)[None]


def _profile_time(length: jax.Array, v0: jax.Array, v1: jax.Array, cruise: jax.Array,
                  a_max: jax.Array) -> jax.Array:
    """Duration of accelerate (v0 -> cruise), cruise, decelerate (cruise -> v1) over length,
    seconds (metres, m/s, m/s^2)."""
    d_acc = (cruise * cruise - v0 * v0) / (2.0 * a_max)
    d_dec = (cruise * cruise - v1 * v1) / (2.0 * a_max)
    return ((cruise - v0) + (cruise - v1)) / a_max + (length - d_acc - d_dec) / cruise


def speed_profile(problem: Problem, config: Config,
                  duration: float | jax.Array) -> tuple[jax.Array, jax.Array]:
    """Fraction of the leg covered at each collocation time, ``(nstep,)`` in [0, 1].

    A trapezoidal profile along the straight leg: from the start speed (the boundary velocity's
    component along the leg where ``fix_v_start`` is set, else the cruise speed) at ``a_max`` to
    a cruise speed at most ``v_max``, then down to the end speed (where ``fix_v_end`` is set).
    The cruise speed is chosen so that the leg takes ``duration`` seconds, or the shortest
    time the limits allow if that is longer; the returned times are those of that duration.

    Returns:
      ``(fractions (nstep,), tf ())``, tf in seconds.
    """
    leg, lim = problem.leg, problem.limits
    dtype = leg.start.dtype
    delta = leg.end - leg.start
    length = jnp.linalg.norm(delta)
    along = delta / jnp.maximum(length, 1e-12)
    a_max, v_max = lim.a_max, lim.v_max
    v0 = jnp.clip(jnp.dot(leg.v_start, along), 0.0, v_max)
    v1 = jnp.clip(jnp.dot(leg.v_end, along), 0.0, v_max)
    # Boundary speeds the leg cannot reach or shed within its length are lowered.
    v0 = jnp.minimum(v0, jnp.sqrt(v1 * v1 + 2.0 * a_max * length))
    v1 = jnp.minimum(v1, jnp.sqrt(v0 * v0 + 2.0 * a_max * length))
    peak = jnp.sqrt(a_max * length + 0.5 * (v0 * v0 + v1 * v1))  # triangular profile's top
    top = jnp.minimum(v_max, peak)

    def cruise_speed():
        lo = jnp.maximum(jnp.maximum(v0, v1), 1e-6 * v_max)

        def body(_, bracket):
            a, b = bracket
            mid = 0.5 * (a + b)
            slow = _profile_time(length, v0, v1, mid, a_max) > duration
            return jnp.where(slow, mid, a), jnp.where(slow, b, mid)

        _, hi = jax.lax.fori_loop(0, 60, body, (lo, top))
        return hi

    start_free = ~leg.fix_v_start
    end_free = ~leg.fix_v_end
    v0 = jnp.where(start_free, top, v0)
    v1 = jnp.where(end_free, top, v1)
    cruise = cruise_speed()
    total = jnp.maximum(_profile_time(length, v0, v1, cruise, a_max), 1e-9)
    t = jnp.linspace(0.0, 1.0, config.nstep, dtype=dtype) * total
    t_acc = (cruise - v0) / a_max
    t_dec = (cruise - v1) / a_max
    d_acc = v0 * t_acc + 0.5 * a_max * t_acc * t_acc
    t_cruise_end = total - t_dec
    dist_acc = v0 * t + 0.5 * a_max * t * t
    dist_cruise = d_acc + cruise * (t - t_acc)
    back = total - t
    dist_dec = length - (v1 * back + 0.5 * a_max * back * back)
    dist = jnp.where(t < t_acc, dist_acc, jnp.where(t <= t_cruise_end, dist_cruise, dist_dec))
    frac = jnp.clip(dist / jnp.maximum(length, 1e-12), 0.0, 1.0)
    return frac.at[0].set(0.0).at[-1].set(1.0), total


def _line_hits(start: jax.Array, end: jax.Array, centers: jax.Array,
               halves: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Parameter interval ``[t_in, t_out]`` of the line ``start + t (end - start)``, t in [0, 1],
    inside each box, and whether it is non-empty: ``(P,)`` each (slab method)."""
    d = end - start
    tiny = 1e-12
    parallel = jnp.abs(d) <= tiny
    safe = jnp.where(parallel, 1.0, d)
    lo = (centers - halves - start) / safe
    hi = (centers + halves - start) / safe
    inside = jnp.abs(start - centers) < halves
    t_near = jnp.where(parallel, jnp.where(inside, -jnp.inf, jnp.inf), jnp.minimum(lo, hi))
    t_far = jnp.where(parallel, jnp.where(inside, jnp.inf, -jnp.inf), jnp.maximum(lo, hi))
    t_in = jnp.maximum(jnp.max(t_near, axis=-1), 0.0)
    t_out = jnp.minimum(jnp.min(t_far, axis=-1), 1.0)
    return t_in, t_out, t_in < t_out


def clear_of_prisms(positions: jax.Array, problem: Problem, config: Config, margin: float = 0.2,
                    ramp: float = 1.0) -> jax.Array:
    """Bends a straight-line guess around the inflated prisms it passes through.

    For every prism the straight leg enters, the points along the entered stretch (plus
    ``ramp`` metres of cosine blend on each side) move sideways, or over it in 3D flight, by the
    smallest offset that clears the prism's cross-section by ``margin`` metres; the height band
    is respected. Prisms the leg does not enter leave the guess unchanged, so an unobstructed
    leg keeps its straight line. The result is a starting point, not a plan: the solver then
    enforces every constraint.

    Args:
      positions: ``(nstep, 3)`` points along the straight leg (any timing), metres.

    Returns:
      ``(nstep, 3)`` points, metres.
    """
    leg, room = problem.leg, problem.room
    start, end = leg.start, leg.end
    length = jnp.maximum(jnp.linalg.norm(end - start), 1e-9)
    along, side, up = leg_frame(start, end)
    lift = jnp.cross(along, side)
    inflated = room.halves + room.clearance
    t_in, t_out, hit = _line_hits(start, end, room.centers, inflated)
    hit = hit & room.mask

    def offset(direction):
        """Offset along ``direction`` (unit, lateral) that clears each box, (P,) metres."""
        reach = jnp.sum(inflated * jnp.abs(direction)[None], -1)
        return jnp.dot(room.centers - start[None], direction) + reach + margin

    options = [offset(side), offset(-side)]
    directions = [side, -side]
    if not config.horizontal_only:
        top = jnp.max(jnp.stack([start[2], end[2]]))
        up_offset = offset(lift)
        fits = top + up_offset * lift[2] <= room.h_max - margin
        options.append(jnp.where(fits, up_offset, jnp.inf))
        directions.append(lift)
    offsets = jnp.stack(options, -1)  # (P, D)
    best = jnp.argmin(offsets, axis=-1)
    amount = jnp.take_along_axis(offsets, best[:, None], -1)[:, 0]
    shift = jnp.stack(directions)[best] * amount[:, None]  # (P, 3)
    s = jnp.linspace(0.0, 1.0, positions.shape[0], dtype=positions.dtype)
    # Weight 1 over the entered stretch, cosine ramps of `ramp` metres on both sides.
    r = ramp / length
    before = jnp.clip((s[:, None] - (t_in[None] - r)) / r, 0.0, 1.0)
    after = jnp.clip(((t_out[None] + r) - s[:, None]) / r, 0.0, 1.0)
    weight = 0.5 - 0.5 * jnp.cos(jnp.pi * jnp.minimum(before, after))
    weight = jnp.where(hit[None], weight, 0.0)  # (nstep, P)
    moved = positions + weight @ jnp.where(jnp.isfinite(shift), shift, 0.0)
    moved = moved.at[0].set(start).at[-1].set(end)
    return moved.at[:, 2].set(jnp.clip(moved[:, 2], 0.0, room.h_max))


def bump(config: Config, dtype: npt.DTypeLike) -> jax.Array:
    """``sin(pi s)`` at the collocation points, ``(nstep, 1)``: zero at both end points."""
    s = jnp.linspace(0.0, 1.0, config.nstep, dtype=dtype)
    return jnp.sin(jnp.pi * s)[:, None]


def bent_line(problem: Problem, config: Config, direction: npt.ArrayLike,
              amplitude: float | jax.Array) -> jax.Array:
    """The scheduled straight line bent by ``amplitude * sin(pi s)`` along ``direction``.

    ``direction`` is a ``(3,)`` vector (a unit one makes ``amplitude`` the bump in metres);
    returns ``(nstep, 3)`` positions, metres, with the leg's end points unchanged.
    """
    dtype = problem.leg.start.dtype
    direction = jnp.asarray(direction, dtype)
    return straight_line(problem, config) + amplitude * bump(config, dtype) * direction[None]


def seed(problem: Problem, config: Config, kind: str, *, detour: float | jax.Array = 1.0,
         slow: float = 1.5, perturbation: float = 1e-2) -> jax.Array:
    """One seed's decision vector, ``(3 (nstep - 2) + 1,)``.

    Args:
      kind: one of :data:`SEED_KINDS`.
      detour: bump of the ``left``, ``right``, ``over`` and ``slow_*`` seeds, metres (the
        ``wide_*`` seeds bend :data:`WIDE` times as far).
      slow: duration factor of the ``slow`` and ``slow_*`` seeds.
      perturbation: sideways bump of the ``line`` and ``slow`` seeds, metres.
    """
    leg = problem.leg
    _, side, up = leg_frame(leg.start, leg.end)
    tf = leg.tf_sched
    if kind in ("line", "slow"):
        factor = 1.0 if kind == "line" else slow
        frac, duration = speed_profile(problem, config, factor * tf)
        timed = leg.start[None] + frac[:, None] * (leg.end - leg.start)[None]
        pos = clear_of_prisms(timed, problem, config)
        pos = pos + perturbation * bump(config, pos.dtype) * side[None]
        return pack(pos, duration * _length_ratio(pos, leg))
    if kind not in SEED_KINDS:
        raise InvalidProblemError("seed", kind, f"must be one of {SEED_KINDS}")
    stretch, _, direction = kind.rpartition("_")
    amplitude = WIDE * detour if stretch == "wide" else detour
    if direction == "over":
        pos = bent_line(problem, config, up, amplitude)
        pos = pos.at[:, 2].set(jnp.clip(pos[:, 2], 0.0, problem.room.h_max))
    else:
        sign = 1.0 if direction == "left" else -1.0
        pos = bent_line(problem, config, side, sign * amplitude)
    duration = slow * tf if stretch == "slow" else tf
    return pack(pos, duration * _length_ratio(pos, leg))


def _length_ratio(pos: jax.Array, leg: Leg) -> jax.Array:
    """Path length of ``pos`` over the leg's straight length, at least 1."""
    length = jnp.sum(jnp.linalg.norm(jnp.diff(pos, axis=0), axis=-1))
    return jnp.maximum(length / jnp.maximum(jnp.linalg.norm(leg.end - leg.start), 1e-9), 1.0)


def default_detour(problem: Problem) -> jax.Array:
    """1.5 x the largest active safety distance (1 m without obstacles), metres, ``(...)``."""
    obs = problem.obstacles
    d = jnp.where(obs.mask, obs.d_safety, 0.0)
    return jnp.where(jnp.any(obs.mask, axis=-1), 1.5 * jnp.max(d, axis=-1), 1.0)


def seed_guesses(problems: Problem, config: Config, seeds: Sequence[str] | None = None, *,
                 detour: npt.ArrayLike | None = None, slow: float = 1.5,
                 perturbation: float = 1e-2) -> np.ndarray:
    """``(N, S, nvar)`` seeds for batched ``problems`` (leading axis N) and the named kinds.

    ``detour`` (metres, default :func:`default_detour`) is a scalar or one per problem; ``slow``
    and ``perturbation`` are as in :func:`seed`.
    """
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
