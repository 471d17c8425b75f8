"""Grouped settings of the Monte Carlo studies (:func:`jaxavoid.batch.collision_curve`).

:class:`MonteCarloSettings` holds what a study fixes besides its (sigma, k) grid and its lane
scheduling, with three groups: :class:`Perturbation` (how the true obstacles differ from the
scenario), :class:`SensorFaults` (the sensor besides its noise level) and :class:`Scoring`
(which safety distance, how outcomes are counted). All are frozen; :meth:`with_fields` replaces
settings by name, so ``collision_curve(..., size_sd=0.1)`` still reads as before.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ..errors import InvalidProblemError
from ..perception.safety import SafetyParams


@dataclasses.dataclass(frozen=True)
class Perturbation:
    """How each draw's true obstacles differ from the scenario's.

    Attributes:
      size_sd: relative standard deviation of the radius.
      speed_sd: relative standard deviation of the speed (the path is walked faster or slower).
      delay_sd: standard deviation of the start delay, s.
    """

    size_sd: float = 0.0
    speed_sd: float = 0.0
    delay_sd: float = 0.0


@dataclasses.dataclass(frozen=True)
class SensorFaults:
    """The sensor's imperfections besides each setting's noise level.

    Attributes:
      sigma_floor: smallest noise level the fit assumes, m (so ``sigma = 0`` can be fitted).
      dropout_prob: probability that a sample is lost.
      outlier_prob: probability that a kept sample is an outlier; outlier_magnitude: its jump, m.
    """

    sigma_floor: float = 1e-6
    dropout_prob: float = 0.0
    outlier_prob: float = 0.0
    outlier_magnitude: float = 1.0


@dataclasses.dataclass(frozen=True)
class Scoring:
    """Which safety distance plans and scores use, and how outcomes are counted.

    Attributes:
      safety: ``"spec"`` (the scenario's d_safety) or ``"formula"`` (perception's formula).
      params: the formula's parameters (its ``uav_radius`` also sets the collision test).
      tol: distance tolerance of the violation test, m.
      ci: ``"wilson"`` or ``"clopper-pearson"``; level: the intervals' confidence level.
    """

    safety: str = "spec"
    params: SafetyParams = SafetyParams()
    tol: float = 1e-4
    ci: str = "wilson"
    level: float = 0.95


@dataclasses.dataclass(frozen=True)
class MonteCarloSettings:
    """Everything a Monte Carlo study fixes besides its grid and its scheduling.

    Attributes:
      seed: base PRNG seed. nstep: collocation points. a, b: cost weights (None: the
      scenario's). dtype: floating point type. keep_plans: return every draw's plan.
      fit_ambiguity: the track fit's ``ambiguity`` (see :mod:`jaxavoid.perception.tracking`).
      perturbation, sensor, scoring: the grouped settings above.
    """

    seed: int = 0
    nstep: int = 50
    a: float | None = None
    b: float | None = None
    dtype: str = "float64"
    keep_plans: bool = True
    fit_ambiguity: bool = False
    perturbation: Perturbation = Perturbation()
    sensor: SensorFaults = SensorFaults()
    scoring: Scoring = Scoring()

    def with_fields(self, **fields: Any) -> MonteCarloSettings:
        """A copy with settings replaced by their field names, of this class or of a group
        (``size_sd=0.1`` sets ``perturbation.size_sd``).

        Raises:
          InvalidProblemError: a name that is no field of any group.
        """
        groups = {g: getattr(self, g) for g in ("perturbation", "sensor", "scoring")}
        top, inner = {}, {g: {} for g in groups}
        for name, value in fields.items():
            owner = [g for g, obj in groups.items() if name in _field_names(obj)]
            if owner:
                inner[owner[0]][name] = value
            elif name in _field_names(self):
                top[name] = value
            else:
                raise InvalidProblemError("settings", name, "no Monte Carlo setting of that name")
        top.update({g: dataclasses.replace(groups[g], **v) for g, v in inner.items() if v})
        return dataclasses.replace(self, **top)


def _field_names(obj) -> set:
    return {f.name for f in dataclasses.fields(obj)}
