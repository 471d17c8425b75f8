"""Inverse optimisation: the cost weights under which the planner reproduces demonstrated paths.

Given D demonstrations, each a problem (a leg, its room and obstacles) and the path flown on it
(``(nstep, 3)`` points at the collocation times, e.g. a pilot's log resampled by
:func:`resample_path`), :func:`fit_weights` minimises the mean squared distance between the
planner's leg profile and the demonstrated one (:func:`~jaxavoid.derivatives.profile.leg_profile`:
the horizontal offset from the leg's line against progress, which is what Eq. (5) shapes; the
height and the spacing of the points along the leg are left out because the cost does not
decide them), plus the duration mismatch times the scheduled speed where durations are given,
over the logarithm of the deviation weight ``b`` (and optionally a safety margin added to
every obstacle's ``d_safety``), with an optax
optimiser and the implicit gradients of :func:`jaxavoid.solve`, all demonstrations solved as
one ``vmap``-ed batch per step.

Only the ratio of the weights shapes a plan: Eq. (5) scaled by any factor has the same
minimiser. The time weight ``a`` therefore stays at the demonstrations' value and ``b`` is
fitted relative to it. With ``shared=False`` every demonstration gets its own ``b`` (D
independent fits in one batch).

The fit has two stages:

1. **a global start**: the loss of every demonstration at every value of ``b_grid`` (one batch
   of ``len(b_grid) * D`` solves); each fitted ``b`` starts from its best grid value. The loss
   is not convex in ``log b``: a detour can flip sides or change which wall it follows, and a
   local optimiser started at one guess stops in the wrong valley;
2. **Adam** on ``log b`` (and the margin in metres) with a cosine-decayed learning rate, so the
   last steps are small enough to settle within a fraction of a per cent. A parameter whose
   gradient is not finite (its solve did not converge) skips that step, and the skips are
   counted.

Where a path hardly depends on ``b`` (a leg whose detour is forced by the obstacle's timing or
the walls, or one with no detour at all), no fit can recover it. The profile's sensitivity
``S = RMS |d profile / d log b|`` at the fitted value gives the standard error of ``log b``
under independent noise of ``noise`` metres per station, ``se = noise / (S sqrt(nstep))``
(linearised least squares). A demonstration is reported identifiable when the fit reproduces
it (RMS residual at most ``REPRODUCED_NOISES * noise``: a fit stuck in another valley, or a
path no weight gives, is not) and ``Z_IDENTIFIABLE * se <= log(1 + tolerance)``: ``b`` is then
pinned to the tolerance with about 99.7 % confidence.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
import optax

from ..errors import InvalidProblemError
from ..problem import Config, Problem
from ..solver import SolverOptions, Status, solve
from .profile import leg_profile

DEFAULT_B_GRID = tuple(float(v) for v in np.geomspace(0.02, 50.0, 15))
"""Deviation weights (1/m^2, relative to ``a``) tried for the global start."""
Z_IDENTIFIABLE = 3.0
"""Standard errors of ``log b`` that must fit within the tolerance for ``identifiable``."""
REPRODUCED_NOISES = 3.0
"""A demonstration is reproduced when its RMS profile distance is at most this many times the
fit's ``noise``."""


@dataclasses.dataclass(frozen=True)
class WeightFit:
    """Result of :func:`fit_weights`.

    Attributes:
      b: fitted deviation weight, 1/m^2 (the time weight ``a`` is the problems'): ``()``, or
        ``(D,)`` with ``shared=False``.
      margin: fitted safety margin added to every ``d_safety``, metres (0 unless fitted), shaped
        like ``b``.
      b_start: the best value of the grid, where Adam started, shaped like ``b``.
      loss: ``(steps + 1,)`` mean squared point distance, m^2, before each step and after the
        last.
      skipped: steps (times fitted values, with ``shared=False``) whose gradient was not
        finite and which were skipped.
      positions: ``(D, nstep, 3)`` the plans at the fitted weights, metres.
      residual: ``(D,)`` RMS distance between each plan's profile and its demonstration's
        (with the duration term), metres.
      path_sensitivity: ``(D,)`` RMS over the stations of ``|d profile / d log b|``, metres.
      standard_error: ``(D,)`` standard error of ``log b`` from each demonstration under the
        fit's ``noise`` (see the module's docstring); ``inf`` where the path does not move.
      reproduced: ``(D,)`` bool: ``residual <= REPRODUCED_NOISES * noise``.
      identifiable: ``(D,)`` bool: reproduced, and ``b`` pinned to the tolerance.
    """

    b: np.ndarray
    margin: np.ndarray
    b_start: np.ndarray
    loss: np.ndarray
    skipped: int
    positions: np.ndarray
    residual: np.ndarray
    path_sensitivity: np.ndarray
    standard_error: np.ndarray
    reproduced: np.ndarray
    identifiable: np.ndarray


def resample_path(points: npt.ArrayLike, times: npt.ArrayLike, nstep: int) -> np.ndarray:
    """A flown path ``points (M, 3)`` metres at ``times (M,)`` seconds (increasing), linearly
    interpolated at ``nstep`` equally spaced times from the first to the last: ``(nstep, 3)``."""
    points, times = np.asarray(points, float), np.asarray(times, float)
    if points.ndim != 2 or points.shape[1] != 3 or len(times) != len(points) or len(times) < 2:
        raise InvalidProblemError("points", points.shape,
                                  "must be (M, 3) with M >= 2 times in `times`")
    if not np.all(np.diff(times) > 0):
        raise InvalidProblemError("times", times, "must increase")
    grid = np.linspace(times[0], times[-1], nstep)
    return np.stack([np.interp(grid, times, points[:, a]) for a in range(3)], axis=1)


def _with(problems: Problem, log_b: jax.Array, margin: jax.Array) -> Problem:
    """``problems`` (axis D) with ``b = exp(log_b)`` and ``d_safety + margin`` (each ``()`` or
    ``(D,)``)."""
    b = jnp.broadcast_to(jnp.exp(log_b), problems.weights.b.shape)
    d_safety = problems.obstacles.d_safety + jnp.reshape(margin, jnp.shape(margin) + (1,))
    return problems._replace(weights=problems.weights._replace(b=b),
                             obstacles=problems.obstacles._replace(d_safety=d_safety))


class _Demos(NamedTuple):
    """The demonstrations as the fit compares them."""

    problems: Problem  # leaves with a leading axis D
    profiles: jax.Array  # (D, nstep, 2) leg profiles of the demonstrated paths, m
    durations: jax.Array  # (D,) demonstrated durations, s (NaN: not compared)


def _member_distances(log_b: jax.Array, margin: jax.Array, demos: _Demos, config: Config,
                      options: SolverOptions):
    """``(D,)`` mean squared profile distance per demonstration (m^2; with the duration
    mismatch times the scheduled speed as one more station), the statuses, the ``(D, nstep,
    2)`` profiles and the ``(D, nstep, 3)`` plans."""
    problems = _with(demos.problems, log_b, margin)
    sols = jax.vmap(lambda p: solve(p, config, options))(problems)
    profiles = jax.vmap(lambda x, leg: leg_profile(x, leg, config.nstep))(sols.positions,
                                                                           problems.leg)
    squared = jnp.sum((profiles - demos.profiles) ** 2, axis=(-2, -1))
    speed = jnp.linalg.norm(problems.leg.end - problems.leg.start, axis=-1) / problems.leg.tf_sched
    timing = jnp.where(jnp.isnan(demos.durations), 0.0,
                       (speed * (sols.tf - jnp.nan_to_num(demos.durations))) ** 2)
    stations = config.nstep + (~jnp.isnan(demos.durations)).astype(squared.dtype)
    return (squared + timing) / stations, sols.status, profiles, sols.positions


def _loss(params: dict, demos: _Demos, config: Config,
          options: SolverOptions) -> tuple[jax.Array, tuple]:
    distance, _, profiles, positions = _member_distances(params["log_b"], params["margin"],
                                                         demos, config, options)
    return jnp.mean(distance), (distance, profiles, positions)


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _grid_start(log_b_grid: jax.Array, demos: _Demos, config: Config, options: SolverOptions,
                shared: bool) -> jax.Array:
    """The best ``log b`` of the grid: ``()`` for all demonstrations or ``(D,)`` for each.

    A solve that did not converge at a grid value scores that demonstration's worst converged
    distance on the grid (infinity if none converged), so it neither wins nor vetoes a value.
    """
    zero = jnp.zeros((), demos.profiles.dtype)
    distance, status, _, _ = jax.vmap(
        lambda v: _member_distances(v, zero, demos, config, options))(log_b_grid)
    ok = status == Status.CONVERGED
    worst = jnp.max(jnp.where(ok, distance, -jnp.inf), axis=0)
    distance = jnp.where(ok, distance, jnp.where(jnp.isfinite(worst), worst, jnp.inf))
    if shared:
        return log_b_grid[jnp.argmin(jnp.sum(distance, axis=1))]
    return log_b_grid[jnp.argmin(distance, axis=0)]


@functools.cache
def _optimizer(learning_rate: float, steps: int, fit_margin: bool) -> optax.GradientTransformation:
    """Adam with a cosine-decayed rate on the fitted parameters, the others held (one object per
    setting, so the compiled update is reused)."""
    schedule = optax.cosine_decay_schedule(learning_rate, max(steps, 1), alpha=0.01)
    labels = {"log_b": "fit", "margin": "fit" if fit_margin else "fixed"}
    return optax.multi_transform(
        {"fit": optax.adam(schedule), "fixed": optax.set_to_zero()}, labels)


def _forward_gradient(params: dict, demos: _Demos, config: Config, options: SolverOptions,
                      fit_margin: bool):
    """The loss and its gradient by forward mode, with the per-demonstration distances, plans
    and ``d profile / d log b``.

    Demonstration ``i`` depends only on its own parameters (or, shared, on the one value), so
    one tangent of ones per parameter gives the whole gradient: one solve and one or two
    tangent solves per step, in the same program as the sensitivity of the result.
    """
    mean = functools.partial(_loss, demos=demos, config=config, options=options)
    (loss, (distance, _, plans)), linear = jax.linearize(mean, params)

    def direction(name):
        tangent = {key: jnp.zeros_like(v) if key != name else jnp.ones_like(v)
                   for key, v in params.items()}
        d_loss, (d_distance, d_profile, _) = linear(tangent)
        shared = jnp.ndim(params[name]) == 0
        return (d_loss if shared else d_distance / distance.shape[0]), d_profile

    grad_b, d_profile = direction("log_b")
    grads = {"log_b": grad_b,
             "margin": direction("margin")[0] if fit_margin else jnp.zeros_like(grad_b)}
    spread = jnp.sqrt(jnp.mean(jnp.sum(d_profile ** 2, axis=-1), axis=-1))
    return loss, grads, distance, plans, spread


@functools.partial(jax.jit, static_argnums=(3, 4, 5, 6))
def _step(params: dict, opt_state: optax.OptState, demos: _Demos, config: Config,
          options: SolverOptions, optimizer: optax.GradientTransformation, fit_margin: bool):
    """One Adam step, and the loss, distances, plans and profile sensitivity *before* it."""
    loss, grads, distance, plans, spread = _forward_gradient(params, demos, config, options,
                                                             fit_margin)
    # A member whose solve did not converge has a NaN gradient: that member (that parameter,
    # with shared=True all of them) skips the step; the others go on.
    finite = jax.tree.map(jnp.isfinite, grads)
    grads = jax.tree.map(lambda g, ok: jnp.where(ok, g, 0.0), grads, finite)
    updates, opt_state = optimizer.update(grads, opt_state, params)
    updates = jax.tree.map(lambda u, ok: jnp.where(ok, u, 0.0), updates, finite)
    return (optax.apply_updates(params, updates), opt_state,
            (loss, distance, plans, spread, ~finite["log_b"]))


@jax.jit
def _profiles(paths: jax.Array, legs) -> jax.Array:
    return jax.vmap(lambda x, leg: leg_profile(x, leg, x.shape[0]))(paths, legs)


def _check(problems: Problem, paths: jax.Array, durations, config: Config, b_grid,
           noise: float, tolerance: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
    num = problems.leg.start.shape[0]
    if paths.shape != (num, config.nstep, 3):
        raise InvalidProblemError("paths", paths.shape,
                                  f"must be (D, nstep, 3) = ({num}, {config.nstep}, 3)")
    if not bool(np.all(np.isfinite(np.asarray(paths)))):
        raise InvalidProblemError("paths", "non-finite values", "must be finite (metres)")
    durations = np.full(num, np.nan) if durations is None else np.asarray(durations, float)
    if durations.shape != (num,) or not np.all(np.isnan(durations) | (durations > 0)):
        raise InvalidProblemError("durations", durations.tolist(),
                                  f"must be ({num},) seconds > 0 (NaN: not compared)")
    grid = np.atleast_1d(np.asarray(b_grid, float))
    if grid.ndim != 1 or not np.all(np.isfinite(grid) & (grid > 0)):
        raise InvalidProblemError("b_grid", b_grid, "must be finite values > 0")
    for name, value in (("noise", noise), ("tolerance", tolerance)):
        if not (np.isfinite(value) and value > 0):
            raise InvalidProblemError(name, value, "must be finite and > 0")
    if not isinstance(steps, int | np.integer) or steps < 0:
        raise InvalidProblemError("steps", steps, "must be an integer >= 0")
    return np.log(grid), durations


def fit_weights(problems: Problem, paths: npt.ArrayLike, config: Config, *,
                durations: npt.ArrayLike | None = None,
                b_grid: npt.ArrayLike = DEFAULT_B_GRID, fit_margin: bool = False,
                shared: bool = True, steps: int = 60, learning_rate: float = 0.1,
                noise: float = 1e-3, tolerance: float = 0.05,
                options: SolverOptions | None = None) -> WeightFit:
    """Fits ``b`` (and with ``fit_margin`` a safety margin) so that the plans of ``problems``
    (leaves with a leading axis D, the demonstrations) reproduce ``paths (D, nstep, 3)``
    (metres, at the collocation times of each flight): one value for all, or one per
    demonstration with ``shared=False``.

    Args:
      durations: ``(D,)`` the flights' durations, s, compared with the plans' ``tf`` (NaN or
        None: not compared).
      b_grid: deviation weights (1/m^2) tried for the start; a single value starts there.
      steps, learning_rate: Adam steps on ``log b`` (and the margin, metres) and the initial
        rate (cosine-decayed to 1 % of it).
      noise: how far, in metres, a demonstration's profile may be from the planner's at the
        right weight (its measurement noise, or the model error accepted), for the standard
        error and for ``reproduced``.
      tolerance: relative accuracy of ``b`` asked of an identifiable demonstration.
    """
    paths = jnp.asarray(paths, problems.leg.start.dtype)
    log_grid, durations = _check(problems, paths, durations, config, b_grid, noise, tolerance,
                                 steps)
    if options is None:
        options = SolverOptions.for_dtype(paths.dtype)
    dtype = paths.dtype
    demos = _Demos(problems, _profiles(paths, problems.leg), jnp.asarray(durations, dtype))
    shape = () if shared else (problems.leg.start.shape[0],)
    log_b = _grid_start(jnp.asarray(log_grid, dtype), demos, config, options, bool(shared))
    params = {"log_b": jnp.broadcast_to(log_b, shape), "margin": jnp.zeros(shape, dtype)}
    optimizer = _optimizer(float(learning_rate), int(steps), bool(fit_margin))
    opt_state = optimizer.init(params)
    losses, skipped = [], 0
    for step in range(steps + 1):  # the last call only evaluates: its step is dropped
        new_params, opt_state, (loss, distance, positions, spread, failed) = _step(
            params, opt_state, demos, config, options, optimizer, bool(fit_margin))
        losses.append(float(loss))
        if step < steps:
            params = new_params
            skipped += int(np.count_nonzero(np.asarray(failed)))
    spread, residual = np.asarray(spread), np.sqrt(np.asarray(distance))
    with np.errstate(divide="ignore", invalid="ignore"):
        error = np.where(spread > 0, noise / (spread * np.sqrt(config.nstep)), np.inf)
    reproduced = residual <= REPRODUCED_NOISES * noise
    return WeightFit(b=np.asarray(jnp.exp(params["log_b"])), margin=np.asarray(params["margin"]),
                     b_start=np.asarray(jnp.exp(log_b)), loss=np.asarray(losses),
                     skipped=skipped, positions=np.asarray(positions), residual=residual,
                     path_sensitivity=spread, standard_error=error, reproduced=reproduced,
                     identifiable=reproduced & (Z_IDENTIFIABLE * error <= np.log1p(tolerance)))
