"""Checks of a concrete (untraced) problem, raising :class:`InvalidProblemError` early.

The checks run in numpy on the host and accept problems with leading batch axes; the error then
names the first offending batch index.
"""

from __future__ import annotations

import jax
import numpy as np

from .errors import InvalidProblemError
from .problem import Config, Leg, Limits, Obstacles, Paths, Problem, Room, Weights


def _first_bad(mask):
    mask = np.asarray(mask)
    if mask.ndim == 0:
        return () if bool(mask) else None
    idx = np.argwhere(mask)
    return tuple(int(i) for i in idx[0]) if idx.size else None


def _where(index):
    return "" if not index else f"[batch {index}]"


def _fail(field, index, value, reason):
    raise InvalidProblemError(f"{field}{_where(index)}", value, reason)


def check_problem(problem: Problem, config: Config) -> None:
    """Raises :class:`InvalidProblemError` naming the field and value of the first bad input.

    Checks: finite values everywhere; ``v_max > 0``, ``a_max > 0``, ``tf_sched > 0``,
    ``h_max > 0``, ``a >= 0``, ``b >= 0``, non-negative clearance, half sizes and safety distances;
    a leg of non-zero length; end points inside the height band and outside every inflated prism;
    no static obstacle within its safety distance of an end point; and ``nstep`` large enough
    that the straight leg's node spacing resolves the thinnest inflated prism and the smallest
    safety distance.
    """
    if isinstance(problem, jax.core.Tracer) or any(
        isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(problem)
    ):
        return
    _check_finite(problem)
    room, leg, lim, w, obs = (problem.room, problem.leg, problem.limits, problem.weights,
                              problem.obstacles)
    _check_scalars(room, leg, lim, w)
    _check_sizes(room, obs)
    _check_end_points(room, leg)
    _check_static_obstacles(leg, obs)
    _check_resolution(room, leg, obs, config)
    if problem.paths is not None:
        _check_paths(leg, problem.paths)


def _check_finite(problem: Problem) -> None:
    """Every floating leaf is finite."""
    for path, leaf in jax.tree_util.tree_leaves_with_path(problem):
        arr = np.asarray(leaf)
        if np.issubdtype(arr.dtype, np.floating) and not np.all(np.isfinite(arr)):
            name = jax.tree_util.keystr(path, simple=True, separator=".")
            bad = _first_bad(~np.isfinite(arr))
            _fail(name, None, arr[bad], f"must be finite (first non-finite at index {bad})")


def _check_scalars(room: Room, leg: Leg, lim: Limits, w: Weights) -> None:
    """Positive limits, schedule and ceiling; non-negative clearance and weights."""
    scalar_checks = [
        ("limits.v_max", lim.v_max, lambda x: x > 0, "must be > 0 (m/s)"),
        ("limits.a_max", lim.a_max, lambda x: x > 0, "must be > 0 (m/s^2)"),
        ("leg.tf_sched", leg.tf_sched, lambda x: x > 0, "must be > 0 (s)"),
        ("room.h_max", room.h_max, lambda x: x > 0, "must be > 0 (m)"),
        ("room.clearance", room.clearance, lambda x: x >= 0, "must be >= 0 (m)"),
        ("weights.a", w.a, lambda x: x >= 0, "must be >= 0"),
        ("weights.b", w.b, lambda x: x >= 0, "must be >= 0"),
    ]
    for name, val, ok, reason in scalar_checks:
        val = np.asarray(val)
        bad = _first_bad(~ok(val))
        if bad is not None:
            _fail(name, bad, float(val[bad]), reason)


def _check_sizes(room: Room, obs: Obstacles) -> None:
    """Non-negative half sizes of real prisms and safety distances of real obstacles."""
    halves = np.asarray(room.halves)
    bad = (halves < 0) & np.asarray(room.mask)[..., None]
    if bad.any():
        i = _first_bad(bad)
        _fail("room.halves", i[:-1], float(halves[i]), "half sizes must be >= 0 (m)")
    dsafe = np.asarray(obs.d_safety)
    bad = (dsafe < 0) & np.asarray(obs.mask)
    if bad.any():
        i = _first_bad(bad)
        _fail("obstacles.d_safety", i, float(dsafe[i]), "must be >= 0 (m)")


def _check_end_points(room: Room, leg: Leg) -> None:
    """A leg of non-zero length whose end points lie in the height band, outside every
    inflated prism."""
    start, end = np.asarray(leg.start), np.asarray(leg.end)
    length = np.linalg.norm(end - start, axis=-1)
    bad = _first_bad(length < 1e-6)
    if bad is not None:
        _fail("leg.end", bad, end[bad].tolist(), "leg has zero length (end equals start)")

    h_max = np.asarray(room.h_max)
    for name, point in (("leg.start", start), ("leg.end", end)):
        z = point[..., 2]
        bad = _first_bad((z < 0) | (z > h_max))
        if bad is not None:
            _fail(
                name,
                bad,
                point[bad].tolist(),
                f"height outside the band [0, h_max = {float(h_max[bad])}] m",
            )

    centers, halves = np.asarray(room.centers), np.asarray(room.halves)
    pmask = np.asarray(room.mask)
    inflated = _inflated(room)
    for name, point in (("leg.start", start), ("leg.end", end)):
        inside = np.all(np.abs(point[..., None, :] - centers) < inflated, axis=-1) & pmask
        bad = _first_bad(inside)
        if bad is not None:
            b, j = bad[:-1], bad[-1]
            _fail(
                name,
                b,
                point[b].tolist(),
                f"inside prism {j} inflated by the clearance (centre {centers[bad].tolist()}, "
                f"half {halves[bad].tolist()}, clearance {float(np.asarray(room.clearance)[b])})",
            )


def _inflated(room: Room) -> np.ndarray:
    """``(..., P, 3)`` half sizes plus the clearance, metres."""
    return np.asarray(room.halves) + np.asarray(room.clearance)[..., None, None]


def _check_static_obstacles(leg: Leg, obs: Obstacles) -> None:
    """No end point within the safety distance of a static (constant-polynomial) obstacle."""
    dsafe = np.asarray(obs.d_safety)
    coeffs = np.asarray(obs.coeffs)
    static = np.all(np.abs(coeffs[..., 1:]) == 0, axis=(-1, -2)) & np.asarray(obs.mask)
    centre0 = coeffs[..., 0]
    for name, point in (("leg.start", np.asarray(leg.start)), ("leg.end", np.asarray(leg.end))):
        dist = np.linalg.norm(point[..., None, :] - centre0, axis=-1)
        bad = _first_bad(static & (dist < dsafe))
        if bad is not None:
            b, k = bad[:-1], bad[-1]
            _fail(
                name,
                b,
                point[b].tolist(),
                f"within the safety distance {float(dsafe[bad])} m of static obstacle {k} at "
                f"{centre0[bad].tolist()} (distance {float(dist[bad]):.3f} m)",
            )


def _check_paths(leg: Leg, paths: Paths) -> None:
    """Other UAVs' plans: positive separations, non-decreasing times, and neither end point
    within the separation of the UAV that sits there (at the start at time 0, at the end
    after its plan: a fixed end point cannot move away)."""
    mask = np.asarray(paths.mask)
    sep = np.asarray(paths.separation)
    bad = _first_bad(mask & ~(sep > 0))
    if bad is not None:
        _fail("paths.separation", bad[:-1], float(sep[bad]), f"path {bad[-1]}: must be > 0 m")
    times, nodes = np.asarray(paths.times), np.asarray(paths.nodes)
    bad = _first_bad(mask & np.any(np.diff(times, axis=-1) < 0, axis=-1))
    if bad is not None:
        _fail("paths.times", bad[:-1], times[bad].tolist()[:6],
              f"path {bad[-1]}: must not decrease")
    first = np.stack([np.array([np.interp(0.0, t, q[:, a]) for a in range(3)])
                      for t, q in zip(times.reshape(-1, times.shape[-1]),
                                      nodes.reshape(-1, *nodes.shape[-2:]), strict=True)])
    first = first.reshape(nodes.shape[:-2] + (3,))
    for name, point, other in (("leg.start", np.asarray(leg.start), first),
                               ("leg.end", np.asarray(leg.end), nodes[..., -1, :])):
        dist = np.linalg.norm(point[..., None, :] - other, axis=-1)
        bad = _first_bad(mask & (dist < sep))
        if bad is not None:
            b, u = bad[:-1], bad[-1]
            _fail(name, b, point[b].tolist(),
                  f"within the separation {float(sep[bad])} m of UAV path {u} at "
                  f"{other[bad].tolist()} (distance {float(dist[bad]):.3f} m)")


def _check_resolution(room: Room, leg: Leg, obs: Obstacles, config: Config) -> None:
    """The straight leg's node spacing resolves the thinnest inflated prism and the smallest
    safety distance."""
    pmask, omask = np.asarray(room.mask), np.asarray(obs.mask)
    length = np.linalg.norm(np.asarray(leg.end) - np.asarray(leg.start), axis=-1)
    full = np.where(pmask[..., None], 2 * _inflated(room), np.inf).min(axis=(-1, -2))
    resolution = np.minimum(full, np.where(omask, np.asarray(obs.d_safety), np.inf).min(axis=-1))
    spacing = length / (config.nstep - 1)
    bad = _first_bad(spacing > resolution)
    if bad is not None and not resolution[bad] > 0:
        dsafe = np.where(omask, np.asarray(obs.d_safety), np.inf)
        field, value = ("obstacles.d_safety", dsafe[bad].tolist()) if np.min(dsafe[bad]) <= 0 \
            else ("room.halves", np.asarray(room.halves)[bad].tolist())
        _fail(field, bad, value,
              "an obstacle scale of 0 m cannot be resolved by any nstep: every active "
              "obstacle needs d_safety > 0 and every prism a positive inflated thickness")
    if bad is not None:
        need = int(np.ceil(float(length[bad]) / float(resolution[bad]))) + 1
        _fail(
            "config.nstep",
            bad,
            config.nstep,
            f"too small: node spacing {float(spacing[bad]):.3f} m on the straight leg exceeds the "
            f"smallest obstacle scale {float(resolution[bad]):.3f} m; use nstep >= {need}",
        )
