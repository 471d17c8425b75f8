"""The avoidance problem as pytrees of fixed-shape arrays, and its static configuration.

Notation used across jaxavoid:
  * units are metres and seconds; positions are ``(..., 3)`` arrays ``(x, y, z)`` with z up;
  * time is the first axis of every trajectory: positions are ``(nstep, 3)``;
  * maneuver time ``t`` runs from 0 at the leg start to ``tf`` at its end;
  * P is the padded number of room prisms, K the padded number of moving obstacles and D the
    number of polynomial coefficients per axis (degree D - 1).

Every dynamic field is an array, so any of them can carry a leading batch axis for ``vmap``.
Static choices (number of collocation points, horizontal-only mode, prism constraint form,
dtype) live in :class:`Config`, which is hashable and steers Python control flow only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from .errors import InvalidProblemError, PrecisionError

PRISM_FORMS = ("all", "closest")


@dataclasses.dataclass(frozen=True)
class Config:
    """Static configuration of the collocation NLP.

    Attributes:
      nstep: number of collocation points including both end points (>= 4).
      horizontal_only: keep Z on the scheduled profile (low ceilings); z then enters neither the
        decision variables nor the prism constraint.
      prism_form: ``"all"`` imposes one constraint per point and prism (robust, the default);
        ``"closest"`` is the paper's single constraint per point on the closest prism.
      dtype: floating dtype of the arrays built by the constructors (``"float64"``/``"float32"``).
      between_nodes: impose the prism and obstacle constraints on every straight segment between
        consecutive points (exact segment-box separation, closest approach of the segment to the
        obstacle's chord) instead of at the points only. The paper constrains the points only
        (``False``), which lets plans cut prism corners and pass obstacles closer than
        ``d_safety`` between points; ``True`` (the default) makes every solution pass the exact
        verifier.
      candidate_prisms: how many prisms each segment (each point, without ``between_nodes``)
        is constrained against: the nearest ones to the current iterate, chosen again at every
        iteration inside the compiled program (a broad phase), so the cost of an iteration grows
        with what is near the leg, not with the size of the room. Rooms with at most this many
        prism slots constrain every prism. The exact verifier always checks every prism, and a
        solve only converges once every prism left out is clear of the path (see
        :mod:`jaxavoid.nlp.broadphase`).
      smoothness: weight ``c`` (1/m^2) of an optional smoothness term added to Eq. (5),
        ``(c / nstep) sum_i |P[i+1] - 2 P[i] + P[i-1]|^2`` over the interior points (the end
        points fixed): the path's bending, which bounds how fast its acceleration, and so the
        vehicle's attitude, must change. 0 (the default) is the paper's cost; a value above 0
        compiles its own program. The term is part of the reported objective.
    """

    nstep: int = 50
    horizontal_only: bool = False
    prism_form: str = "all"
    dtype: str = "float64"
    between_nodes: bool = True
    candidate_prisms: int = 6
    smoothness: float = 0.0

    def __post_init__(self):
        if not isinstance(self.nstep, int) or self.nstep < 4:
            raise InvalidProblemError("config.nstep", self.nstep, "must be an integer >= 4")
        if self.prism_form not in PRISM_FORMS:
            raise InvalidProblemError(
                "config.prism_form", self.prism_form, f"must be one of {PRISM_FORMS}"
            )
        if not isinstance(self.candidate_prisms, int) or self.candidate_prisms < 1:
            raise InvalidProblemError("config.candidate_prisms", self.candidate_prisms,
                                      "must be an integer >= 1")
        if self.dtype not in ("float32", "float64"):
            raise InvalidProblemError("config.dtype", self.dtype, "must be float32 or float64")
        c = self.smoothness
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not 0.0 <= c < 1e6:
            raise InvalidProblemError("config.smoothness", c,
                                      "must be a number >= 0 and below 1e6 (1/m^2)")


class Room(NamedTuple):
    """Axis-aligned rectangular prisms of the room model, padded to P boxes.

    Attributes:
      centers: ``(P, 3)`` prism centres, metres.
      halves: ``(P, 3)`` half side lengths (the paper's a, b, c), metres.
      mask: ``(P,)`` bool, True for real prisms, False for padding.
      clearance: ``()`` clearance ``d_cl`` added to every half size, metres.
      h_max: ``()`` ceiling of the allowed height band ``0 <= z <= h_max``, metres.
    """

    centers: jnp.ndarray
    halves: jnp.ndarray
    mask: jnp.ndarray
    clearance: jnp.ndarray
    h_max: jnp.ndarray


class Leg(NamedTuple):
    """One scheduled straight leg between two waypoints.

    Attributes:
      start, end: ``(3,)`` end points, metres (fixed in the NLP).
      tf_sched: ``()`` scheduled duration, seconds.
      v_start, v_end: ``(3,)`` boundary velocities, m/s (used only where the flag is set).
      fix_v_start, fix_v_end: ``()`` bool. When set, a ghost node ``start - v_start * dt`` (or
        ``end + v_end * dt``) enters the central-difference acceleration limit, so the plan leaves
        (arrives) with that velocity within the acceleration bound. Hover is ``v = 0``.
    """

    start: jnp.ndarray
    end: jnp.ndarray
    tf_sched: jnp.ndarray
    v_start: jnp.ndarray
    v_end: jnp.ndarray
    fix_v_start: jnp.ndarray
    fix_v_end: jnp.ndarray


class Limits(NamedTuple):
    """Vehicle limits: ``v_max`` (m/s) and ``a_max`` (m/s^2), scalars."""

    v_max: jnp.ndarray
    a_max: jnp.ndarray


class Weights(NamedTuple):
    """Cost weights of Eq. (5): ``a`` on ``(tf - tf_sched)^2`` (1/s^2), ``b`` on the deviation
    (1/m^2)."""

    a: jnp.ndarray
    b: jnp.ndarray


class Obstacles(NamedTuple):
    """K predicted moving obstacles, padded; unused entries have ``mask`` False.

    The centre of obstacle k at maneuver time t (seconds) is
    ``sum_i coeffs[k, axis, i] * t**i``. Its safety distance at time t is
    ``d_safety[k] + inflation[k] * sigma_k(t)`` where ``sigma_k(t)^2`` is the summed variance of
    the predicted position, ``sum_axis phi(t)^T cov[k, axis] phi(t)`` with
    ``phi(t) = (1, t, t^2, ...)``. With zero ``inflation`` or zero ``cov`` the distance is the
    constant ``d_safety``.

    Attributes:
      coeffs: ``(K, 3, D)`` polynomial coefficients, metres / s^i.
      d_safety: ``(K,)`` safety distance, metres.
      cov: ``(K, 3, D, D)`` covariance of the coefficients per axis.
      inflation: ``(K,)`` multiplier k of the prediction's standard deviation (dimensionless).
      mask: ``(K,)`` bool, True for real obstacles.
    """

    coeffs: jnp.ndarray
    d_safety: jnp.ndarray
    cov: jnp.ndarray
    inflation: jnp.ndarray
    mask: jnp.ndarray


class Paths(NamedTuple):
    """U other UAVs' plans, known exactly: each flies straight at constant velocity between
    its nodes, hovers at its first node before them and at its last node after them.

    Times are this problem's maneuver times (0 at the leg start, seconds). A path with fewer
    nodes than M is padded with hover nodes at later times; unused slots have ``mask`` False.

    Attributes:
      times: ``(U, M)`` non-decreasing node times, seconds.
      nodes: ``(U, M, 3)`` node positions, metres.
      separation: ``(U,)`` required distance to each UAV (both radii plus a margin), metres.
      mask: ``(U,)`` bool, True for real paths.
    """

    times: jnp.ndarray
    nodes: jnp.ndarray
    separation: jnp.ndarray
    mask: jnp.ndarray


class Problem(NamedTuple):
    """All dynamic data of one avoidance NLP; ``paths`` (other UAVs' plans) is ``None`` for a
    single UAV, which adds no constraint rows."""

    room: Room
    leg: Leg
    limits: Limits
    weights: Weights
    obstacles: Obstacles
    paths: Paths | None = None


def _arr(value, dtype, shape=None):
    if np.dtype(dtype) == np.float64 and not jax.config.jax_enable_x64:
        raise PrecisionError("dtype", "float64", "JAX's 64-bit mode is off, so these arrays "
                             "would silently be float32: call jax.config.update("
                             "'jax_enable_x64', True) first, or build with dtype='float32'")
    out = jnp.asarray(np.asarray(value, dtype=dtype))
    if shape is not None:
        out = out.reshape(shape)
    return out


def make_room(centers: npt.ArrayLike, halves: npt.ArrayLike, *, clearance: float = 0.0,
              h_max: float, pad_to: int | None = None, dtype: npt.DTypeLike = "float64") -> Room:
    """Builds a :class:`Room` from ``(n, 3)`` centres and half sizes, padded to ``pad_to`` prisms.

    Padding prisms sit far away with unit size and ``mask`` False; at least one slot is kept so
    that an empty room still has a valid shape.
    """
    centers = np.asarray(centers, dtype=float).reshape(-1, 3)
    halves = np.asarray(halves, dtype=float).reshape(-1, 3)
    if centers.shape != halves.shape:
        raise InvalidProblemError(
            "room.halves", halves.shape, f"shape must match room.centers {centers.shape}"
        )
    n = centers.shape[0]
    size = max(n, 1) if pad_to is None else pad_to
    if size < n:
        raise InvalidProblemError("room.pad_to", pad_to, f"smaller than the {n} prisms given")
    c = np.full((size, 3), 1.0e6)
    h = np.ones((size, 3))
    c[:n] = centers
    h[:n] = halves
    mask = np.arange(size) < n
    return Room(
        centers=_arr(c, dtype),
        halves=_arr(h, dtype),
        mask=jnp.asarray(mask),
        clearance=_arr(clearance, dtype, ()),
        h_max=_arr(h_max, dtype, ()),
    )


def make_leg(start: npt.ArrayLike, end: npt.ArrayLike, tf_sched: float, *,
             v_start: npt.ArrayLike | None = None, v_end: npt.ArrayLike | None = None,
             dtype: npt.DTypeLike = "float64") -> Leg:
    """Builds a :class:`Leg`; a boundary velocity of ``None`` leaves that end free."""
    return Leg(
        start=_arr(start, dtype, (3,)),
        end=_arr(end, dtype, (3,)),
        tf_sched=_arr(tf_sched, dtype, ()),
        v_start=_arr(np.zeros(3) if v_start is None else v_start, dtype, (3,)),
        v_end=_arr(np.zeros(3) if v_end is None else v_end, dtype, (3,)),
        fix_v_start=jnp.asarray(v_start is not None),
        fix_v_end=jnp.asarray(v_end is not None),
    )


def make_obstacles(
    coeffs: Sequence[npt.ArrayLike] = (),
    d_safety: npt.ArrayLike = (),
    *,
    cov: Sequence[npt.ArrayLike | None] | None = None,
    inflation: Sequence[float] | None = None,
    pad_to: int | None = None,
    degree: int = 2,
    dtype: npt.DTypeLike = "float64",
) -> Obstacles:
    """Builds :class:`Obstacles` from a list of ``(3, d)`` coefficient arrays.

    Args:
      coeffs: sequence of ``(3, d_k)`` arrays, lowest order first, maneuver time in seconds.
      d_safety: sequence of safety distances, metres.
      cov: optional sequence of ``(3, d_k, d_k)`` coefficient covariances.
      inflation: optional sequence of multipliers of the prediction's standard deviation.
      pad_to: number of obstacle slots K (default: as many as given, at least 1).
      degree: polynomial degree kept, so D = degree + 1 coefficients per axis.
    """
    coeffs = [np.asarray(c, dtype=float).reshape(3, -1) for c in coeffs]
    d_safety = list(np.asarray(d_safety, dtype=float).reshape(-1))
    n = len(coeffs)
    if len(d_safety) != n:
        raise InvalidProblemError("obstacles.d_safety", d_safety,
                                  f"needs one value per obstacle ({n})")
    ncoef = max([degree + 1] + [c.shape[1] for c in coeffs])
    size = max(n, 1) if pad_to is None else pad_to
    if size < n:
        raise InvalidProblemError("obstacles.pad_to", pad_to,
                                  f"smaller than the {n} obstacles given")
    C = np.zeros((size, 3, ncoef))
    C[:, :, 0] = 1.0e6
    V = np.zeros((size, 3, ncoef, ncoef))
    d = np.ones(size)
    k = np.zeros(size)
    for i, c in enumerate(coeffs):
        C[i] = 0.0
        C[i, :, : c.shape[1]] = c
        d[i] = d_safety[i]
        if cov is not None and cov[i] is not None:
            ci = np.asarray(cov[i], dtype=float)
            V[i, :, : ci.shape[1], : ci.shape[2]] = ci
        if inflation is not None:
            k[i] = inflation[i]
    return Obstacles(
        coeffs=_arr(C, dtype),
        d_safety=_arr(d, dtype),
        cov=_arr(V, dtype),
        inflation=_arr(k, dtype),
        mask=jnp.asarray(np.arange(size) < n),
    )


def make_paths(paths: Sequence[tuple[npt.ArrayLike, npt.ArrayLike]],
               separation: npt.ArrayLike, *, start_time: float = 0.0,
               pad_to: int | None = None, nodes_to: int | None = None,
               dtype: npt.DTypeLike = "float64") -> Paths:
    """Builds :class:`Paths` from ``[(times (m,), nodes (m, 3)), ...]``.

    Args:
      paths: each UAV's node times (seconds, strictly increasing, on the clock of
        ``start_time``) and node positions (metres).
      separation: one required distance per path, or one for all, metres (> 0).
      start_time: the clock time of this problem's leg start; it is subtracted from the times.
      pad_to: number of path slots U (default: as many as given, at least 1).
      nodes_to: nodes per path M (default: the most given, at least 2).
    """
    items = [(np.asarray(t, dtype=float).reshape(-1), np.asarray(q, dtype=float))
             for t, q in paths]
    n = len(items)
    sep = np.broadcast_to(np.asarray(separation, dtype=float).reshape(-1), (n,)) if n else []
    for i, (t, q) in enumerate(items):
        if q.shape != (t.size, 3) or t.size == 0:
            raise InvalidProblemError(f"paths[{i}].nodes", q.shape,
                                      f"must be ({t.size}, 3): one node per time")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise InvalidProblemError(f"paths[{i}]", "non-finite", "times and nodes must be finite")
        if np.any(np.diff(t) <= 0):
            raise InvalidProblemError(f"paths[{i}].times", t.tolist()[:6], "must increase")
        if not (np.isfinite(sep[i]) and sep[i] > 0):
            raise InvalidProblemError(f"paths[{i}].separation", float(sep[i]), "must be > 0 m")
    size = max(n, 1) if pad_to is None else pad_to
    longest = max([2] + [t.size for t, _ in items])
    m = longest if nodes_to is None else nodes_to
    if size < n:
        raise InvalidProblemError("paths.pad_to", pad_to, f"smaller than the {n} paths given")
    if m < longest:
        raise InvalidProblemError("paths.nodes_to", nodes_to, f"smaller than {longest} nodes")
    times = np.tile(np.arange(m, dtype=float), (size, 1))
    nodes = np.zeros((size, m, 3))
    nodes[:, :, :] = 1.0e6
    d = np.ones(size)
    for i, (t, q) in enumerate(items):
        t = t - start_time
        times[i, : t.size] = t
        times[i, t.size:] = t[-1] + np.arange(1, m - t.size + 1)
        nodes[i, : t.size] = q
        nodes[i, t.size:] = q[-1]
        d[i] = sep[i]
    return Paths(times=_arr(times, dtype), nodes=_arr(nodes, dtype), separation=_arr(d, dtype),
                 mask=jnp.asarray(np.arange(size) < n))


def make_problem(room: Room, leg: Leg, *, v_max: float, a_max: float, a: float = 1.0,
                 b: float = 0.0, obstacles: Obstacles | None = None,
                 paths: Paths | None = None, dtype: npt.DTypeLike = "float64") -> Problem:
    """Assembles a :class:`Problem`; ``obstacles=None`` gives one masked-out slot and
    ``paths=None`` no other UAVs."""
    if obstacles is None:
        obstacles = make_obstacles(dtype=dtype)
    return Problem(
        room=room,
        leg=leg,
        limits=Limits(v_max=_arr(v_max, dtype, ()), a_max=_arr(a_max, dtype, ())),
        weights=Weights(a=_arr(a, dtype, ()), b=_arr(b, dtype, ())),
        obstacles=obstacles,
        paths=paths,
    )


def astype(problem: Problem, dtype: npt.DTypeLike) -> Problem:
    """Casts every floating field of ``problem`` to ``dtype`` (masks stay bool)."""
    import jax

    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x

    return jax.tree_util.tree_map(cast, problem)
