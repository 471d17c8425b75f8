"""The collocation NLP of the paper (section 2.2) as pure JAX functions, signs corrected.

Decision variables ``x`` are the interior collocation points ``(nstep - 2, 3)`` flattened, then
``tf`` (seconds): ``x.shape == (3 * (nstep - 2) + 1,)``. End points are fixed to the leg. In
horizontal-only mode the z entries of ``x`` are ignored and Z follows the scheduled profile.

Constraints are written as ``c(x) >= 0`` ("margin" form). Each keeps the feasible set of the
paper's equation and is scaled so that its unit is natural:

* speed (Eq. 6):        ``1 - |P[i+1] - P[i]|^2 / (v_max dt)^2``              (nstep - 1,)
* acceleration (Eq. 7): ``1 - |P[i+1] - 2 P[i] + P[i-1]|^2 / (a_max dt^2)^2``  (nstep,)
  entries 0 and nstep-1 use the ghost nodes of the boundary velocities and are inactive
  (constant 1) unless ``leg.fix_v_start`` / ``leg.fix_v_end`` are set;
* prisms (Eq. 8, intended sign: outside every inflated prism):
  ``max_axis (|P - centre| - (half + d_cl)) >= 0`` in metres, which holds exactly when the
  paper's ``max_axis |P - centre| / (half + d_cl) >= 1`` does;               (nstep - 2, P or 1)
* height (Eq. 9):       ``Z`` and ``h_max - Z``, metres;                       (nstep - 2, 2)
* obstacles (Eq. 11, intended sign): ``|P[i] - O_k(t_i)| - d_k(t_i)``, metres  (nstep - 2, K)
* duration:             ``tf - tf_min`` with ``tf_min = 1e-3 tf_sched``        (1,)
* other UAVs (``problem.paths``): ``|P[i] - Q_u(t_i)| - separation_u``, metres  (nstep - 2, U)
  and, hovering at the end point after tf, ``tf - (last time Q_u is within the separation
  of the end point)``, seconds                                                 (U,)

Inactive entries (padding, masked prisms or obstacles, horizontal-only height) are the constant
1 so every group keeps a fixed shape.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ..problem import Config, Leg, Obstacles, Paths, Problem, Room
from .numerics import powers as time_powers, safe_norm, smooth_max

INACTIVE = 1.0


class Constraints(NamedTuple):
    """Constraint groups in margin form (feasible when every entry is >= 0)."""

    speed: jnp.ndarray
    accel: jnp.ndarray
    prism: jnp.ndarray
    height: jnp.ndarray
    obstacle: jnp.ndarray
    duration: jnp.ndarray
    uav: jnp.ndarray
    uav_end: jnp.ndarray


def num_variables(nstep: int) -> int:
    """Length of the decision vector: interior points and tf."""
    return 3 * (nstep - 2) + 1


def scheduled_z(leg: Leg, nstep: int) -> jnp.ndarray:
    """Z profile of the scheduled straight leg, ``(nstep,)`` metres."""
    s = jnp.linspace(0.0, 1.0, nstep, dtype=leg.start.dtype)
    return leg.start[2] + s * (leg.end[2] - leg.start[2])


def unpack(x: jnp.ndarray, problem: Problem,
           config: Config) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Decision vector ``x (3 (nstep - 2) + 1,)`` to ``(positions (nstep, 3) metres, tf ()
    seconds)``."""
    n = config.nstep
    interior = x[:-1].reshape(n - 2, 3)
    if config.horizontal_only:
        interior = interior.at[:, 2].set(scheduled_z(problem.leg, n)[1:-1])
    leg = problem.leg
    positions = jnp.concatenate([leg.start[None], interior, leg.end[None]], axis=0)
    return positions, x[-1]


def pack(positions: jnp.ndarray, tf: float | jnp.ndarray) -> jnp.ndarray:
    """``(nstep, 3)`` positions (metres) and tf (seconds) to the decision vector
    ``(3 (nstep - 2) + 1,)`` (end points dropped)."""
    return jnp.concatenate([positions[1:-1].reshape(-1), jnp.reshape(tf, (1,))])


def times(tf: float | jnp.ndarray, nstep: int) -> jnp.ndarray:
    """Collocation times ``i * tf / (nstep - 1)``, ``(nstep,)`` seconds (Eq. 4)."""
    return jnp.linspace(0.0, 1.0, nstep, dtype=jnp.result_type(tf)) * tf


def horizontal_deviation(positions: jnp.ndarray, leg: Leg) -> jnp.ndarray:
    """Horizontal distance of each point of ``positions (nstep, 3)`` from the leg's line,
    ``(nstep,)`` metres.

    This is the square root of the summand of Eq. (5). For a leg with no horizontal extent
    (vertical leg, horizontal length below 1e-9 m) the paper's formula divides by zero; we then
    use the horizontal distance to the vertical line through the start, which is the 3D distance
    to the leg's line.
    """
    d = leg.start[:2] - leg.end[:2]
    length2 = jnp.sum(d * d)
    vertical = length2 < 1e-18
    safe_len = jnp.sqrt(jnp.where(vertical, 1.0, length2))
    rel = positions[:, :2] - leg.end[:2]
    cross = (d[0] * rel[:, 1] - d[1] * rel[:, 0]) / safe_len
    radial = safe_norm(positions[:, :2] - leg.start[:2])
    return jnp.where(vertical, radial, jnp.abs(cross))


def cost(positions: jnp.ndarray, tf: float | jnp.ndarray, problem: Problem) -> jnp.ndarray:
    """Eq. (5): ``a (tf - tf_sched)^2 + (b / nstep) * sum_i deviation_i^2``, ``()``, of
    ``positions (nstep, 3)`` metres flown in ``tf`` seconds."""
    nstep = positions.shape[0]
    dev = horizontal_deviation(positions, problem.leg)
    w = problem.weights
    return w.a * (tf - problem.leg.tf_sched) ** 2 + (w.b / nstep) * jnp.sum(dev * dev)


def speed_margin(positions: jnp.ndarray, tf: float | jnp.ndarray,
                 v_max: float | jnp.ndarray) -> jnp.ndarray:
    """Eq. (6) by forward differences: ``1 - |dP|^2 / (v_max dt)^2``, ``(nstep - 1,)``
    (dimensionless), for ``positions (nstep, 3)`` metres, tf seconds, v_max m/s."""
    dt = tf / (positions.shape[0] - 1)
    d = positions[1:] - positions[:-1]
    return 1.0 - jnp.sum(d * d, axis=-1) / (v_max * dt) ** 2


def second_differences(positions: jnp.ndarray, tf: float | jnp.ndarray, leg: Leg) -> jnp.ndarray:
    """Central second differences of ``positions (nstep, 3)`` at every node, ``(nstep, 3)``
    metres.

    Entries 0 and nstep-1 use ghost nodes ``start - v_start dt`` and ``end + v_end dt``.
    """
    dt = tf / (positions.shape[0] - 1)
    inner = positions[2:] - 2.0 * positions[1:-1] + positions[:-2]
    first = positions[1] - positions[0] - leg.v_start * dt
    last = positions[-2] - positions[-1] + leg.v_end * dt
    return jnp.concatenate([first[None], inner, last[None]], axis=0)


def accel_margin(positions: jnp.ndarray, tf: float | jnp.ndarray, leg: Leg,
                 a_max: float | jnp.ndarray) -> jnp.ndarray:
    """Eq. (7) by central differences: ``1 - |d2P|^2 / (a_max dt^2)^2``, ``(nstep,)``
    (dimensionless), for ``positions (nstep, 3)`` metres, tf seconds, a_max m/s^2."""
    dt = tf / (positions.shape[0] - 1)
    dd = second_differences(positions, tf, leg)
    margin = 1.0 - jnp.sum(dd * dd, axis=-1) / (a_max * dt * dt) ** 2
    active = jnp.concatenate([leg.fix_v_start[None], jnp.ones(dd.shape[0] - 2, bool),
                              leg.fix_v_end[None]])
    return jnp.where(active, margin, INACTIVE)


def _axis_margins(points: jnp.ndarray, room: Room,
                  horizontal_only: bool) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Per-axis ``|P - centre| - (half + d_cl)``, ``(n, P, 3)`` metres, and a prism mask
    ``(n, P)``."""
    inflated = room.halves + room.clearance
    delta = points[:, None, :] - room.centers[None]
    margins = jnp.abs(delta) - inflated[None]
    mask = jnp.broadcast_to(room.mask[None], margins.shape[:2])
    if horizontal_only:
        # z is fixed: a prism only counts where the fixed height lies within its inflated z range.
        mask = mask & (margins[..., 2] < 0.0)
        margins = margins[..., :2]
    return margins, mask


def prism_ratio(points: jnp.ndarray, room: Room, horizontal_only: bool = False) -> jnp.ndarray:
    """The paper's Eq. (8) quantity ``max_axis |P - c| / (half + d_cl)``, ``(n, P)``; >= 1 outside.

    ``points`` is ``(n, 3)``, metres. Masked prisms give ``inf``.
    """
    inflated = room.halves + room.clearance
    ratio = jnp.abs(points[:, None, :] - room.centers[None]) / inflated[None]
    _, mask = _axis_margins(points, room, horizontal_only)
    if horizontal_only:
        ratio = ratio[..., :2]
    return jnp.where(mask, jnp.max(ratio, axis=-1), jnp.inf)


def prism_margin(points: jnp.ndarray, room: Room, horizontal_only: bool = False,
                 form: str = "all") -> jnp.ndarray:
    """Exact prism constraint ``max_axis (|P - c| - (half + d_cl))`` in metres, for ``points
    (n, 3)`` metres.

    Only the active face carries a gradient (``take_along_axis`` of the argmax).

    Returns ``(n, P)`` for ``form="all"`` and ``(n, 1)`` for ``form="closest"`` (the paper's
    selection of the prism with the smallest Eq. (8) ratio).
    """
    margins, mask = _axis_margins(points, room, horizontal_only)
    active = jnp.argmax(margins, axis=-1)[..., None]
    exact = jnp.take_along_axis(margins, active, axis=-1)[..., 0]
    exact = jnp.where(mask, exact, INACTIVE)
    if form == "all":
        return exact
    ratio = prism_ratio(points, room, horizontal_only)
    closest = jnp.argmin(ratio, axis=-1)[:, None]
    return jnp.take_along_axis(exact, closest, axis=-1)


def smooth_prism_margin(points: jnp.ndarray, room: Room, smoothing: float | jnp.ndarray,
                        horizontal_only: bool = False) -> jnp.ndarray:
    """Smooth lower bound of :func:`prism_margin` (``form="all"``) for ``points (n, 3)``,
    ``(n, P)`` metres.

    ``|d|`` becomes ``sqrt(d^2 + s^2) - s`` and the max over axes
    :func:`~jaxavoid.nlp.numerics.smooth_max` at length ``s``. Both are <= their exact
    counterparts, so a point feasible for
    the smoothed constraint is feasible for the exact one, and both converge to the exact form
    as ``smoothing`` (metres) goes to 0.
    """
    s = jnp.maximum(smoothing, 1e-12)
    inflated = room.halves + room.clearance
    delta = points[:, None, :] - room.centers[None]
    soft_abs = jnp.sqrt(delta * delta + s * s) - s
    margins = soft_abs - inflated[None]
    _, mask = _axis_margins(points, room, horizontal_only)
    if horizontal_only:
        margins = margins[..., :2]
    smooth, _ = smooth_max([margins[..., k] for k in range(margins.shape[-1])], s)
    return jnp.where(mask, smooth, INACTIVE)


def obstacle_positions(obstacles: Obstacles, t: jnp.ndarray) -> jnp.ndarray:
    """Predicted centres ``(len(t), K, 3)`` metres at times ``t`` (seconds), Eq. (10)."""
    powers = time_powers(t, obstacles.coeffs.shape[-1])
    return jnp.einsum("kad,nd->nka", obstacles.coeffs, powers)


def obstacle_safety(obstacles: Obstacles, t: jnp.ndarray) -> jnp.ndarray:
    """Safety distance ``d_k(t) = d_safety + inflation * sigma_k(t)`` at times ``t (n,)``
    (seconds), ``(len(t), K)`` metres."""
    powers = time_powers(t, obstacles.coeffs.shape[-1])
    var = jnp.einsum("nd,kade,ne->nk", powers, obstacles.cov, powers)
    sigma = jnp.sqrt(jnp.maximum(var, 0.0) + 1e-18) - 1e-9
    return obstacles.d_safety[None] + obstacles.inflation[None] * sigma


def obstacle_margin(points: jnp.ndarray, t: jnp.ndarray, obstacles: Obstacles) -> jnp.ndarray:
    """Eq. (11), intended sign: ``|P - O(t)| - d(t)`` per point and obstacle, ``(n, K)`` metres.

    ``points`` is ``(n, 3)`` metres, ``t`` their ``(n,)`` times in seconds.
    """
    centres = obstacle_positions(obstacles, t)
    dist = safe_norm(points[:, None, :] - centres)
    margin = dist - obstacle_safety(obstacles, t)
    return jnp.where(obstacles.mask[None], margin, INACTIVE)


def path_positions(paths: Paths, t: jnp.ndarray) -> jnp.ndarray:
    """Positions ``(len(t), U, 3)`` metres of the other UAVs at times ``t`` (seconds): straight
    between nodes, held at the first and last node outside them."""
    span = paths.times[:, 1:] - paths.times[:, :-1]  # (U, M-1)
    frac = jnp.clip((t[:, None, None] - paths.times[None, :, :-1])
                    / jnp.where(span > 0, span, 1.0)[None], 0.0, 1.0)
    step = paths.nodes[:, 1:] - paths.nodes[:, :-1]  # (U, M-1, 3)
    return paths.nodes[None, :, 0] + jnp.einsum("nuj,uja->nua", frac, step)


def path_margin(points: jnp.ndarray, t: jnp.ndarray, paths: Paths) -> jnp.ndarray:
    """``|P - Q_u(t)| - separation_u`` per point ``(n, 3)`` (metres, at times ``t (n,)``
    seconds) and other UAV, ``(n, U)`` metres."""
    dist = safe_norm(points[:, None, :] - path_positions(paths, t))
    return jnp.where(paths.mask[None], dist - paths.separation[None], INACTIVE)


NEVER = -1.0e6
""":func:`end_clear_time` of a plan that never comes within its separation of the point, s."""


def end_clear_time(end: jnp.ndarray, paths: Paths) -> jnp.ndarray:
    """The last time each other UAV is within its separation of ``end`` (``(3,)`` metres),
    ``(U,)`` seconds (:data:`NEVER` if it never is; its plan must not end there).

    On each piece of a plan the squared distance to the point is a quadratic in time; where
    the distance grows through the separation inside the piece, that time is an exit, and the
    last exit over all pieces is the answer. It depends on the data only.
    """
    a = paths.nodes[:, :-1] - end  # (U, M-1, 3) piece starts relative to the point
    d = paths.nodes[:, 1:] - paths.nodes[:, :-1]
    dd = jnp.sum(d * d, -1)
    ad = jnp.sum(a * d, -1)
    disc = ad * ad - dd * (jnp.sum(a * a, -1) - paths.separation[:, None] ** 2)
    moving = dd > 1e-18
    root = (-ad + jnp.sqrt(jnp.maximum(disc, 0.0))) / jnp.where(moving, dd, 1.0)
    exits = moving & (disc >= 0.0) & (root >= 0.0) & (root <= 1.0)
    span = paths.times[:, 1:] - paths.times[:, :-1]
    when = jnp.where(exits, paths.times[:, :-1] + root * span, NEVER)
    return jnp.max(when, axis=-1)


def end_hover_margin(end: jnp.ndarray, tf: float | jnp.ndarray, paths: Paths) -> jnp.ndarray:
    """``tf - end_clear_time(end)``, ``(U,)`` seconds: after its plan the UAV hovers at ``end``
    from ``tf`` on, so it must arrive after every other UAV has left the separation around
    that point (visits before tf are the segment rows' business). Linear in tf; inactive for
    a UAV that never comes that close."""
    clear = end_clear_time(end, paths)
    on = paths.mask & (clear > NEVER)
    return jnp.where(on, jnp.asarray(tf, end.dtype) - clear, INACTIVE)


def height_margin(points: jnp.ndarray, room: Room, horizontal_only: bool = False) -> jnp.ndarray:
    """Eq. (9): ``(Z, h_max - Z)`` per point of ``points (n, 3)``, ``(n, 2)`` metres; inactive
    in horizontal mode."""
    z = points[:, 2]
    out = jnp.stack([z, room.h_max - z], axis=-1)
    if horizontal_only:
        return jnp.full_like(out, INACTIVE)
    return out


def duration_margin(tf: float | jnp.ndarray, leg: Leg) -> jnp.ndarray:
    """``tf - 1e-3 tf_sched`` (seconds), ``(1,)``: keeps the time step positive."""
    return jnp.reshape(tf - 1e-3 * leg.tf_sched, (1,))


def node_margins(point: jnp.ndarray, t: float | jnp.ndarray, problem: Problem, config: Config,
                 smoothing: float | jnp.ndarray | None = None) -> jnp.ndarray:
    """Node-local constraints of one interior point: prisms, height, obstacles (concatenated).

    Args:
      point: ``(3,)`` position, metres. t: ``()`` its time, seconds.
      smoothing: ``None`` for the exact prism constraint, else the smoothing length (metres).

    Returns:
      ``(P + 2 + K,)`` metres (one prism entry instead of P for ``prism_form="closest"``).
    """
    p = point[None]
    if smoothing is None:
        prism = prism_margin(p, problem.room, config.horizontal_only, config.prism_form)
    else:
        prism = smooth_prism_margin(p, problem.room, smoothing, config.horizontal_only)
    height = height_margin(p, problem.room, config.horizontal_only)
    obstacle = obstacle_margin(p, jnp.reshape(t, (1,)), problem.obstacles)
    return jnp.concatenate([prism[0], height[0], obstacle[0]])


def constraints(x: jnp.ndarray, problem: Problem, config: Config,
                smoothing: float | jnp.ndarray | None = None) -> Constraints:
    """Every constraint group at decision vector ``x (3 (nstep - 2) + 1,)`` (margin form,
    feasible when >= 0); ``smoothing`` as in :func:`node_margins`."""
    positions, tf = unpack(x, problem, config)
    t = times(tf, config.nstep)
    inner = positions[1:-1]
    if smoothing is None:
        prism = prism_margin(inner, problem.room, config.horizontal_only, config.prism_form)
    else:
        prism = smooth_prism_margin(inner, problem.room, smoothing, config.horizontal_only)
    return Constraints(
        speed=speed_margin(positions, tf, problem.limits.v_max),
        accel=accel_margin(positions, tf, problem.leg, problem.limits.a_max),
        prism=prism,
        height=height_margin(inner, problem.room, config.horizontal_only),
        obstacle=obstacle_margin(inner, t[1:-1], problem.obstacles),
        duration=duration_margin(tf, problem.leg),
        uav=(jnp.full((config.nstep - 2, 1), INACTIVE, positions.dtype) if problem.paths is None
             else path_margin(inner, t[1:-1], problem.paths)),
        uav_end=(jnp.full((1,), INACTIVE, positions.dtype) if problem.paths is None
                 else end_hover_margin(problem.leg.end, tf, problem.paths)),
    )


def smoothness_cost(positions: jnp.ndarray, weight: float) -> jnp.ndarray:
    """The optional smoothness term ``(c / nstep) sum_i |P[i+1] - 2 P[i] + P[i-1]|^2``, ``()``
    m^2 times ``c`` (:attr:`~jaxavoid.problem.Config.smoothness`), of ``positions (nstep, 3)``
    metres."""
    bend = positions[2:] - 2.0 * positions[1:-1] + positions[:-2]
    return (weight / positions.shape[0]) * jnp.sum(bend * bend)


def objective(x: jnp.ndarray, problem: Problem, config: Config) -> jnp.ndarray:
    """Eq. (5), plus :func:`smoothness_cost` where ``config.smoothness > 0``, at decision vector
    ``x (3 (nstep - 2) + 1,)``, ``()``."""
    positions, tf = unpack(x, problem, config)
    value = cost(positions, tf, problem)
    if config.smoothness > 0.0:
        value = value + smoothness_cost(positions, config.smoothness)
    return value


def initial_guess(problem: Problem, config: Config,
                  tf: float | jnp.ndarray | None = None) -> jnp.ndarray:
    """The paper's initial guess: the scheduled straight line flown in ``tf_sched`` (or ``tf``
    seconds), as a decision vector ``(3 (nstep - 2) + 1,)``."""
    n = config.nstep
    s = jnp.linspace(0.0, 1.0, n, dtype=problem.leg.start.dtype)[:, None]
    leg = problem.leg
    positions = leg.start[None] + s * (leg.end - leg.start)[None]
    return pack(positions, leg.tf_sched if tf is None else tf)


# --- Constraints between the points (Config.between_nodes) -------------------------------------


def _sat_axes(d: jnp.ndarray) -> jnp.ndarray:
    """Candidate separating axes of a segment with direction ``d (3,)`` and an axis-aligned box:
    the box normals and ``d x e_k``; ``(6, 3)``."""
    z = jnp.zeros((), d.dtype)
    cross = jnp.stack(
        [
            jnp.stack([z, d[2], -d[1]]),
            jnp.stack([-d[2], z, d[0]]),
            jnp.stack([d[1], -d[0], z]),
        ]
    )
    return jnp.concatenate([jnp.eye(3, dtype=d.dtype), cross])


def segment_prism_margin(pa: jnp.ndarray, pb: jnp.ndarray, room: Room,
                         horizontal_only: bool = False,
                         smoothing: float | jnp.ndarray | None = None) -> jnp.ndarray:
    """Separation of the segment ``pa -> pb`` (``(3,)`` each, metres) from each inflated prism,
    ``(P,)`` metres.

    Separating-axis test: along each candidate axis (box normals and the segment direction
    crossed with them) the gap between the projections of segment and box; the segment misses
    the open box exactly when the largest gap is >= 0. Axes degenerate for this segment (the
    cross product vanishes) are skipped. With ``smoothing`` (metres) the max over axes and the
    absolute values are replaced by conservative smooth lower bounds, as in
    :func:`smooth_prism_margin`.

    In horizontal-only mode the heights are fixed data, so the same exact 3D test applies (a
    prism entirely below or above the segment is separated along z); the solver gives z no
    freedom, so the optimizer cannot trade height for clearance. ``horizontal_only`` is kept
    for a uniform signature.
    """
    del horizontal_only
    d = pb - pa
    mid = 0.5 * (pa + pb)
    axes = _sat_axes(d)
    norm2 = jnp.sum(axes * axes, axis=-1)
    usable = norm2 > 1e-12 * (1.0 + jnp.sum(d * d))
    norm = jnp.sqrt(jnp.where(usable, norm2, 1.0))
    unit = axes / norm[:, None]
    inflated = room.halves + room.clearance
    rel = mid[None] - room.centers
    proj = rel @ unit.T
    if smoothing is None:
        absf = jnp.abs
    else:
        s = jnp.maximum(smoothing, 1e-12)

        def absf(v):
            return jnp.sqrt(v * v + s * s) - s

    box_radius = inflated @ jnp.abs(unit).T
    seg_radius = 0.5 * jnp.abs(unit @ d)
    gaps = absf(proj) - box_radius - seg_radius[None]
    gaps = jnp.where(usable[None], gaps, -1e6)
    if smoothing is None:
        active = jnp.argmax(gaps, axis=-1)[:, None]
        margin = jnp.take_along_axis(gaps, active, axis=-1)[:, 0]
    else:
        margin, _ = smooth_max([gaps[..., k] for k in range(gaps.shape[-1])], s)
    return jnp.where(room.mask, margin, INACTIVE)


def segment_obstacle_margin(pa: jnp.ndarray, pb: jnp.ndarray, ta: float | jnp.ndarray,
                            tb: float | jnp.ndarray, obstacles: Obstacles) -> jnp.ndarray:
    """Closest approach of the segment ``pa -> pb`` (``(3,)`` each, metres; times ta..tb,
    seconds) to each obstacle, ``(K,)`` m.

    The obstacle's motion over the step is replaced by its chord; the chord's deviation from the
    polynomial path (at most ``|o''| dt^2 / 8``) is added to the safety distance, as is the
    larger of the safety distances at the two ends.
    """
    ta = jnp.asarray(ta, pa.dtype)
    tb = jnp.asarray(tb, pa.dtype)
    t = jnp.stack([ta, tb])
    centres = obstacle_positions(obstacles, t)
    r0 = pa[None] - centres[0]
    r1 = pb[None] - centres[1]
    dr = r1 - r0
    denom = jnp.sum(dr * dr, axis=-1)
    frac = jnp.clip(-jnp.sum(r0 * dr, axis=-1) / jnp.where(denom > 1e-18, denom, 1.0), 0.0, 1.0)
    frac = jnp.where(denom > 1e-18, frac, 0.0)
    closest = r0 + frac[:, None] * dr
    dist = safe_norm(closest)
    safety = jnp.max(obstacle_safety(obstacles, t), axis=0)
    ncoef = obstacles.coeffs.shape[-1]
    tm = 0.5 * (ta + tb)
    i = jnp.arange(ncoef, dtype=pa.dtype)
    shifted = jnp.pad(time_powers(tm[None], ncoef)[0, : max(ncoef - 2, 0)], (2, 0))[:ncoef]
    second = i * (i - 1) * shifted
    accel = jnp.einsum("kad,d->ka", obstacles.coeffs, second)
    bow = safe_norm(accel) * (tb - ta) ** 2 / 8.0
    return jnp.where(obstacles.mask, dist - safety - bow, INACTIVE)


def segment_path_margin(pa: jnp.ndarray, pb: jnp.ndarray, ta: float | jnp.ndarray,
                        tb: float | jnp.ndarray, paths: Paths) -> jnp.ndarray:
    """Conservative closest approach of the segment ``pa -> pb`` (``(3,)`` each, metres; flown
    from ta to tb, seconds) to each other UAV, minus its separation, ``(U,)`` metres.

    The other UAV's motion over the step is replaced by its chord ``Q(ta) -> Q(tb)``; the
    largest distance of its nodes inside the step from the chord (the chord's exact worst
    deviation from a piecewise-linear path) is subtracted, so the margin never exceeds the
    true one.
    """
    ta = jnp.asarray(ta, pa.dtype)
    tb = jnp.asarray(tb, pa.dtype)
    q = path_positions(paths, jnp.stack([ta, tb]))  # (2, U, 3)
    r0, dr = pa[None] - q[0], (pb - pa)[None] - (q[1] - q[0])
    denom = jnp.sum(dr * dr, axis=-1)
    ok = denom > 1e-18
    frac = jnp.where(ok, jnp.clip(-jnp.sum(r0 * dr, -1) / jnp.where(ok, denom, 1.0), 0, 1), 0.0)
    dist = safe_norm(r0 + frac[:, None] * dr)
    h = jnp.where(tb > ta, tb - ta, 1.0)
    s = (paths.times - ta) / h  # (U, M)
    chord = q[0][:, None] + s[..., None] * (q[1] - q[0])[:, None]
    inside = (paths.times > ta) & (paths.times < tb)
    bow = jnp.max(jnp.where(inside, safe_norm(paths.nodes - chord), 0.0), axis=-1)
    return jnp.where(paths.mask, dist - bow - paths.separation, INACTIVE)


def segment_margins(pa: jnp.ndarray, pb: jnp.ndarray, ta: float | jnp.ndarray,
                    tb: float | jnp.ndarray, problem: Problem, config: Config,
                    smoothing: float | jnp.ndarray | None = None) -> jnp.ndarray:
    """Segment-local constraints of segment ``pa -> pb`` (as in :func:`segment_prism_margin`
    and :func:`segment_obstacle_margin`): prisms then obstacles, concatenated, ``(P + K,)``
    metres."""
    prism = segment_prism_margin(pa, pb, problem.room, config.horizontal_only, smoothing)
    obstacle = segment_obstacle_margin(pa, pb, ta, tb, problem.obstacles)
    return jnp.concatenate([prism, obstacle])
