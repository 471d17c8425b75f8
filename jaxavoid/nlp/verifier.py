"""Exact check of a trajectory, independent of the NLP's constraint code and its smoothing.

The UAV is taken to fly straight, at constant speed, from each collocation point to the next
(the reference a flight controller tracks). Checked:

* prisms: every segment against every inflated prism, by the slab method (does the segment
  enter the open box?) and by the minimum signed distance along the segment (negative inside:
  the penetration depth), in closed form (the smallest of its values at a few candidates);
* obstacles: the closest approach between each UAV segment and each obstacle's polynomial motion
  over the same time step, minus the safety distance at that time (dense sampling, then a
  golden-section refinement around the best sample);
* other UAVs (``problem.paths``): the exact closest approach between each UAV segment and
  each other UAV's plan over the same time step, split at that plan's node times (on each
  piece both move at constant velocity, so the distance's minimum is in closed form), minus
  the required separation;
* the discrete speed and acceleration limits of Eqs. (6)-(7), the height band and the end points.

Everything is ``jax.numpy`` with fixed shapes, so ``verify`` runs under ``jit`` and ``vmap``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy.typing as npt

from ..problem import Problem
from .numerics import golden_min


class VerifyReport(NamedTuple):
    """Worst violation of each kind (zero when satisfied) and the minimum clearances.

    Attributes:
      passed: ``()`` bool, every check within tolerance.
      prism_penetration: deepest point of the path inside an inflated prism, metres.
      segment_hits: number of (segment, prism) pairs whose segment enters an inflated prism.
      obstacle_intrusion: largest ``d(t) - distance(t)`` over continuous time, metres.
      speed_excess: largest ``|dP| / dt - v_max``, m/s.
      accel_excess: largest ``|d2P| / dt^2 - a_max`` (ghost nodes included where set), m/s^2.
      height_excess: largest excursion out of ``[0, h_max]``, metres.
      endpoint_error: distance of the first and last points from the leg's end points, metres.
      min_prism_clearance: smallest signed distance from the path to an inflated prism, metres
        (``inf`` in an empty room).
      min_obstacle_clearance: smallest ``distance(t) - d(t)`` over continuous time, metres
        (``inf`` without obstacles).
      finite: ``()`` bool, the trajectory and tf are finite.
      uav_intrusion: largest ``separation - distance(t)`` to another UAV's plan, metres.
      min_uav_clearance: smallest ``distance(t) - separation`` to another UAV's plan over
        continuous time, metres (``inf`` without other UAVs).
    """

    passed: jnp.ndarray
    prism_penetration: jnp.ndarray
    segment_hits: jnp.ndarray
    obstacle_intrusion: jnp.ndarray
    speed_excess: jnp.ndarray
    accel_excess: jnp.ndarray
    height_excess: jnp.ndarray
    endpoint_error: jnp.ndarray
    min_prism_clearance: jnp.ndarray
    min_obstacle_clearance: jnp.ndarray
    finite: jnp.ndarray
    uav_intrusion: jnp.ndarray
    min_uav_clearance: jnp.ndarray


def point_box_signed_distance(points: jnp.ndarray, center: jnp.ndarray,
                              half: jnp.ndarray) -> jnp.ndarray:
    """Signed Euclidean distance of ``(..., 3)`` points to a box (``center``, ``half`` sizes,
    broadcastable to ``(..., 3)``), ``(...)`` metres; negative inside (depth).

    The three axes are combined by name, not by reductions over a size-3 axis (which XLA:CPU
    runs as library calls that do not fuse with the rest)."""
    points, center, half = jnp.broadcast_arrays(points, center, half)
    return _signed_distance([points[..., a] - center[..., a] for a in range(3)],
                            [half[..., a] for a in range(3)])


def _signed_distance(offset: list, half: list) -> jnp.ndarray:
    """Signed distance to a box from the per-axis offsets of the point from its centre and its
    half sizes (lists of three broadcastable arrays), metres."""
    q = [jnp.abs(o) - h for o, h in zip(offset, half, strict=True)]
    out = [jnp.maximum(qa, 0.0) for qa in q]
    outside = jnp.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
    inside = jnp.minimum(jnp.maximum(jnp.maximum(q[0], q[1]), q[2]), 0.0)
    return outside + inside


def segment_enters_box(p0: jnp.ndarray, p1: jnp.ndarray, center: jnp.ndarray,
                       half: jnp.ndarray) -> jnp.ndarray:
    """Slab test: does the segment ``p0 -> p1`` meet the open box ``|p - center| < half``?

    All four broadcast to ``(..., 3)`` (metres); returns ``(...)`` bool.
    """
    d = p1 - p0
    lo = center - half - p0
    hi = center + half - p0
    tiny = jnp.finfo(d.dtype).tiny
    parallel = jnp.abs(d) <= tiny
    safe_d = jnp.where(parallel, 1.0, d)
    t_a = lo / safe_d
    t_b = hi / safe_d
    t_near = jnp.where(parallel, -jnp.inf, jnp.minimum(t_a, t_b))
    t_far = jnp.where(parallel, jnp.inf, jnp.maximum(t_a, t_b))
    inside_slab = (lo < 0) & (hi > 0)
    ok_parallel = jnp.all(jnp.where(parallel, inside_slab, True), axis=-1)
    enter = jnp.maximum(jnp.max(t_near, axis=-1), 0.0)
    leave = jnp.minimum(jnp.min(t_far, axis=-1), 1.0)
    return ok_parallel & (enter < leave)


def _ratio(num: jnp.ndarray, den: jnp.ndarray) -> jnp.ndarray:
    """``num / den``, and 0 where ``den`` is 0 (a candidate that does not exist)."""
    ok = den != 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def segment_box_signed_distance(p0: jnp.ndarray, p1: jnp.ndarray, center: jnp.ndarray,
                                half: jnp.ndarray) -> jnp.ndarray:
    """Minimum over the segment of the signed distance to the box, metres, in closed form.

    With ``x(s) = p0 + s (p1 - p0) - center`` for ``s`` in ``[0, 1]``, the signed distance is
    convex in ``s`` and its minimum is at one of a few candidate parameters:

    * outside the box, the squared distance ``sum_a max(|x_a| - h_a, 0)^2`` is piecewise
      quadratic with kinks where a coordinate crosses a face (``x_a = +-h_a``); its derivative
      is monotone and linear between kinks, so its root is found exactly by bracketing it
      between the kinks and interpolating;
    * inside, the depth ``max_a(|x_a| - h_a)`` is the largest of six linear functions of ``s``,
      whose minimum is where two of them meet (15 pairs) or at an end of the segment.

    The signed distance is evaluated at every candidate, so the result is a value the segment
    attains, and the smallest of them is the exact minimum up to rounding.
    Shapes broadcast: ``p0, p1 (..., 3)`` against ``center, half (..., 3)``; the result has the
    broadcast shape without its last axis.
    """
    p0, p1, center, half = jnp.broadcast_arrays(p0, p1, center, half)
    start = [p0[..., a] - center[..., a] for a in range(3)]
    step = [p1[..., a] - p0[..., a] for a in range(3)]
    halves = [half[..., a] for a in range(3)]
    zero = jnp.zeros(p0.shape[:-1], p0.dtype)
    one = jnp.ones_like(zero)

    def slope(s):
        """Half the derivative in ``s`` of the squared distance outside the box."""
        total = zero
        for o, d, h in zip(start, step, halves, strict=True):
            x = o + s * d
            total = total + d * jnp.sign(x) * jnp.maximum(jnp.abs(x) - h, 0.0)
        return total

    kinks = [zero, one]
    for o, d, h in zip(start, step, halves, strict=True):
        kinks += [jnp.clip(_ratio(h - o, d), 0.0, 1.0), jnp.clip(_ratio(-h - o, d), 0.0, 1.0)]
    lo, hi = zero, one
    for kink in kinks:
        rising = slope(kink) > 0
        lo = jnp.where(rising, lo, jnp.maximum(lo, kink))
        hi = jnp.where(rising, jnp.minimum(hi, kink), hi)
    hi = jnp.maximum(hi, lo)
    slope_lo, slope_hi = slope(lo), slope(hi)
    root = jnp.clip(lo + _ratio(-slope_lo * (hi - lo), slope_hi - slope_lo), lo, hi)

    candidates = [zero, one, root]
    for a in range(3):
        candidates.append(jnp.clip(_ratio(-start[a], step[a]), 0.0, 1.0))
        for b in range(a + 1, 3):
            for sign_a in (1.0, -1.0):
                for sign_b in (1.0, -1.0):
                    meet = _ratio(halves[a] - halves[b] - sign_a * start[a] + sign_b * start[b],
                                  sign_a * step[a] - sign_b * step[b])
                    candidates.append(jnp.clip(meet, 0.0, 1.0))
    values = [_signed_distance([o + s * d for o, d in zip(start, step, strict=True)], halves)
              for s in candidates]
    return functools.reduce(jnp.minimum, values)


def _horner(coeffs: list, t: jnp.ndarray) -> jnp.ndarray:
    """``sum_i coeffs[i] t^i`` for a list of broadcastable coefficient arrays."""
    value = coeffs[-1]
    for c in coeffs[-2::-1]:
        value = value * t + c
    return value


def _obstacle_gap(problem: Problem, p0: jnp.ndarray, p1: jnp.ndarray, t0: jnp.ndarray,
                  t1: jnp.ndarray) -> Callable[[jnp.ndarray], jnp.ndarray]:
    """``gap(t)``: ``distance - d(t)`` between the UAV on segment ``p0 -> p1`` (times t0..t1)
    and the obstacles, for query times ``t (S, K, M)`` seconds, ``(S, K, M)`` metres.

    Shapes: p0, p1 ``(S, 3)``, t0, t1 ``(S,)``. The obstacle coordinates and the variance of the
    prediction are polynomials in t, evaluated by Horner's rule on per-axis arrays (elementwise
    work that XLA fuses, since ``gap`` runs inside the golden-section loop).
    """
    obs = problem.obstacles
    ncoef = obs.coeffs.shape[-1]
    span = jnp.where(t1 > t0, t1 - t0, 1.0)[:, None, None]
    start = t0[:, None, None]
    velocity = [((p1 - p0)[:, a] / span[:, 0, 0])[:, None, None] for a in range(3)]
    origin = [p0[:, a][:, None, None] for a in range(3)]
    centre = [[obs.coeffs[:, a, i][None, :, None] for i in range(ncoef)] for a in range(3)]
    summed = jnp.sum(obs.cov, axis=1)  # (K, D, D): the variance sums the three axes
    variance = [sum(summed[:, d, n - d] for d in range(ncoef) if 0 <= n - d < ncoef)[None, :, None]
                for n in range(2 * ncoef - 1)]
    d_safety = obs.d_safety[None, :, None]
    inflation = obs.inflation[None, :, None]

    def gap(t):
        flown = jnp.clip(t - start, 0.0, span)
        rel = [origin[a] + flown * velocity[a] - _horner(centre[a], t) for a in range(3)]
        dist = jnp.sqrt(rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2])
        var = _horner(variance, t)
        # sqrt(var), with a zero derivative (not 0 * inf) where the variance is zero
        positive = var > 0.0
        std = jnp.where(positive, jnp.sqrt(jnp.where(positive, var, 1.0)), 0.0)
        return dist - (d_safety + inflation * std)

    return gap


def obstacle_clearance(problem: Problem, positions: jnp.ndarray, tf: float | jnp.ndarray,
                       samples: int = 16, iterations: int = 40) -> jnp.ndarray:
    """Smallest ``distance(t) - d(t)`` per obstacle over each UAV segment, ``(nstep-1, K)`` m,
    of ``positions (nstep, 3)`` metres flown in ``tf`` seconds (``inf`` for masked obstacles)."""
    nstep = positions.shape[0]
    t = jnp.linspace(0.0, 1.0, nstep, dtype=positions.dtype) * tf
    p0, p1, t0, t1 = positions[:-1], positions[1:], t[:-1], t[1:]
    k = problem.obstacles.coeffs.shape[0]
    frac = jnp.linspace(0.0, 1.0, samples, dtype=positions.dtype)
    grid = t0[:, None] + frac[None] * (t1 - t0)[:, None]
    grid = jnp.broadcast_to(grid[:, None, :], (nstep - 1, k, samples))
    gap_at = _obstacle_gap(problem, p0, p1, t0, t1)
    gaps = gap_at(grid)
    best = jnp.argmin(gaps, axis=-1)
    step = (t1 - t0)[:, None] / (samples - 1)
    centre_t = jnp.take_along_axis(grid, best[..., None], axis=-1)[..., 0]
    lo = jnp.maximum(centre_t - step, t0[:, None])
    hi = jnp.minimum(centre_t + step, t1[:, None])

    refined = golden_min(lambda tq: gap_at(tq[..., None])[..., 0], lo, hi, iterations)
    sampled = jnp.min(gaps, axis=-1)
    return jnp.where(problem.obstacles.mask[None], jnp.minimum(refined, sampled), jnp.inf)


def uav_clearance(problem: Problem, positions: jnp.ndarray,
                  tf: float | jnp.ndarray) -> jnp.ndarray:
    """Smallest ``distance(t) - separation`` per other UAV over each segment, then over the
    hover at the end point after tf, ``(nstep, U)`` metres, of ``positions (nstep, 3)`` flown in
    ``tf`` seconds (``inf`` for masked slots and without ``problem.paths``).

    Each step is cut at the other plan's node times into pieces (and the held parts before its
    first and after its last node); on a piece both UAVs fly straight at constant velocity, so
    the relative position is linear and its smallest norm is found in closed form.
    """
    nstep = positions.shape[0]
    paths = problem.paths
    if paths is None:
        return jnp.full((nstep, 1), jnp.inf, positions.dtype)
    t = jnp.linspace(0.0, 1.0, nstep, dtype=positions.dtype) * tf
    # The hover: a last "segment" from the end point to itself, until every plan has ended.
    t = jnp.concatenate([t, jnp.maximum(jnp.max(paths.times), tf)[None] + 1.0])
    positions = jnp.concatenate([positions, positions[-1:]])
    ta, tb = t[:-1, None, None], t[1:, None, None]  # (S, 1, 1)
    big = jnp.asarray(jnp.finfo(positions.dtype).max, positions.dtype)
    knots = jnp.concatenate([jnp.full_like(paths.times[:, :1], -big), paths.times,
                             jnp.full_like(paths.times[:, :1], big)], axis=1)  # (U, M + 2)
    lo = jnp.maximum(ta, knots[None, :, :-1])  # (S, U, M + 1) pieces
    hi = jnp.minimum(tb, knots[None, :, 1:])
    present = hi >= lo

    def relative(tq):
        span = jnp.where(tb > ta, tb - ta, 1.0)
        own = positions[:-1, None, None] + jnp.clip((tq - ta) / span, 0.0, 1.0)[..., None] * (
            positions[1:] - positions[:-1])[:, None, None]
        interp = jax.vmap(jnp.interp, in_axes=(1, 0, 0), out_axes=1)
        other = jnp.stack([interp(tq, paths.times, paths.nodes[..., a]) for a in range(3)], -1)
        return own - other

    r0 = relative(jnp.where(present, lo, ta))
    dr = relative(jnp.where(present, hi, ta)) - r0
    den = jnp.sum(dr * dr, axis=-1)
    s = jnp.where(den > 0, -jnp.sum(r0 * dr, -1) / jnp.where(den > 0, den, 1.0), 0.0)
    gap = jnp.sqrt(jnp.sum((r0 + jnp.clip(s, 0.0, 1.0)[..., None] * dr) ** 2, axis=-1))
    gap = jnp.min(jnp.where(present, gap, jnp.inf), axis=-1) - paths.separation[None]
    return jnp.where(paths.mask[None], gap, jnp.inf)


def prism_clearance(problem: Problem, positions: jnp.ndarray,
                    tol: float = 0.0) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Minimum signed distance of each segment of ``positions (nstep, 3)`` (metres) to each
    inflated prism, ``(nstep-1, P)`` metres, and whether each segment enters the prism shrunk by
    ``tol`` metres, ``(nstep-1, P)`` bool."""
    room = problem.room
    inflated = room.halves + room.clearance
    p0 = positions[:-1, None, :]
    p1 = positions[1:, None, :]
    sd = segment_box_signed_distance(p0, p1, room.centers[None], inflated[None])
    hits = segment_enters_box(p0, p1, room.centers[None], inflated[None] - tol)
    mask = room.mask[None]
    return jnp.where(mask, sd, jnp.inf), hits & mask


def verify(problem: Problem, positions: npt.ArrayLike, tf: npt.ArrayLike, *, tol: float = 1e-6,
           rel_tol: float = 1e-6) -> VerifyReport:
    """Exact check of a trajectory ``positions (nstep, 3)`` metres flown in ``tf`` seconds.

    Args:
      tol: tolerance on distances, metres (prisms, obstacles, height, end points).
      rel_tol: relative tolerance on the speed and acceleration limits.
    """
    positions = jnp.asarray(positions)
    tf = jnp.asarray(tf, positions.dtype)
    nstep = positions.shape[0]
    finite = jnp.all(jnp.isfinite(positions)) & jnp.isfinite(tf) & (tf > 0)
    safe_tf = jnp.where(finite, tf, 1.0)
    safe_pos = jnp.where(finite, positions, 0.0)
    leg, lim, room = problem.leg, problem.limits, problem.room
    dt = safe_tf / (nstep - 1)

    sd, hits = prism_clearance(problem, safe_pos, tol)
    min_prism = jnp.min(sd)
    penetration = jnp.maximum(-min_prism, 0.0)
    n_hits = jnp.sum(hits)

    gaps = obstacle_clearance(problem, safe_pos, safe_tf)
    min_obs = jnp.min(gaps)
    intrusion = jnp.maximum(-min_obs, 0.0)

    uav_gaps = uav_clearance(problem, safe_pos, safe_tf)
    min_uav = jnp.min(uav_gaps)
    uav_intrusion = jnp.maximum(-min_uav, 0.0)

    speed = jnp.sqrt(jnp.sum((safe_pos[1:] - safe_pos[:-1]) ** 2, axis=-1)) / dt
    speed_excess = jnp.maximum(jnp.max(speed) - lim.v_max, 0.0)
    inner = safe_pos[2:] - 2 * safe_pos[1:-1] + safe_pos[:-2]
    first = safe_pos[1] - safe_pos[0] - leg.v_start * dt
    last = safe_pos[-2] - safe_pos[-1] + leg.v_end * dt
    acc_inner = jnp.sqrt(jnp.sum(inner**2, axis=-1)) / dt**2
    acc_first = jnp.where(leg.fix_v_start, jnp.linalg.norm(first) / dt**2, 0.0)
    acc_last = jnp.where(leg.fix_v_end, jnp.linalg.norm(last) / dt**2, 0.0)
    acc = jnp.maximum(jnp.max(acc_inner), jnp.maximum(acc_first, acc_last))
    accel_excess = jnp.maximum(acc - lim.a_max, 0.0)

    z = safe_pos[:, 2]
    height_excess = jnp.maximum(jnp.max(jnp.maximum(-z, z - room.h_max)), 0.0)
    endpoint_error = jnp.maximum(
        jnp.linalg.norm(safe_pos[0] - leg.start), jnp.linalg.norm(safe_pos[-1] - leg.end)
    )

    passed = (
        finite
        & (n_hits == 0)
        & (penetration <= tol)
        & (intrusion <= tol)
        & (uav_intrusion <= tol)
        & (speed_excess <= rel_tol * lim.v_max)
        & (accel_excess <= rel_tol * lim.a_max)
        & (height_excess <= tol)
        & (endpoint_error <= tol)
    )
    nan = jnp.asarray(jnp.nan, positions.dtype)

    def guard(v):
        return jnp.where(finite, v, nan)

    return VerifyReport(
        passed=passed,
        prism_penetration=guard(penetration),
        segment_hits=n_hits,
        obstacle_intrusion=guard(intrusion),
        speed_excess=guard(speed_excess),
        accel_excess=guard(accel_excess),
        height_excess=guard(height_excess),
        endpoint_error=guard(endpoint_error),
        min_prism_clearance=guard(min_prism),
        min_obstacle_clearance=guard(min_obs),
        finite=finite,
        uav_intrusion=guard(uav_intrusion),
        min_uav_clearance=guard(min_uav),
    )
