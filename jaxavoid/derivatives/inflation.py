"""The smallest safety inflation ``k`` that keeps the violation probability under a target.

The planner keeps ``d_safety + k * sigma_pred(t)`` from each predicted obstacle
(:class:`~jaxavoid.problem.Obstacles`). A larger ``k`` buys safety with longer detours; the
question a user asks is the smallest ``k`` for which the probability that the true distance
falls below the true safety distance (a *violation*, as :mod:`jaxavoid.batch.monte_carlo`
scores it) stays under a target.

:func:`tune_inflation` answers it with derivatives instead of a grid:

1. ``draws`` Monte Carlo draws (sensor noise, perturbed obstacles: the pipeline of
   :func:`jaxavoid.batch.draw`) are fixed (common random numbers). For each, the true safety
   margin ``m_i(k)`` (true distance minus true safety distance, metres, continuous time) and its
   derivative ``dm_i / dk`` come from one solve and one forward tangent through it (the
   implicit derivatives of :func:`jaxavoid.solve`), all draws in one ``vmap``;
2. the violation indicator ``[m_i < -tol]`` is replaced by a logistic of scale ``s``: the
   surrogate ``P~(k) = mean_i sigmoid((-tol - m_i(k)) / s)`` is the CDF at ``-tol`` of a
   logistic kernel estimate of the margins' distribution, with ``s`` from a rule of thumb on
   the margins at the first evaluation (held fixed, so ``P~`` is one smooth function of
   ``k``). The smoothing biases ``P~`` (upwards where few margins are negative, which makes
   the chosen ``k`` conservative); ``history["p_empirical"]`` is the plain fraction on the same
   draws;
3. ``P~(k) = target`` is solved by Newton steps on ``dP~/dk`` inside a bisection bracket
   ``[0, k_max]`` (a step that leaves the bracket, or a non-negative slope, bisects);
4. the chosen ``k`` is checked by the plain Monte Carlo (:func:`jaxavoid.batch.collision_curve`)
   on ``check_draws`` *fresh* draws (another seed), with a binomial confidence interval.

Draws whose solve did not converge have NaN derivatives (the solve's rule) and are left out of
``P~`` and counted, as the plain Monte Carlo leaves them out of its probabilities.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from ..batch.monte_carlo import collision_curve, draw, monte_carlo_context, true_distance
from ..batch.monte_carlo_settings import MonteCarloSettings
from ..batch.policy import IterationPolicy
from ..errors import InvalidProblemError
from ..problem import Config
from ..solver import SolverOptions, Status, solve
from ..world.scenario import Scenario, load_scenario

if TYPE_CHECKING:
    from matplotlib.figure import Figure

MIN_SCALE = 1e-3
"""Metres: the smallest logistic scale of the surrogate."""


@dataclasses.dataclass(frozen=True)
class InflationTuning:
    """Result of :func:`tune_inflation`.

    Attributes:
      k: the chosen inflation (dimensionless).
      target: the violation probability asked for; sigma: the sensor noise, m.
      reachable: whether ``P~(k_max) <= target`` (else ``k = k_max`` and the target is missed).
      scale: the surrogate's logistic scale, m.
      history: dict of ``(E,)`` arrays, one entry per evaluation: ``k``, ``p_surrogate``,
        ``dp_dk``, ``p_empirical`` (the fraction of violations on the same draws),
        ``n_converged``.
      check: the plain Monte Carlo at ``k`` on fresh draws: ``draws``, ``n_converged``,
        ``n_violation``, ``p_violation``, ``p_violation_lo``, ``p_violation_hi`` (the
        settings' confidence level and interval).
      meets_target: ``check["p_violation"] <= target``.
    """

    k: float
    target: float
    sigma: float
    reachable: bool
    scale: float
    history: dict
    check: dict
    meets_target: bool


@functools.partial(jax.jit, static_argnums=(4, 5))
def _margins(k: jax.Array, sigma: jax.Array, indices: jax.Array, context: Any, config: Config,
             options: SolverOptions):
    """``(N,)`` true safety margins (m), their derivatives in ``k`` and the statuses."""

    def margin(kk, index):
        problem, aux = draw(context, dict(index=index, sigma=sigma, inflation=kk))
        sol = solve(problem, config, options)
        dist = true_distance(sol.positions, sol.tf, aux["truth"])
        return jnp.min(jnp.where(context.mask, dist - aux["d_true"], jnp.inf)), sol.status

    def one(index):
        value, tangent, status = jax.jvp(lambda kk: margin(kk, index), (k,), (jnp.ones_like(k),),
                                         has_aux=True)
        return value, tangent, status

    return jax.vmap(one)(indices)


def _surrogate(margins: np.ndarray, slopes: np.ndarray, ok: np.ndarray, scale: float,
               tol: float) -> tuple[float, float]:
    """``P~`` and ``dP~/dk`` over the converged draws (host, float64)."""
    if not np.any(ok):
        return math.nan, math.nan
    z = (-tol - margins[ok]) / scale
    p = 1.0 / (1.0 + np.exp(-z))
    return float(np.mean(p)), float(np.mean(p * (1.0 - p) * -slopes[ok] / scale))


def _kernel_scale(margins: np.ndarray) -> float:
    """Logistic scale (m) of a kernel whose standard deviation is ``0.9 * spread * n^(-1/3)``
    (Silverman's robust spread, with the ``n^(-1/3)`` rate of distribution-function rather
    than density estimation)."""
    if margins.size < 2:
        return MIN_SCALE
    q75, q25 = np.percentile(margins, [75, 25])
    spread = min(np.std(margins), (q75 - q25) / 1.34) or np.std(margins)
    width = 0.9 * spread * margins.size ** (-1.0 / 3.0)
    return max(float(width) * math.sqrt(3.0) / math.pi, MIN_SCALE)


def _check_inputs(target, sigma, draws, check_draws, k_max, max_evaluations):
    if not (0 < target < 1):
        raise InvalidProblemError("target", target, "must be a probability in (0, 1)")
    if not (np.isfinite(sigma) and sigma >= 0):
        raise InvalidProblemError("sigma", sigma, "must be finite and >= 0 (metres)")
    for name, value in (("draws", draws), ("check_draws", check_draws),
                        ("max_evaluations", max_evaluations)):
        if not isinstance(value, int | np.integer) or value < 1:
            raise InvalidProblemError(name, value, "must be an integer >= 1")
    if not (np.isfinite(k_max) and k_max > 0):
        raise InvalidProblemError("k_max", k_max, "must be finite and > 0")


class _Evaluator:
    """``P~`` and ``dP~/dk`` at one ``k`` over the fixed draws, recorded in order."""

    def __init__(self, context, config, options, sigma, draws, tol, dtype):
        self._args = (jnp.asarray(sigma, dtype), jnp.arange(draws, dtype=jnp.int32), context,
                      config, options)
        self._dtype, self._tol = dtype, tol
        self.scale: float | None = None
        self.history: dict[str, list] = {"k": [], "p_surrogate": [], "dp_dk": [],
                                         "p_empirical": [], "n_converged": []}

    def __call__(self, k: float) -> tuple[float, float]:
        margins, slopes, status = jax.device_get(
            _margins(jnp.asarray(k, self._dtype), *self._args))
        margins, slopes = np.asarray(margins, float), np.asarray(slopes, float)
        ok = (np.asarray(status) == Status.CONVERGED) & np.isfinite(slopes) & np.isfinite(
            margins)
        if self.scale is None:
            self.scale = _kernel_scale(margins[ok])
        p, dp = _surrogate(margins, slopes, ok, self.scale, self._tol)
        empirical = float(np.mean(margins[ok] < -self._tol)) if np.any(ok) else math.nan
        for key, value in zip(self.history, (k, p, dp, empirical, int(np.sum(ok))),
                              strict=True):
            self.history[key].append(value)
        return p, dp


def _root(evaluate: _Evaluator, target: float, k_max: float, k_start: float, rtol: float,
          max_evaluations: int) -> tuple[float, bool]:
    """Smallest evaluated ``k`` with ``P~ <= target (1 + rtol)``, by safeguarded Newton."""
    p0, _ = evaluate(0.0)
    if p0 <= target:
        return 0.0, True
    p_max, _ = evaluate(k_max)
    if not p_max <= target:
        return k_max, False
    lo, hi, k = 0.0, k_max, min(max(k_start, 0.0), k_max)
    for _ in range(max(max_evaluations - 2, 0)):
        if not lo < k < hi:
            k = 0.5 * (lo + hi)
        p, dp = evaluate(k)
        if not p <= target:  # NaN counts as too high
            lo = k
        else:
            hi = k
        if abs(p - target) <= rtol * target or hi - lo < 1e-3:
            break
        k = k - (p - target) / dp if dp < 0 else 0.5 * (lo + hi)
    hist = evaluate.history
    good = [kk for kk, pp in zip(hist["k"], hist["p_surrogate"], strict=True)
            if pp <= target * (1 + rtol)]
    return float(min(good)), True


def tune_inflation(scenario: Scenario | str | Path, target: float = 0.05, *, sigma: float = 0.05,
                   draws: int = 256, check_draws: int = 1000, k_max: float = 6.0,
                   k_start: float = 1.0, rtol: float = 0.02, max_evaluations: int = 12,
                   settings: MonteCarloSettings = MonteCarloSettings(),
                   options: SolverOptions | None = None,
                   policy: IterationPolicy = IterationPolicy(), **fields: Any) -> InflationTuning:
    """The smallest inflation ``k`` whose surrogate violation probability is ``target`` (see
    the module's docstring), checked by the plain Monte Carlo on fresh draws.

    Args:
      scenario: a :class:`~jaxavoid.world.Scenario` or a scenario name/path.
      target: violation probability asked for. sigma: sensor noise per axis, m.
      draws: draws of the surrogate; check_draws: fresh draws of the check.
      k_max, k_start: the bracket's upper end and the first Newton point.
      rtol: relative tolerance on ``P~ = target``; max_evaluations: surrogate evaluations.
      settings, fields: the study's settings (:func:`jaxavoid.batch.collision_curve`); the
        check uses ``seed + 1``.
      options, policy: solver options and the check's lane scheduling.
    """
    _check_inputs(target, sigma, draws, check_draws, k_max, max_evaluations)
    settings = settings.with_fields(**fields)
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    context, config, base = monte_carlo_context(scenario, settings)
    if options is None:
        options = SolverOptions.for_dtype(base.leg.start.dtype)
    evaluate = _Evaluator(context, config, options, sigma, draws, settings.scoring.tol,
                          base.leg.start.dtype)
    k, reachable = _root(evaluate, float(target), float(k_max), float(k_start), float(rtol),
                         int(max_evaluations))
    run = collision_curve(scenario, [sigma], [k], check_draws,
                          settings.with_fields(seed=settings.seed + 1), options=options,
                          policy=policy)
    s = run.summary
    check = dict(draws=int(check_draws), **{key: float(s[key][0]) for key in (
        "n_converged", "n_violation", "p_violation", "p_violation_lo", "p_violation_hi")})
    return InflationTuning(k=k, target=float(target), sigma=float(sigma), reachable=reachable,
                           scale=float(evaluate.scale), history={
                               key: np.asarray(v) for key, v in evaluate.history.items()},
                           check=check, meets_target=bool(check["p_violation"] <= target))


def inflation_plot(tuning: InflationTuning, curve: dict | None = None,
                   path: str | Path | None = None) -> Figure:
    """P(violation) against ``k``: the plain Monte Carlo ``curve`` (a
    :attr:`~jaxavoid.batch.MonteCarloResult.summary` over inflations, with its confidence
    intervals), the surrogate's evaluations, the target and the chosen ``k`` with its check.
    Returns the figure; saves it to ``path``."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), layout="constrained")
    if curve is not None:
        k = np.asarray(curve["inflation"], float)
        order = np.argsort(k)
        p = np.asarray(curve["p_violation"], float)[order]
        lo = np.asarray(curve["p_violation_lo"], float)[order]
        hi = np.asarray(curve["p_violation_hi"], float)[order]
        ax.errorbar(k[order], p, yerr=[np.maximum(p - lo, 0), np.maximum(hi - p, 0)],
                    marker="o", capsize=3, label="plain Monte Carlo (95 % CI)")
    hist = tuning.history
    order = np.argsort(hist["k"])
    ax.plot(hist["k"][order], hist["p_surrogate"][order], "s--", color="tab:orange",
            label=f"surrogate P~ (scale {tuning.scale * 100:.1f} cm), Newton evaluations")
    ax.axhline(tuning.target, color="k", lw=0.8, ls=":", label=f"target {tuning.target:g}")
    c = tuning.check
    ax.errorbar([tuning.k], [c["p_violation"]],
                yerr=[[max(c["p_violation"] - c["p_violation_lo"], 0)],
                      [max(c["p_violation_hi"] - c["p_violation"], 0)]],
                marker="*", ms=14, color="tab:red", capsize=4,
                label=f"chosen k = {tuning.k:.2f}, checked on {c['draws']} fresh draws")
    ax.set_xlabel("inflation k (multiples of the prediction's sigma)")
    ax.set_ylabel("P(violation)")
    ax.set_title(f"sensor noise sigma = {tuning.sigma:g} m")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if path is not None:
        from ..output.files import save_figure

        save_figure(fig, path)
    return fig
