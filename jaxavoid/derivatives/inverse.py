"""Inverse optimisation: the cost weights under which the planner reproduces demonstrated paths.

Given D demonstrations, each a problem (a leg, its room and obstacles) and the path flown on it
(``(nstep, 3)`` points at the collocation times, e.g. a pilot's log resampled by
:func:`resample_path`), :func:`fit_weights` minimises the mean squared distance between the
planner's points and the demonstrated ones over the logarithm of the deviation weight ``b``
(and optionally a safety margin added to every obstacle's ``d_safety``), with an optax
optimiser and the implicit gradients of :func:`jaxavoid.solve`, all demonstrations solved as
one ``vmap``-ed batch per step.

Only the ratio of the weights shapes a plan: Eq. (5) scaled by any factor has the same
minimiser. The time weight ``a`` therefore stays at the demonstrations' value and ``b`` is
fitted relative to it. A parameter whose gradient is not finite (its solve did not converge)
skips that step, and the skips are counted. With ``shared=False`` every demonstration
gets its own ``b`` (D independent fits in one batch).

Where a path hardly depends on ``b`` (a leg whose detour is forced by the obstacle's timing or
the walls), no fit can recover it: :attr:`WeightFit.path_sensitivity` is the RMS movement of
the points per unit of ``log b`` at the fitted value, and :attr:`WeightFit.identifiable` marks
the demonstrations where a 5 % change of ``b`` moves the points by at least
:data:`IDENTIFIABLE_RMS` (RMS).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
import optax

from ..errors import InvalidProblemError
from ..problem import Config, Problem
from ..solver import SolverOptions, solve

IDENTIFIABLE_RMS = 1e-3
"""Metres: the RMS movement of the points under a 5 % change of ``b`` below which a
demonstration is reported as not identifying ``b``."""


@dataclasses.dataclass(frozen=True)
class WeightFit:
    """Result of :func:`fit_weights`.

    Attributes:
      b: fitted deviation weight, 1/m^2 (the time weight ``a`` is the problems'): ``()``, or
        ``(D,)`` with ``shared=False``.
      margin: fitted safety margin added to every ``d_safety``, metres (0 unless fitted), shaped
        like ``b``.
      loss: ``(steps + 1,)`` mean squared point distance, m^2, before each step and after the
        last.
      skipped: steps (times fitted values, with ``shared=False``) whose gradient was not
        finite and which were skipped.
      positions: ``(D, nstep, 3)`` the plans at the fitted weights, metres.
      path_sensitivity: ``(D,)`` RMS over the points of ``|d position / d log b|``, metres.
      identifiable: ``(D,)`` bool, see the module's docstring.
    """

    b: np.ndarray
    margin: np.ndarray
    loss: np.ndarray
    skipped: int
    positions: np.ndarray
    path_sensitivity: np.ndarray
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


def _loss(params: dict, problems: Problem, paths: jax.Array, config: Config,
          options: SolverOptions) -> tuple[jax.Array, jax.Array]:
    sols = jax.vmap(lambda p: solve(p, config, options))(
        _with(problems, params["log_b"], params["margin"]))
    return jnp.mean(jnp.sum((sols.positions - paths) ** 2, axis=-1)), sols.positions


@functools.cache
def _optimizer(learning_rate: float, fit_margin: bool) -> optax.GradientTransformation:
    """Adam on the fitted parameters, the others held (one object per setting, so the compiled
    update is reused)."""
    labels = {"log_b": "fit", "margin": "fit" if fit_margin else "fixed"}
    return optax.multi_transform(
        {"fit": optax.adam(learning_rate), "fixed": optax.set_to_zero()}, labels)


@functools.partial(jax.jit, static_argnums=(3, 4, 5))
def _update(params: dict, opt_state: optax.OptState, data: tuple, config: Config,
            options: SolverOptions, optimizer: optax.GradientTransformation):
    (loss, positions), grads = jax.value_and_grad(_loss, has_aux=True)(
        params, *data, config, options)
    # A member whose solve did not converge has a NaN gradient: that member (that parameter,
    # with shared=True all of them) skips the step; the others go on.
    finite = jax.tree.map(jnp.isfinite, grads)
    grads = jax.tree.map(lambda g, ok: jnp.where(ok, g, 0.0), grads, finite)
    updates, opt_state = optimizer.update(grads, opt_state, params)
    updates = jax.tree.map(lambda u, ok: jnp.where(ok, u, 0.0), updates, finite)
    return optax.apply_updates(params, updates), opt_state, loss, positions, ~finite["log_b"]


def _path_sensitivity(params: dict, problems: Problem, config: Config,
                      options: SolverOptions) -> jax.Array:
    """``(D,)`` RMS of ``d positions / d log b`` per demonstration, metres."""

    def positions(log_b):
        return jax.vmap(lambda p: solve(p, config, options).positions)(
            _with(problems, log_b, params["margin"]))

    log_b = jnp.broadcast_to(params["log_b"], problems.weights.b.shape)
    _, dpos = jax.jvp(positions, (log_b,), (jnp.ones_like(log_b),))
    return jnp.sqrt(jnp.mean(jnp.sum(dpos ** 2, axis=-1), axis=-1))


def fit_weights(problems: Problem, paths: npt.ArrayLike, config: Config, *,
                b_init: float = 1.0, fit_margin: bool = False, shared: bool = True,
                steps: int = 60, learning_rate: float = 0.1,
                options: SolverOptions | None = None) -> WeightFit:
    """Fits ``b`` (and with ``fit_margin`` a safety margin) so that the plans of ``problems``
    (leaves with a leading axis D, the demonstrations) reproduce ``paths (D, nstep, 3)``: one
    value for all, or one per demonstration with ``shared=False``.

    Adam on ``log b`` (and the margin in metres) for ``steps`` steps of ``learning_rate``.
    """
    paths = jnp.asarray(paths, problems.leg.start.dtype)
    num = problems.leg.start.shape[0]
    if paths.shape != (num, config.nstep, 3):
        raise InvalidProblemError("paths", paths.shape,
                                  f"must be (D, nstep, 3) = ({num}, {config.nstep}, 3)")
    if not b_init > 0:
        raise InvalidProblemError("b_init", b_init, "must be > 0")
    if options is None:
        options = SolverOptions.for_dtype(paths.dtype)
    dtype = paths.dtype
    shape = () if shared else (num,)
    params = {"log_b": jnp.full(shape, np.log(b_init), dtype), "margin": jnp.zeros(shape, dtype)}
    optimizer = _optimizer(float(learning_rate), bool(fit_margin))
    opt_state = optimizer.init(params)
    losses, skipped = [], 0
    for _ in range(steps):
        params, opt_state, loss, _, failed = _update(params, opt_state, (problems, paths),
                                                     config, options, optimizer)
        losses.append(float(loss))
        skipped += int(np.count_nonzero(np.asarray(failed)))
    loss, positions = jax.jit(_loss, static_argnums=(3, 4))(params, problems, paths, config,
                                                             options)
    losses.append(float(loss))
    spread = np.asarray(jax.jit(_path_sensitivity, static_argnums=(2, 3))(
        params, problems, config, options))
    return WeightFit(b=np.asarray(jnp.exp(params["log_b"])), margin=np.asarray(params["margin"]),
                     loss=np.asarray(losses), skipped=skipped, positions=np.asarray(positions),
                     path_sensitivity=spread,
                     identifiable=np.log(1.05) * spread >= IDENTIFIABLE_RMS)
