"""A dense check of a plan, in numpy, independent of the solver's constraints and verifier.

The plan is flown straight at constant speed between its nodes. :func:`dense_check` samples
every segment at ``samples`` points in time and measures, at each sample, the signed distance
to every inflated prism, the height band and the distance to every obstacle's predicted
centre against its safety distance (``d_safety + inflation * sigma(t)``). It shares no code
with :mod:`jaxavoid.nlp` or :mod:`jaxavoid.nlp.verifier` (the point-box distance is the
mission's numpy one, :func:`jaxavoid.mission.geometry.point_box_distance`): a campaign counts a
CONVERGED plan that fails it as a false success.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ..mission.geometry import point_box_distance


class DenseReport(NamedTuple):
    """Smallest margins over the samples, metres (negative: violated).

    Attributes:
      prism: smallest signed distance to an inflated prism (inf without prisms).
      band: smallest of ``z`` and ``h_max - z``.
      obstacle: smallest ``distance - safety distance`` (inf without obstacles).
    """

    prism: float
    band: float
    obstacle: float

    def passed(self, tol: float) -> bool:
        """Every margin above ``-tol`` metres."""
        return min(self.prism, self.band, self.obstacle) >= -tol


def dense_check(problem: object, positions: ArrayLike, tf: float,
                samples: int = 32) -> DenseReport:
    """Margins of one plan (``positions (nstep, 3)`` m, ``tf`` s) for one unbatched
    :class:`~jaxavoid.problem.Problem` with numpy (or array-like) leaves."""
    p = np.asarray(positions, float)
    n = p.shape[0]
    s = np.linspace(0.0, 1.0, samples, endpoint=False)
    pts = (p[:-1, None, :] + s[None, :, None] * (p[1:] - p[:-1])[:, None, :]).reshape(-1, 3)
    pts = np.concatenate([pts, p[-1:]])
    t = np.concatenate([(np.arange(n - 1)[:, None] + s[None, :]).reshape(-1), [n - 1]])
    t = t * float(tf) / (n - 1)
    room = problem.room
    mask = np.asarray(room.mask, bool)
    prism = np.inf
    if mask.any():
        c = np.asarray(room.centers, float)[mask]
        h = np.asarray(room.halves, float)[mask] + float(room.clearance)
        prism = float(np.min(point_box_distance(pts[:, None, :], c[None], h[None])))
    band = float(np.min(np.minimum(pts[:, 2], float(room.h_max) - pts[:, 2])))
    obs = problem.obstacles
    omask = np.asarray(obs.mask, bool)
    obstacle = np.inf
    if omask.any():
        coeffs = np.asarray(obs.coeffs, float)[omask]  # (K, 3, D)
        cov = np.asarray(obs.cov, float)[omask]  # (K, 3, D, D)
        phi = t[:, None] ** np.arange(coeffs.shape[-1])[None, :]  # (S, D)
        centres = np.einsum("kad,sd->ska", coeffs, phi)
        var = np.einsum("sd,kade,se->sk", phi, cov, phi)
        safety = (np.asarray(obs.d_safety, float)[omask][None]
                  + np.asarray(obs.inflation, float)[omask][None] * np.sqrt(np.maximum(var, 0)))
        dist = np.linalg.norm(pts[:, None, :] - centres, axis=-1)
        obstacle = float(np.min(dist - safety))
    return DenseReport(prism=prism, band=band, obstacle=obstacle)
