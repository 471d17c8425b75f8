"""Track fitting (paper section 2.2.2): a least-squares polynomial per axis, order chosen by test.

The order of each axis starts at 0 and is raised by one while a test says the data need more.
Rules (``rule=``), all with the known per-axis noise ``sigma``:

* ``"lrt"`` (default): likelihood-ratio (chi-square) test of the next orders. Adding order k
  lowers the residual sum of squares by ``sigma^2 z_k^2``, where ``z_k`` is the data's
  coefficient on the k-th orthonormal polynomial over the used samples divided by sigma; if
  order n suffices, the ``z_k`` (k > n) are independent standard normals whatever the sample
  count. At order n the rule looks ``lookahead`` (1 or 2, default 2) orders ahead and raises the
  order while ``sum_{k=n+1}^{n+L} z_k^2`` exceeds the chi-square quantile ``(1 - alpha)`` with
  as many degrees of freedom (``z^2`` with ``z = Phi^-1(1 - alpha/2)`` for one, ``-2 ln alpha``
  for two). With ``alpha = 0.01`` an axis that needs order n is raised in 1 % of windows at any
  sampling rate. The look-ahead catches a parabola whose linear term vanishes over the window
  (an obstacle turning round mid-window), which a one-step test stops at order 0. With the
  default ``max_order = 2`` the test from order 1 is the single-term test of the quadratic,
  the most powerful one; every order comes out of one QR factorisation.
* ``"sidak"``: the paper's max-residual test with an n-aware threshold: raise while
  ``max |r_i| > z_n sigma`` where ``z_n = Phi^-1(1 - a_n / 2)``, ``a_n = 1 - (1 - alpha)^(1/n)``
  (Sidak correction over n samples). Sound, but far less powerful than ``"lrt"``.
* ``"paper"``: raise while ``max |r_i| > 3 sigma``. Under the right order this fires with
  probability ``1 - 0.9973^n``, so it over-fits as the sampling rate grows.

An order is only allowed when the samples used exceed its number of coefficients by ``min_dof``
(``n_used >= order + 1 + min_dof``); the search stops at ``max_order``. A lowest order
(``min_order``) is taken without the test wherever one degree of freedom is spare: the mission
refits a track from the few samples after a change of motion at order 1 at least, since the
test alone could only give order 0 there and would predict a walker that turned as standing
still, with the small covariance of a mean.

Prediction over the horizon (``ambiguity=True``; off by default): the order test asks whether the
window *shows* a higher order, not whether the prediction may ignore it. A walker who speeds up
at 0.2 m/s^2 passes the test at order 1 in most 2 s windows at sigma 0.1 m, yet is 0.9 m off
the straight line 3 s later. So an axis fitted at order ``n < max_order`` (where the samples
allow order ``n + 1``) keeps the mean of order n but takes the covariance of order ``n + 1``
plus ``delta delta^T``, ``delta`` the change of the coefficients when the order is raised:
the predicted variance at time t is the next order's variance plus the squared disagreement
of the two fits, ``(p_{n+1}(t) - p_n(t))^2`` (a bias estimate). Both are small inside the
window and grow as t^2 beyond it, so the safety distance's ``inflation * sigma`` covers the
next order's prediction wherever the horizon reaches. ``ambiguity=False`` gives the tested
order's own covariance.

Robustness (``robust=True``): before the order test, outliers are rejected with the known
sigma as scale. A least-absolute-deviation fit (10 iteratively reweighted steps on the 3D
normalised residual ``d_i = |r_i / sigma|``; the problem is convex, so a few gross outliers
cannot capture it) at the highest order the valid samples allow with one spare degree of
freedom (capped at ``max_order``) is refined by 3 Tukey-biweight steps (cut-off 6); then every
sample with ``d_i > reject`` (default 5) is dropped. A clean sample has ``d_i > 5`` with
probability 1.6e-5 against the truth; against the robust fit, which discounts the sample it
tests, about 0.2 % of clean 21-sample windows lose one sample. If more than 30 % of the
samples are flagged, the polynomial cannot follow the motion (say a turn inside the window):
that is no outlier pattern, so nothing is rejected. The order test and the final fit use the
remaining samples with unit weights, so the test statistics keep their distributions.

Internally the basis is the monomials of the centred, scaled time ``s = (t - c) / h`` in
``[-1, 1]``; results are returned as monomial coefficients in maneuver time, as
:class:`jaxavoid.problem.Obstacles` expects: ``coeffs[axis, i]`` multiplies ``t**i`` and
``cov[axis] = sigma_axis^2 (A^T W A)^-1`` is the covariance of those coefficients. Every array
has a fixed shape (``D = max_order + 1``; orders above the chosen one are zero), so
:func:`fit_track` is pure, jittable and vmaps over thousands of noise draws.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import cho_solve, solve_triangular
from jax.scipy.special import ndtri
from jax.typing import ArrayLike

from ..errors import PerceptionError
from ..nlp.numerics import powers
from .sensor import Samples

RULES = ("lrt", "sidak", "paper")
_L1_STEPS = 10
_BIWEIGHT_STEPS = 3
_BIWEIGHT_C = 6.0
_L1_FLOOR = 0.1
_MAX_REJECT_FRACTION = 0.3


class TrackFit(NamedTuple):
    """A fitted obstacle track (any leading batch axes allowed).

    Attributes:
      coeffs: ``(3, D)`` monomial coefficients in maneuver time, metres / s^i.
      cov: ``(3, D, D)`` covariance of ``coeffs`` per axis, zero outside the chosen order
        (and the next one, with ``ambiguity``).
      order: ``(3,)`` int32 chosen polynomial order per axis.
      n_used: ``()`` int32 number of samples in the final fit.
      inliers: ``(M,)`` bool, samples used in the final fit.
      chi2: ``(3,)`` residual sum of squares of the final fit divided by ``sigma^2``.
      ok: ``()`` bool, False when fewer than ``1 + min_dof`` samples were usable.
    """

    coeffs: jnp.ndarray
    cov: jnp.ndarray
    order: jnp.ndarray
    n_used: jnp.ndarray
    inliers: jnp.ndarray
    chi2: jnp.ndarray
    ok: jnp.ndarray


def _scaled_basis(times, mask, num_coeffs):
    """Centre ``c`` and half width ``h`` of the used times and the ``(M, D)`` basis ``s**i``."""
    big = jnp.asarray(jnp.finfo(times.dtype).max, times.dtype)
    t_min = jnp.min(jnp.where(mask, times, big))
    t_max = jnp.max(jnp.where(mask, times, -big))
    any_used = jnp.any(mask)
    c = jnp.where(any_used, 0.5 * (t_min + t_max), 0.0)
    h = jnp.where(any_used & (t_max > t_min), 0.5 * (t_max - t_min), 1.0)
    s = jnp.where(mask, (times - c) / h, 0.0)
    return c, h, powers(s, num_coeffs)


def _to_monomial(c, h, num_coeffs, dtype):
    """``T (D, D)`` with ``beta = T gamma``: scaled-time coefficients to maneuver-time ones."""
    i = jnp.arange(num_coeffs)[:, None]
    j = jnp.arange(num_coeffs)[None, :]
    binom = jnp.asarray(
        [[math.comb(b, a) for b in range(num_coeffs)] for a in range(num_coeffs)], dtype
    )
    upper = j >= i
    shift = jnp.where(upper, powers(-c, num_coeffs)[jnp.where(upper, j - i, 0)], 0.0)
    return binom * shift * powers(1.0 / h, num_coeffs)[None, :]


def _weighted_fit(V, Y, w, colmask):
    """Weighted least squares on the allowed columns (normal equations, Cholesky), ``(D, 3)``.

    Only used inside the robust stage, where the basis is the well-conditioned scaled one.
    """
    A = V * colmask[None, :]
    Aw = A * w[:, None]
    eye = jnp.eye(A.shape[1], dtype=A.dtype)
    G = jnp.where(colmask[:, None] & colmask[None, :], Aw.T @ A, eye)
    G = G + (100.0 * jnp.finfo(A.dtype).eps) * (jnp.trace(G) / A.shape[1]) * eye
    return cho_solve((jnp.linalg.cholesky(G), True), Aw.T @ Y)


def _normalised_distance(V, Y, gamma, sigma):
    r = (Y - V @ gamma) / sigma[None, :]
    return jnp.sqrt(jnp.sum(r * r, axis=-1))


def _reject_outliers(V, Y, mask, sigma, colmask, reject):
    """Inlier mask ``(M,)`` from an L1 fit refined by biweight steps (see module docstring).

    Step 0 is least squares; steps 1.._L1_STEPS reweight by ``1 / max(d, 0.1)`` (L1); the last
    _BIWEIGHT_STEPS use Tukey's biweight. One loop body keeps the compiled program small.
    """
    wmask = mask.astype(Y.dtype)

    def step(i, gamma):
        d = _normalised_distance(V, Y, gamma, sigma)
        u = d / _BIWEIGHT_C
        l1 = 1.0 / jnp.maximum(d, _L1_FLOOR)
        biweight = jnp.where(u < 1.0, (1.0 - u * u) ** 2, 0.0)
        w = wmask * jnp.where(i == 0, 1.0, jnp.where(i <= _L1_STEPS, l1, biweight))
        new = _weighted_fit(V, Y, w, colmask)
        return jnp.where((jnp.sum(w) > 0) & jnp.all(jnp.isfinite(new)), new, gamma)

    gamma0 = jnp.zeros((V.shape[1], Y.shape[1]), Y.dtype)
    gamma = jax.lax.fori_loop(0, 1 + _L1_STEPS + _BIWEIGHT_STEPS, step, gamma0)
    return mask & (_normalised_distance(V, Y, gamma, sigma) <= reject)


def _raise_flags(Q, g, Yz, used, sigma, n_used, alpha, rule, colmask, lookahead):
    """``(D - 1, 3)`` bool: does the test at order k - 1 ask for order k (k = 1..D-1)?"""
    dtype = Q.dtype
    if rule == "lrt":
        z2 = jnp.where(colmask[:, None], g / sigma[None, :], 0.0) ** 2
        one = z2[1:]
        if lookahead == 1:
            return one > ndtri(0.5 * alpha) ** 2
        two = one + jnp.concatenate([z2[2:], jnp.zeros_like(z2[:1])], axis=0)
        has_two = jnp.concatenate([colmask[2:], jnp.zeros((1,), bool)])[:, None]
        threshold = jnp.where(has_two, -2.0 * jnp.log(alpha), ndtri(0.5 * alpha) ** 2)
        return jnp.where(has_two, two, one) > threshold
    # residuals of every order: r_n = y - sum_{j <= n} q_j g_j, (D, M, 3)
    fitted = jnp.cumsum(Q.T[:, :, None] * g[:, None, :], axis=0)
    resid = jnp.where(used[None, :, None], Yz[None] - fitted, 0.0) / sigma[None, None, :]
    worst = jnp.max(jnp.abs(resid), axis=1)[:-1]
    if rule == "paper":
        return worst > 3.0
    n = jnp.maximum(n_used, 1).astype(dtype)
    per_sample = -jnp.expm1(jnp.log1p(-alpha) / n)
    return worst > -ndtri(0.5 * per_sample)


def _robust_inliers(V, Y, usable, sigma, reject):
    """The samples kept by outlier rejection, or all usable ones when too many are flagged."""
    n_valid = jnp.sum(usable)
    orders = jnp.arange(V.shape[1])
    inliers = _reject_outliers(V, Y, usable, sigma, n_valid >= orders + 2, reject)
    plausible = n_valid - jnp.sum(inliers) <= _MAX_REJECT_FRACTION * n_valid
    return jnp.where(plausible, inliers, usable)


def _axis_fit(R, T, order_a, g_a, sigma_a):
    """One axis at its order: monomial coefficients ``(D,)``, their covariance ``(D, D)`` and
    the scaled-basis coefficients ``(D,)``, from the QR factor ``R`` and ``g = Q^T y``."""
    D = R.shape[0]
    eye = jnp.eye(D, dtype=R.dtype)
    block = jnp.arange(D) <= order_a
    both = block[:, None] & block[None, :]
    R_a = jnp.where(both, R, eye)
    R_a = R_a.at[jnp.diag_indices(D)].set(jnp.where(jnp.diag(R_a) != 0, jnp.diag(R_a), 1.0))
    gamma = solve_triangular(R_a, jnp.where(block, g_a, 0.0), lower=False)
    R_inv = jnp.where(both, solve_triangular(R_a, eye, lower=False), 0.0)
    cov = sigma_a**2 * (T @ R_inv @ R_inv.T @ T.T)
    return T @ gamma, cov, gamma


def _order_columns(n_used, orders, min_order, min_dof):
    """``(tested (D,), floor (3,), colmask (D,))``: the orders the test may take (``min_dof``
    spare samples), each axis's lowest order (``min_order`` lowered to one spare sample), and
    the basis columns the fit uses (either)."""
    tested = n_used >= orders + 1 + min_dof
    floor = jnp.broadcast_to(jnp.asarray(min_order, jnp.int32), (3,))
    floor = jnp.clip(floor, 0, jnp.minimum(jnp.maximum(n_used - 2, 0), orders.shape[0] - 1))
    return tested, floor, tested | (orders <= jnp.max(floor))


def _widened(axis_fit, order, g, sigma, coeffs, cov, colmask, max_order, ambiguity):
    """``cov`` with every axis below ``max_order`` (whose next order the samples allow) given
    the next order's covariance plus ``delta delta^T`` (see the module docstring)."""
    higher = jnp.minimum(order + 1, max_order)
    widen = jnp.asarray(ambiguity, bool) & (order < max_order) & colmask[higher]
    coeffs_higher, cov_higher, _ = axis_fit(higher, g, sigma)
    delta = coeffs_higher - coeffs  # (3, D)
    return jnp.where(widen[:, None, None], cov_higher + delta[:, :, None] * delta[:, None, :],
                     cov)


def fit_track(
    times: ArrayLike,
    positions: jax.Array,
    valid: ArrayLike,
    sigma: ArrayLike,
    *,
    max_order: int = 2,
    rule: str = "lrt",
    alpha: ArrayLike = 0.01,
    robust: bool = True,
    reject: ArrayLike = 5.0,
    min_dof: int = 3,
    lookahead: int = 2,
    ambiguity: ArrayLike = False,
    min_order: ArrayLike = 0,
) -> TrackFit:
    """Pure, jittable polynomial track fit of one obstacle (see the module docstring).

    Args:
      times: ``(M,)`` sample times, seconds (maneuver time, window before t = 0).
      positions: ``(M, 3)`` measured centres, metres. Non-finite samples are ignored.
      valid: ``(M,)`` bool sample mask.
      sigma: ``()`` or ``(3,)`` noise standard deviation per axis, metres (> 0).
      max_order: highest polynomial order considered (static); ``D = max_order + 1``.
      rule: ``"lrt"``, ``"sidak"`` or ``"paper"`` (static).
      alpha: false-raise probability per test for ``"lrt"`` and ``"sidak"``.
      robust: reject outliers before the order test (static).
      reject: outlier threshold on the 3D normalised residual (units of sigma).
      min_dof: samples required beyond the number of coefficients (static).
      lookahead: orders tested jointly by ``"lrt"``, 1 or 2 (static).
      ambiguity: ``()`` bool, predict an axis fitted below ``max_order`` with the next
        order's covariance plus the two fits' disagreement (see the module docstring); a
        Python ``False`` (the default) leaves the next order's fit out of the program.
      min_order: ``()`` or ``(3,)`` int, the lowest order per axis, taken untested where one
        degree of freedom is spare (``n_used >= order + 2``), e.g. after a change of motion.

    Returns:
      :class:`TrackFit` with fixed shapes.
    """
    if rule not in RULES:
        raise PerceptionError("fit.rule", rule, f"must be one of {RULES}")
    if lookahead not in (1, 2):
        raise PerceptionError("fit.lookahead", lookahead, "must be 1 or 2")
    dtype, D = positions.dtype, max_order + 1
    times = jnp.asarray(times, dtype)
    sigma = jnp.broadcast_to(jnp.asarray(sigma, dtype), (3,))
    alpha = jnp.asarray(alpha, dtype)
    usable = valid & jnp.isfinite(times) & jnp.all(jnp.isfinite(positions), axis=-1)
    Y = jnp.where(usable[:, None], positions, 0.0)
    c, h, V = _scaled_basis(times, usable, D)
    orders = jnp.arange(D)

    used = _robust_inliers(V, Y, usable, sigma, jnp.asarray(reject, dtype)) if robust else usable
    n_used = jnp.sum(used).astype(jnp.int32)
    tested, floor, colmask = _order_columns(n_used, orders, min_order, min_dof)
    w = (used[:, None] & colmask[None, :]).astype(dtype)
    Yz = jnp.where(used[:, None], Y, 0.0)
    Q, R = jnp.linalg.qr(V * w)
    g = Q.T @ Yz  # (D, 3): coefficients on the orthonormal basis

    flags = _raise_flags(Q, g, Yz, used, sigma, n_used, alpha, rule, tested, lookahead)
    raise_k = flags & tested[1:, None]
    order = jnp.sum(jnp.cumprod(raise_k.astype(jnp.int32), axis=0), axis=0).astype(jnp.int32)
    order = jnp.maximum(order, floor)

    T = _to_monomial(c, h, D, dtype)
    axis_fit = jax.vmap(partial(_axis_fit, R, T), in_axes=(0, 1, 0))
    coeffs, cov, gamma = axis_fit(order, g, sigma)
    if ambiguity is not False:  # a Python False skips the next order's fit
        cov = _widened(axis_fit, order, g, sigma, coeffs, cov, colmask, max_order, ambiguity)
    resid = jnp.where(used[:, None], Yz - V @ gamma.T, 0.0) / sigma[None, :]
    return TrackFit(
        coeffs=coeffs,
        cov=cov,
        order=order,
        n_used=n_used,
        inliers=used,
        chi2=jnp.sum(resid * resid, axis=0),
        ok=n_used >= 1 + min_dof,
    )


# ----------------------------------------------------------------------------- host side


def check_fit_input(samples: Samples, sigma: ArrayLike, *, max_order: int = 2, rule: str = "lrt",
                    alpha: float = 0.01, reject: float = 5.0, min_dof: int = 3,
                    lookahead: int = 2) -> None:
    """Raises :class:`~jaxavoid.errors.PerceptionError` naming the field and value of bad input.

    Checks (numpy, on the host, any leading batch axes): shapes; a non-empty window; finite
    ``sigma > 0`` (scalar or 3 values); the rule and its settings; and at least ``1 + min_dof``
    usable samples (valid and finite) in every track, so that order 0 can be fitted.
    """
    times = np.asarray(samples.times)
    pos = np.asarray(samples.positions)
    valid = np.asarray(samples.valid)
    if times.ndim < 1 or pos.shape != times.shape + (3,) or valid.shape != times.shape:
        raise PerceptionError(
            "samples", (times.shape, pos.shape, valid.shape),
            "shapes must be times (..., M), positions (..., M, 3), valid (..., M)",
        )
    if times.shape[-1] == 0:
        raise PerceptionError("samples.times", times.shape, "empty window: no samples")
    s = np.asarray(sigma, dtype=float)
    if s.size not in (1, 3) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise PerceptionError("sigma", sigma,
                               "must be finite and > 0 (metres), a scalar or 3 values")
    if rule not in RULES:
        raise PerceptionError("fit.rule", rule, f"must be one of {RULES}")
    if not isinstance(max_order, int) or max_order < 0:
        raise PerceptionError("fit.max_order", max_order, "must be an integer >= 0")
    if lookahead not in (1, 2):
        raise PerceptionError("fit.lookahead", lookahead, "must be 1 or 2")
    if not isinstance(min_dof, int) or min_dof < 0:
        raise PerceptionError("fit.min_dof", min_dof, "must be an integer >= 0")
    if not 0.0 < float(alpha) < 1.0:
        raise PerceptionError("fit.alpha", alpha, "must lie in (0, 1)")
    if not float(reject) > 0.0:
        raise PerceptionError("fit.reject", reject, "must be > 0 (units of sigma)")
    usable = valid & np.isfinite(times) & np.all(np.isfinite(pos), axis=-1)
    counts = usable.sum(axis=-1)
    need = 1 + min_dof
    if np.any(counts < need):
        bad = tuple(int(i) for i in np.argwhere(counts < need)[0])
        where = f"[batch {bad}]" if bad else ""
        raise PerceptionError(
            f"samples.valid{where}", int(counts[bad]),
            f"too few usable samples: need at least {need} valid, finite samples for order 0 "
            f"with min_dof={min_dof}",
        )


@partial(jax.jit, static_argnames=("max_order", "rule", "robust", "min_dof", "lookahead"))
def _fit_batch(times, positions, valid, sigma, alpha, reject, ambiguity, *, max_order, rule,
               robust, min_dof, lookahead):
    fit = partial(fit_track, max_order=max_order, rule=rule, robust=robust, min_dof=min_dof,
                  lookahead=lookahead)
    return jax.vmap(lambda t, p, v: fit(t, p, v, sigma, alpha=alpha, reject=reject,
                                        ambiguity=ambiguity))(
        times, positions, valid
    )


def fit_samples(samples: Samples, sigma: ArrayLike, *, max_order: int = 2, rule: str = "lrt",
                alpha: float = 0.01, robust: bool = True, reject: float = 5.0, min_dof: int = 3,
                lookahead: int = 2, ambiguity: bool = False) -> TrackFit:
    """Checked, jitted :func:`fit_track` over any leading batch axes of ``samples``."""
    check_fit_input(samples, sigma, max_order=max_order, rule=rule, alpha=alpha, reject=reject,
                    min_dof=min_dof, lookahead=lookahead)
    pos = jnp.asarray(samples.positions)
    batch = pos.shape[:-2]
    m = pos.shape[-2]
    flat = _fit_batch(
        jnp.reshape(jnp.asarray(samples.times, pos.dtype), (-1, m)),
        jnp.reshape(pos, (-1, m, 3)),
        jnp.reshape(jnp.asarray(samples.valid, bool), (-1, m)),
        jnp.asarray(sigma, pos.dtype),
        jnp.asarray(alpha, pos.dtype),
        jnp.asarray(reject, pos.dtype),
        jnp.asarray(ambiguity, bool),
        max_order=max_order, rule=rule, robust=robust, min_dof=min_dof, lookahead=lookahead,
    )
    return jax.tree_util.tree_map(lambda x: jnp.reshape(x, batch + x.shape[1:]), flat)


def predict(fit: TrackFit, t: ArrayLike) -> tuple[jax.Array, jax.Array]:
    """Predicted centre ``(N, 3)`` metres and standard deviation ``(N,)`` metres at times ``t``.

    The standard deviation is ``sqrt(sum_axis phi^T cov phi)``, as in ``nlp.obstacle_safety``.
    """
    t = jnp.asarray(t, fit.coeffs.dtype)
    phi = powers(t, fit.coeffs.shape[-1])
    mean = phi @ fit.coeffs.T
    var = jnp.einsum("nd,ade,ne->n", phi, fit.cov, phi)
    return mean, jnp.sqrt(jnp.maximum(var, 0.0))


def track_velocity(fit: TrackFit, t: ArrayLike) -> jax.Array:
    """Predicted velocity ``(N, 3)`` m/s at times ``t`` (seconds)."""
    t = jnp.asarray(t, fit.coeffs.dtype)
    d = fit.coeffs.shape[-1]
    k = jnp.arange(1, d, dtype=t.dtype)
    return powers(t, d - 1) @ (fit.coeffs[:, 1:] * k).T
