"""Predicted obstacles on the host: the numpy view of :class:`~jaxavoid.problem.Obstacles`.

A :class:`Prediction` holds K fitted polynomials with their coefficient covariance in a clock
of the caller's choice (the mission's: mission time ``T``, with the fit's time 0 at ``t_ref``).
Its centres, standard deviations and safety distances follow the same formulas as
:func:`jaxavoid.nlp.obstacle_positions` and :func:`jaxavoid.nlp.obstacle_safety`, in numpy.
Units are metres and seconds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..nlp.numerics import powers
from ..problem import Obstacles


@dataclasses.dataclass(frozen=True)
class Prediction:
    """Predicted obstacles: centre ``sum_i coeffs[k, a, i] (T - t_ref)^i``, metres.

    The safety distance is ``d_safety[k] + inflation[k] * sigma_k(T)`` with
    ``sigma_k^2 = sum_a phi^T cov[k, a] phi``.

    Attributes:
      t_ref: time of the polynomials' origin, s.
      coeffs: ``(K, 3, D)`` monomial coefficients, m / s^i.
      cov: ``(K, 3, D, D)`` their covariance per axis.
      d_safety: ``(K,)`` safety distances, m. inflation: ``(K,)`` multiples of sigma.
      mask: ``(K,)`` bool, active slots. names: the obstacles' names, one per slot used.
    """

    t_ref: float
    coeffs: np.ndarray
    cov: np.ndarray
    d_safety: np.ndarray
    inflation: np.ndarray
    mask: np.ndarray
    names: tuple = ()

    @classmethod
    def from_obstacles(cls, obstacles: Obstacles, t_ref: float,
                       names: Sequence[str] = ()) -> Prediction:
        """From :class:`~jaxavoid.problem.Obstacles` whose time 0 is ``t_ref`` s."""
        return cls(
            t_ref=float(t_ref),
            coeffs=np.asarray(obstacles.coeffs, float),
            cov=np.asarray(obstacles.cov, float),
            d_safety=np.asarray(obstacles.d_safety, float),
            inflation=np.asarray(obstacles.inflation, float),
            mask=np.asarray(obstacles.mask, bool),
            names=tuple(names),
        )

    def _phi(self, T: ArrayLike, ncoef: int) -> np.ndarray:
        return powers(np.atleast_1d(np.asarray(T, float)) - self.t_ref, ncoef)

    def centres(self, T: ArrayLike) -> np.ndarray:
        """``(n, K, 3)`` predicted centres, m, at times ``T`` ``(n,)`` s."""
        return np.einsum("kad,nd->nka", self.coeffs, self._phi(T, self.coeffs.shape[-1]))

    def sigma(self, T: ArrayLike) -> np.ndarray:
        """``(n, K)`` standard deviation of the predicted centre (all axes together), m."""
        phi = self._phi(T, self.coeffs.shape[-1])
        var = np.einsum("nd,kade,ne->nk", phi, self.cov, phi)
        return np.sqrt(np.maximum(var, 0.0))

    def safety(self, T: ArrayLike) -> np.ndarray:
        """``(n, K)`` safety distance in force at times ``T``, m."""
        return self.d_safety[None] + self.inflation[None] * self.sigma(T)

    def velocity(self, T: ArrayLike) -> np.ndarray:
        """``(n, K, 3)`` predicted velocity at times ``T``, m/s."""
        d = self.coeffs.shape[-1]
        if d < 2:
            return np.zeros((np.atleast_1d(T).shape[0],) + self.coeffs.shape[:2])
        deriv = self.coeffs[..., 1:] * np.arange(1, d)
        return np.einsum("kad,nd->nka", deriv, self._phi(T, d - 1))


def axis_prediction(coeffs: np.ndarray, cov: np.ndarray, t_ref: float,
                   T: float) -> tuple[np.ndarray, np.ndarray]:
    """One track's predicted centre ``(3,)`` m and per-axis variance ``(3,)`` m^2 at time ``T``.

    ``coeffs (3, D)`` and ``cov (3, D, D)`` are the track's fit with time 0 at ``t_ref`` s.
    """
    phi = powers(T - t_ref, coeffs.shape[-1])
    return coeffs @ phi, np.einsum("d,ade,e->a", phi, cov, phi)
