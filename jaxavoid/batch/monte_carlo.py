"""Monte Carlo over obstacle hypotheses: sense, fit, plan, and score each plan against the truth.

One draw i (seeded by ``fold_in(PRNGKey(seed), i)``, so a draw does not depend on the chunking
or on the other settings) goes through, inside the compiled lane program:

1. the *true* motion of each obstacle: the scenario's motion, optionally time-warped and
   delayed, ``p_true(t) = p(f (t - delay))`` with ``f = 1 + speed_sd * N(0, 1)`` (the obstacle
   walks the same path faster or slower) and ``delay = delay_sd * N(0, 1)`` seconds (it starts
   late or early), and a true radius ``r (1 + size_sd * N(0, 1))``;
2. the sensor window of :mod:`jaxavoid.sensor` (noise ``sigma`` per axis, the scenario's rate,
   window and range; the UAV hovers at, or flies through, the leg start while sensing);
3. the track fit of :mod:`jaxavoid.tracking` (order test, outlier rejection, covariance), with
   the fit's noise level ``max(sigma, sigma_floor)`` so ``sigma = 0`` (exact samples) recovers the
   true polynomial; with ``fit_ambiguity`` the fit's ``ambiguity`` widens the covariance of an
   axis below the highest order by the next order's;
4. :class:`~jaxavoid.problem.Obstacles` from the fit: safety distance ``d`` (see ``safety``
   below) plus ``k * sigma_pred(t)`` with the fit's covariance (``inflation = k``); a track that
   could not be fitted (too few samples in range) leaves its obstacle unknown to the planner;
5. the solve (under the batch :class:`~jaxavoid.batch.IterationPolicy`);
6. the score: the true minimum centre distance between the plan and each obstacle's true
   motion over continuous time ``0 <= t <= tf`` (the plan flown straight at constant speed
   between its points; 16 samples per step refined by golden-section search, as
   :func:`jaxavoid.verify.obstacle_clearance` does for a polynomial).

Two outcomes are counted for every converged plan (a member that did not converge has no plan
and is counted apart, in ``n_failed``):

* **violation**: the true distance falls below the true safety distance ``d_true`` by more than
  ``tol`` (1e-4 m, above the solver's verification tolerance), i.e. the plan breaks the margin
  the planner meant to keep. ``d_true`` is ``d`` computed from the true obstacle: the
  scenario's ``d_safety`` (plus the radius perturbation) with ``safety="spec"``, or the
  formula of :func:`jaxavoid.perception.safety.safety_distance` with the true radius and the
  true peak speed over ``[0, tf_sched]`` with ``safety="formula"``;
* **collision**: the true distance falls below the sum of the physical radii,
  ``SafetyParams.uav_radius + r_true``: the bodies touch.

Probabilities come with a binomial confidence interval, Wilson's score interval by default or
Clopper-Pearson's exact one. Draws of different ``sigma`` and ``k`` share their random numbers
(common random numbers), so comparisons between settings are paired.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.typing import ArrayLike

from ..errors import InvalidProblemError
from ..nlp.numerics import golden_min
from ..perception import motion as motion_mod
from ..perception.motion import Motion
from ..perception.pipeline import scenario_motions, sense_and_fit, sensing_window
from ..perception.safety import SafetyParams, safety_distance
from ..perception.sensor import SensorModel
from ..problem import Config, Problem
from ..solver.solution import SolverOptions, Status
from ..validate import check_problem
from ..world.scenario import Scenario, load_scenario
from .devices import Devices
from .lanes import Progress, default_options, run_lanes
from .monte_carlo_settings import MonteCarloSettings
from .policy import IterationPolicy
from .trees import take

SAFETY_MODES = ("spec", "formula")
CI_METHODS = ("wilson", "clopper-pearson")


# ----------------------------------------------------------------------------- truth


def warp_motion(motion: Motion, speed_factor: ArrayLike, delay: ArrayLike) -> Motion:
    """The motion ``p(f (t - delay))``: the same path, ``f`` times as fast, ``delay`` s later.

    Works on one :class:`~jaxavoid.perception.motion.Motion` (``breaks (S,)``,
    ``coeffs (S, 3, D)``), jittable. Segment 0 (maneuver time) is re-expanded around the shifted
    origin; later segments (local time) have their coefficients scaled by ``f**i`` and their
    start moved to ``breaks / f + delay``.
    """
    coeffs = motion.coeffs
    d = coeffs.shape[-1]
    dtype = coeffs.dtype
    f = jnp.asarray(speed_factor, dtype)
    delay = jnp.asarray(delay, dtype)
    i = jnp.arange(d)
    fpow = f ** i.astype(dtype)
    scaled = coeffs * fpow
    # q_j = sum_{i >= j} c_i f^i C(i, j) (-delay)^(i - j)
    binom = np.array([[math.comb(a, b) if a >= b else 0 for b in range(d)] for a in range(d)],
                     float)
    shift = jnp.where(
        i[:, None] >= i[None, :],
        (-delay) ** jnp.maximum(i[:, None] - i[None, :], 0).astype(dtype),
        0.0,
    )
    mat = jnp.asarray(binom, dtype) * shift  # (i, j)
    first = jnp.einsum("ai,ij->aj", scaled[0], mat)
    coeffs = scaled.at[0].set(first)
    later = motion.breaks[1:]
    moved = jnp.where(jnp.isfinite(later), later / f + delay, later)
    breaks = motion.breaks.at[1:].set(moved)
    return Motion(breaks=breaks, coeffs=coeffs)


def true_distance(positions: jax.Array, tf: ArrayLike, motions: Motion, samples: int = 16,
                  iterations: int = 40) -> jax.Array:
    """Smallest centre distance between a plan and each true obstacle motion, ``(K,)`` metres.

    The plan flies straight at constant speed between its ``(nstep, 3)`` points over
    ``0 <= t <= tf``; ``motions`` are K stacked true motions (piecewise polynomials). Each step is
    sampled at ``samples`` times and the best sample refined by golden-section search over the
    neighbouring sample intervals.
    """
    nstep = positions.shape[0]
    dtype = positions.dtype
    t = jnp.linspace(0.0, 1.0, nstep, dtype=dtype) * tf
    p0, p1, t0, t1 = positions[:-1], positions[1:], t[:-1], t[1:]
    span = jnp.where(t1 > t0, t1 - t0, 1.0)

    def gap(tq):
        """Distances for query times ``tq (nseg, K, ...)``."""
        s = jnp.clip((tq - t0.reshape((-1,) + (1,) * (tq.ndim - 1))) /
                     span.reshape((-1,) + (1,) * (tq.ndim - 1)), 0.0, 1.0)
        shape = (-1,) + (1,) * (tq.ndim - 1) + (3,)
        uav = p0.reshape(shape) + s[..., None] * (p1 - p0).reshape(shape)
        obs = jax.vmap(lambda m, tt: motion_mod.position(m, tt), in_axes=(0, 1), out_axes=1)(
            motions, tq
        )
        return jnp.sqrt(jnp.sum((uav - obs) ** 2, axis=-1))

    k = motions.coeffs.shape[0]
    frac = jnp.linspace(0.0, 1.0, samples, dtype=dtype)
    grid = t0[:, None] + frac[None] * (t1 - t0)[:, None]
    grid = jnp.broadcast_to(grid[:, None, :], (nstep - 1, k, samples))
    dist = gap(grid)
    best = jnp.argmin(dist, axis=-1)
    step = (t1 - t0)[:, None] / (samples - 1)
    centre = jnp.take_along_axis(grid, best[..., None], axis=-1)[..., 0]
    lo = jnp.maximum(centre - step, t0[:, None])
    hi = jnp.minimum(centre + step, t1[:, None])
    refined = golden_min(gap, lo, hi, iterations)
    return jnp.min(jnp.minimum(refined, jnp.min(dist, axis=-1)), axis=0)


def peak_speed(motion: Motion, horizon: ArrayLike, samples: int = 16) -> jax.Array:
    """Largest speed of a motion over ``[0, horizon]`` (``samples`` points), m/s."""
    t = jnp.linspace(0.0, 1.0, samples, dtype=motion.coeffs.dtype) * horizon
    return jnp.max(jnp.linalg.norm(motion_mod.velocity(motion, t), axis=-1))


# ----------------------------------------------------------------------------- pipeline


class _Context(NamedTuple):
    base: object  # unbatched Problem (its obstacles are replaced per draw)
    motions: Motion  # K stacked nominal true motions
    radius: jnp.ndarray  # (K,) nominal radii, m
    d_spec: jnp.ndarray  # (K,) scenario safety distances, m
    mask: jnp.ndarray  # (K,) real obstacles
    times: jnp.ndarray  # (M,) sample times, s
    uav: jnp.ndarray  # (M, 3) UAV position while sensing, m
    key: jnp.ndarray  # base PRNG key (uint32[2])
    size_sd: jnp.ndarray
    speed_sd: jnp.ndarray
    delay_sd: jnp.ndarray
    use_spec: jnp.ndarray  # bool: spec d_safety (True) or the formula (False)
    sensor: SensorModel  # dropout/outlier/range (its sigma is replaced per draw)
    params: SafetyParams
    sigma_floor: jnp.ndarray
    ambiguity: jnp.ndarray  # bool: the track fit's ``ambiguity``


def draw(context: _Context, member: dict) -> tuple[Problem, dict]:
    """The Problem and the truth of one draw (pure, jittable and vmappable).

    ``context`` comes from :func:`monte_carlo_context`; ``member`` holds ``index`` (int32, the
    draw), ``sigma`` (sensor noise, m) and ``inflation`` (k). Returns the planner's problem
    (obstacles from the sensed track fit) and a dict with the ``truth`` (K true motions),
    ``radius (K,)``, ``d_true (K,)`` (the true safety distances, m), ``fit_ok``, ``order``,
    ``factor`` and ``delay``. Differentiable in ``inflation``.
    """
    c = context
    dtype = c.base.leg.start.dtype
    key = jax.random.fold_in(c.key, member["index"])
    k_size, k_speed, k_delay, k_sense = jax.random.split(key, 4)
    kk = c.radius.shape[0]
    radius = c.radius * jnp.maximum(1.0 + c.size_sd * jax.random.normal(k_size, (kk,), dtype), 0.0)
    factor = jnp.maximum(1.0 + c.speed_sd * jax.random.normal(k_speed, (kk,), dtype), 0.05)
    delay = c.delay_sd * jax.random.normal(k_delay, (kk,), dtype)
    truth = jax.vmap(warp_motion)(c.motions, factor, delay)
    sigma = jnp.asarray(member["sigma"], dtype)
    sensor = c.sensor._replace(sigma=jnp.broadcast_to(sigma, (3,)))
    keys = jax.vmap(lambda j: jax.random.fold_in(k_sense, j))(jnp.arange(kk))
    horizon = c.base.leg.tf_sched
    obstacles, fits, _ = sense_and_fit(
        keys, truth, c.times, sensor, c.uav, radius, fit_sigma=jnp.maximum(sigma, c.sigma_floor),
        mask=c.mask, fitted_only=True, params=c.params, inflation=member["inflation"],
        horizon=horizon, ambiguity=c.ambiguity,
    )
    d_spec = c.d_spec + (radius - c.radius)
    obstacles = obstacles._replace(
        d_safety=jnp.where(c.use_spec & obstacles.mask, d_spec, obstacles.d_safety)
    )
    speeds = jax.vmap(lambda m: peak_speed(m, horizon))(truth)
    d_true = jnp.where(c.use_spec, d_spec, safety_distance(radius, speeds, c.params))
    problem = c.base._replace(obstacles=obstacles)
    aux = dict(truth=truth, radius=radius, d_true=d_true, fit_ok=fits.ok, order=fits.order,
               factor=factor, delay=delay)
    return problem, aux


def _build(context, member):
    problem, aux = draw(context, member)
    return problem, None, aux


def _evaluate(context, member, aux, problem, sol):
    dist = true_distance(sol.positions, sol.tf, aux["truth"])
    dist = jnp.where(context.mask, dist, jnp.inf)
    return dict(
        true_distance=dist,
        d_true=aux["d_true"],
        radius=aux["radius"],
        fit_ok=aux["fit_ok"],
        order=aux["order"],
        speed_factor=aux["factor"],
        delay=aux["delay"],
        d_plan=problem.obstacles.d_safety,
        coeffs=problem.obstacles.coeffs,
    )


def monte_carlo_context(scenario: Scenario, settings: MonteCarloSettings
                        ) -> tuple[_Context, Config, Problem]:
    """The fixed data of a study (for :func:`draw`), its Config and the scenario's Problem."""
    specs = scenario.obstacles
    pert, faults, scoring = settings.perturbation, settings.sensor, settings.scoring
    if not specs:
        raise InvalidProblemError("scenario.obstacles", [], "Monte Carlo needs an obstacle")
    if scoring.safety not in SAFETY_MODES:
        raise InvalidProblemError("safety", scoring.safety, f"must be one of {SAFETY_MODES}")
    for name, v in (("size_sd", pert.size_sd), ("speed_sd", pert.speed_sd),
                    ("delay_sd", pert.delay_sd), ("sigma_floor", faults.sigma_floor)):
        if not (np.isfinite(v) and v >= 0):
            raise InvalidProblemError(name, v, "must be finite and >= 0")
    dtype = settings.dtype
    base = scenario.problem(a=settings.a, b=settings.b, dtype=dtype)
    config = scenario.config(settings.nstep)
    check_problem(base, config)
    times, uav = sensing_window(scenario, dtype)
    f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    sensor = SensorModel(
        sigma=f(np.zeros(3)), dropout_prob=f(faults.dropout_prob),
        outlier_prob=f(faults.outlier_prob), outlier_magnitude=f(faults.outlier_magnitude),
        range_m=f(scenario.sensing.range_m),
    )
    context = _Context(
        base=base,
        motions=scenario_motions(scenario, dtype),
        radius=f([o.radius for o in specs]),
        d_spec=f([o.d_safety for o in specs]),
        mask=jnp.ones(len(specs), bool),
        times=f(times),
        uav=f(uav),
        key=jax.random.PRNGKey(settings.seed),
        size_sd=f(pert.size_sd),
        speed_sd=f(pert.speed_sd),
        delay_sd=f(pert.delay_sd),
        use_spec=jnp.asarray(scoring.safety == "spec"),
        sensor=sensor,
        params=SafetyParams(*(f(p) for p in scoring.params)),
        sigma_floor=f(faults.sigma_floor),
        ambiguity=jnp.asarray(bool(settings.fit_ambiguity)),
    )
    return context, config, base


# ----------------------------------------------------------------------------- statistics


def binomial_ci(k: npt.ArrayLike, n: npt.ArrayLike, level: float = 0.95,
                method: str = "wilson") -> tuple[np.ndarray, np.ndarray]:
    """Confidence interval ``(lo, hi)`` of a binomial proportion ``k / n`` (arrays broadcast).

    ``"wilson"``: the score interval; ``"clopper-pearson"``: the exact (conservative) interval
    from beta quantiles. ``n = 0`` gives ``(0, 1)``.
    """
    if method not in CI_METHODS:
        raise InvalidProblemError("ci", method, f"must be one of {CI_METHODS}")
    k = np.asarray(k, float)
    n = np.asarray(n, float)
    from scipy import stats

    if method == "wilson":
        z = stats.norm.ppf(0.5 + level / 2)
        nn = np.maximum(n, 1.0)
        p = k / nn
        denom = 1.0 + z * z / nn
        centre = (p + z * z / (2 * nn)) / denom
        half = z * np.sqrt(p * (1 - p) / nn + z * z / (4 * nn * nn)) / denom
        # The interval contains the estimate (rounding can put an end a hair inside at 0 or 1).
        lo = np.clip(np.minimum(centre - half, p), 0, 1)
        hi = np.clip(np.maximum(centre + half, p), 0, 1)
    else:
        alpha = 1.0 - level
        with np.errstate(invalid="ignore"):
            lo = np.where(k > 0, stats.beta.ppf(alpha / 2, k, n - k + 1), 0.0)
            hi = np.where(k < n, stats.beta.ppf(1 - alpha / 2, k + 1, n - k), 1.0)
    empty = n <= 0
    return np.where(empty, 0.0, lo), np.where(empty, 1.0, hi)


# ----------------------------------------------------------------------------- API


class MonteCarloResult(NamedTuple):
    """Per-draw table and per-setting summary of :func:`collision_curve` / :func:`montecarlo`.

    Attributes:
      draws: dict of ``(N,)`` numpy arrays, one row per draw (``setting``, ``draw``, ``sigma``,
        ``inflation``, ``status``, ``converged``, ``tf``, ``objective``, ``iterations``,
        ``true_distance`` (min over obstacles, m), ``safety_margin`` (``true_distance - d_true``
        of the worst obstacle, m), ``body_margin`` (distance minus the radius sum, m),
        ``violation``, ``collision``, ``fit_ok``, ``fit_order`` (highest polynomial order the
        track fit chose), ``predicted_clearance``); plan values are NaN and flags False for
        members that did not converge.
      summary: dict of ``(G,)`` arrays, one row per (sigma, inflation) setting: ``sigma``,
        ``inflation``, ``n``, ``n_converged``, ``n_failed``, ``n_violation``, ``p_violation``,
        ``p_violation_lo``, ``p_violation_hi``, ``n_collision``, ``p_collision`` (+ ``_lo``,
        ``_hi``), ``mean_true_distance``, ``min_true_distance``.
      positions: ``(N, nstep, 3)`` plans (NaN where not converged), or None.
      config: the :class:`~jaxavoid.problem.Config` used.
      stats: the scheduler's :class:`~jaxavoid.batch.BatchStats`.
    """

    draws: dict
    summary: dict
    positions: np.ndarray | None
    config: Config
    stats: object


def _as_scenario(scenario) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


def collision_curve(
    scenario: Scenario | str | Path,
    sigmas: npt.ArrayLike,
    inflations: npt.ArrayLike = (1.0,),
    draws: int = 1000,
    settings: MonteCarloSettings = MonteCarloSettings(),
    *,
    options: SolverOptions | None = None,
    policy: IterationPolicy = IterationPolicy(),
    devices: Devices = None,
    progress: Progress = None,
    **fields: Any,
) -> MonteCarloResult:
    """Monte Carlo of the collision probability over a grid of noise levels and inflations.

    Every (sigma, k) setting gets the same ``draws`` draws (common random numbers); all
    ``len(sigmas) * len(inflations) * draws`` members run through one scheduler, in lanes of
    ``policy.chunk_size`` (which bounds the memory). See the module docstring for the pipeline
    and the definitions of violation and collision.

    Args:
      scenario: a :class:`~jaxavoid.world.Scenario` or a scenario name/path.
      sigmas: sensor noise standard deviations per axis, metres (>= 0).
      inflations: multipliers k of the prediction's standard deviation (>= 0); the default 1
        is the mission's (``MissionOptions.inflation``), 0 plans on the fitted mean alone.
      draws: draws per setting.
      settings: seed, size, weights, perturbation, sensor faults and scoring.
      options, policy, devices, progress: the solver options and the lane scheduling.
      fields: settings by field name, replacing those of ``settings``
        (:meth:`MonteCarloSettings.with_fields`: ``seed=3``, ``size_sd=0.1``, ``ci="wilson"``).
    """
    settings = settings.with_fields(**fields)
    scenario = _as_scenario(scenario)
    sigmas = np.atleast_1d(np.asarray(sigmas, float))
    inflations = np.atleast_1d(np.asarray(inflations, float))
    if not (np.all(np.isfinite(sigmas)) and np.all(sigmas >= 0)):
        raise InvalidProblemError("sigma", sigmas.tolist(), "must be finite and >= 0 (metres)")
    if not (np.all(np.isfinite(inflations)) and np.all(inflations >= 0)):
        raise InvalidProblemError("inflation", inflations.tolist(), "must be finite and >= 0")
    if not isinstance(draws, int | np.integer) or draws < 1:
        raise InvalidProblemError("draws", draws, "must be an integer >= 1")
    context, config, base = monte_carlo_context(scenario, settings)
    if options is None:
        options = default_options(base)
    grid = _grid(sigmas, inflations, draws, settings.dtype)
    members = grid.members
    run = run_lanes(
        context, members, _build, config, options, policy, evaluate=_evaluate, devices=devices,
        progress=progress, desc="montecarlo",
    )
    return _tabulate(run, grid, settings, config)


class _Grid(NamedTuple):
    members: dict  # per member: index (draw), sigma, inflation
    setting: np.ndarray  # (N,) setting of each member
    draw: np.ndarray  # (N,) draw of each member
    sigma: np.ndarray  # (G,) noise level of each setting, m
    inflation: np.ndarray  # (G,) inflation of each setting


def _grid(sigmas, inflations, draws: int, dtype) -> _Grid:
    g_sigma, g_infl = np.meshgrid(sigmas, inflations, indexing="ij")
    g_sigma, g_infl = g_sigma.ravel(), g_infl.ravel()
    setting = np.repeat(np.arange(g_sigma.size), draws)
    draw = np.tile(np.arange(draws), g_sigma.size)
    members = dict(
        index=draw.astype(np.int32),
        sigma=g_sigma[setting].astype(dtype),
        inflation=g_infl[setting].astype(dtype),
    )
    return _Grid(members, setting, draw, g_sigma, g_infl)


def _tabulate(run, grid: _Grid, settings: MonteCarloSettings, config) -> MonteCarloResult:
    sol, ex = run.solution, run.extras
    scoring = settings.scoring
    setting, g_sigma = grid.setting, grid.sigma
    status = np.asarray(sol.status)
    ok = status == Status.CONVERGED
    mask = np.isfinite(ex["true_distance"])
    dist = np.where(mask, ex["true_distance"], np.inf)
    safety_margin = np.min(np.where(mask, dist - ex["d_true"], np.inf), axis=1)
    body = np.min(np.where(mask, dist - (float(scoring.params.uav_radius) + ex["radius"]),
                           np.inf), axis=1)
    nan = lambda v: np.where(ok, v, np.nan)  # noqa: E731
    violation = ok & (safety_margin < -scoring.tol)
    collision = ok & (body < 0.0)
    table = dict(
        setting=setting.astype(np.int64),
        draw=grid.draw.astype(np.int64),
        sigma=grid.members["sigma"].astype(float),
        inflation=grid.members["inflation"].astype(float),
        status=status.astype(np.int64),
        converged=ok,
        tf=nan(sol.tf),
        objective=nan(sol.objective),
        iterations=np.asarray(sol.iterations, np.int64),
        true_distance=nan(np.min(dist, axis=1)),
        safety_margin=nan(safety_margin),
        body_margin=nan(body),
        violation=violation,
        collision=collision,
        fit_ok=np.all(ex["fit_ok"], axis=1),
        fit_order=np.max(ex["order"], axis=(1, 2)).astype(np.int64),
        predicted_clearance=nan(sol.min_obstacle_clearance),
    )
    ng = g_sigma.size
    n = np.bincount(setting, minlength=ng)
    n_ok = np.bincount(setting, weights=ok, minlength=ng).astype(np.int64)
    n_v = np.bincount(setting, weights=violation, minlength=ng).astype(np.int64)
    n_c = np.bincount(setting, weights=collision, minlength=ng).astype(np.int64)
    v_lo, v_hi = binomial_ci(n_v, n_ok, scoring.level, scoring.ci)
    c_lo, c_hi = binomial_ci(n_c, n_ok, scoring.level, scoring.ci)
    td = table["true_distance"]
    mean_td = np.array([np.nanmean(td[setting == g]) if n_ok[g] else np.nan for g in range(ng)])
    min_td = np.array([np.nanmin(td[setting == g]) if n_ok[g] else np.nan for g in range(ng)])
    with np.errstate(invalid="ignore", divide="ignore"):
        summary = dict(
            sigma=g_sigma.astype(float),
            inflation=grid.inflation.astype(float),
            n=n.astype(np.int64),
            n_converged=n_ok,
            n_failed=(n - n_ok).astype(np.int64),
            n_violation=n_v,
            p_violation=np.where(n_ok > 0, n_v / np.maximum(n_ok, 1), np.nan),
            p_violation_lo=v_lo,
            p_violation_hi=v_hi,
            n_collision=n_c,
            p_collision=np.where(n_ok > 0, n_c / np.maximum(n_ok, 1), np.nan),
            p_collision_lo=c_lo,
            p_collision_hi=c_hi,
            mean_true_distance=mean_td,
            min_true_distance=min_td,
        )
    positions = None
    if settings.keep_plans:
        positions = np.where(ok[:, None, None], np.asarray(sol.positions, float), np.nan)
    return MonteCarloResult(table, summary, positions, config, run.stats)


def montecarlo(scenario: Scenario | str | Path, draws: int = 1000, sigma: float = 0.05, *,
               inflation: float = 0.0, **kw: Any) -> MonteCarloResult:
    """:func:`collision_curve` at one noise level ``sigma`` (m) and one inflation ``k``."""
    return collision_curve(scenario, [sigma], [inflation], draws, **kw)


def draw_problem(scenario: Scenario | str | Path, index: int, sigma: float, *,
                 inflation: float = 0.0, settings: MonteCarloSettings = MonteCarloSettings(),
                 **fields: Any) -> tuple[Problem, dict, Config]:
    """The Problem, true motions and true radii of draw ``index`` (host; for inspection).

    ``settings`` and ``fields`` as in :func:`collision_curve`.
    """
    scenario = _as_scenario(scenario)
    context, config, _ = monte_carlo_context(scenario, settings.with_fields(**fields))
    member = dict(index=jnp.asarray(index, jnp.int32), sigma=jnp.asarray(sigma),
                  inflation=jnp.asarray(inflation))
    problem, aux = jax.jit(draw)(context, member)
    return jax.device_get(problem), jax.device_get(aux), config


def save_montecarlo(result: MonteCarloResult, out_dir: str | Path,
                    stem: str = "montecarlo") -> dict[str, Path]:
    """``stem_draws.csv``, ``stem_summary.csv`` and ``stem.npz`` (both tables and the plans)."""
    from ..output.files import atomic_open
    from .weight_sweep import write_csv

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "draws": write_csv(result.draws, out_dir / f"{stem}_draws.csv"),
        "summary": write_csv(result.summary, out_dir / f"{stem}_summary.csv"),
        "npz": out_dir / f"{stem}.npz",
    }
    arrays = {f"draws_{k}": v for k, v in result.draws.items()}
    arrays.update({f"summary_{k}": v for k, v in result.summary.items()})
    if result.positions is not None:
        arrays["positions"] = result.positions
    with atomic_open(paths["npz"], "wb") as f:
        np.savez(f, **arrays)
    return paths


__all__ = [
    "MonteCarloResult", "binomial_ci", "collision_curve", "draw", "draw_problem",
    "monte_carlo_context", "montecarlo",
    "peak_speed", "save_montecarlo", "take", "true_distance", "warp_motion",
]
