"""The mission runner's settings (:class:`MissionOptions`) and their check
(:func:`check_options`): a typed error naming the first option the runner cannot use."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import MissionOptionsError
from ..perception.safety import SafetyParams
from ..solver.solution import SolverOptions


@dataclasses.dataclass(frozen=True)
class MissionOptions:
    """Settings of the mission runner.

    Attributes:
      nstep: collocation points of every solve (one compiled shape per room type).
      a, b: cost weights (None: the scenario's).
      seed: sensor noise seed.
      pad_prisms: prism slots P (None: ``max(ROOM_PAD, prisms)``). pad_obstacles: slots K.
      sense_period: in-flight sampling period, s (None: ``1 / sensing.rate_hz``).
      inflation: multiple of the prediction's standard deviation added to the safety distance.
      refit_period: in flight, every this many seconds the tracks are re-fitted and the
        remaining plan re-checked against the new prediction (re-planned on a conflict);
        ``None`` disables it (then only corridor exits and new obstacles trigger a check).
      recheck_tolerance: in flight, the current plan counts as conflicting with a re-fitted
        prediction only when it intrudes by more than this, metres (plans touch the inflated
        safety distance, so a refit would otherwise re-plan on every noise-level change).
      safety: safety-distance formula parameters. spec_floor: floor the safety distance at the
        scenario's ``d_safety`` (the paper's 1 m). safety_buffer: metres added to that floor, so
        that the error of the fitted centre (~sigma / sqrt(samples)) cannot bring the true
        distance below the scenario's ``d_safety``.
      history_s: longest sample history a track fit uses (since the last detected change of
        motion), s; at least ``window_s`` (longer ones reveal slow accelerations).
      max_order: highest track polynomial order. fit_alpha: false-raise probability of the order
        test. fit_ambiguity: predict an axis fitted below ``max_order`` with the next order's
        covariance plus the two fits' disagreement (``ambiguity`` of
        :func:`jaxavoid.perception.tracking.fit_track`). Off by default (``bench/closed_loop.py
        --fit-ambiguity``: wider margins, not fewer collisions, more fallbacks).
      corridor_sigmas, corridor_margin, corridor_hits: corridor test (runner's docstring; one
        hit: a 4-sigma miss per axis is ~1e-4 per sample, and a false exit costs one refit).
      replan_policy: ``"conflict"`` re-plans after a corridor exit only when the remaining plan
        conflicts with the new prediction; ``"always"`` re-plans after every exit.
      occlusion: prisms block the sensors' line of sight (off by default, as in the paper).
        dropout_prob: sensor dropouts.
      hold_s: hover time of the fallback before re-sensing (None: ``window_s``).
      max_retries: fallback retries before aborting. brake_decel: m/s^2 (None: ``a_max``).
      starts: ``"auto"``: the scheduled line bent slightly to the side that passes behind the
        obstacle (and in 3D also one bent upward; the best verified solution is flown);
        ``"single"``: the scheduled line only (solver's own perturbation).
      max_time: mission time limit, s.
      solver: solver options (None: defaults).
      preflight: ``"refuse"`` raises :class:`~jaxavoid.errors.PreflightError` for a route that
        fails :func:`jaxavoid.world.preflight.preflight`; ``"plan"`` detours legs through prisms.
      dynamics: ``"kinematic"`` (the UAV is where its plan says) or ``"mujoco"`` (a simulated
        quadrotor tracks the plans, see :mod:`.uav`). vehicle: with ``"mujoco"``, a vehicle
        file's path or a :class:`~jaxavoid.dynamics.Vehicle` (None: the default quadrotor).
      smoothness: the NLP's smoothness weight (:attr:`~jaxavoid.problem.Config.smoothness`).
    """

    nstep: int = 40
    a: float | None = None
    b: float | None = None
    seed: int = 0
    pad_prisms: int | None = None
    pad_obstacles: int = 4
    sense_period: float | None = None
    inflation: float = 1.0
    refit_period: float | None = 0.5
    recheck_tolerance: float = 0.05
    safety: SafetyParams = SafetyParams()
    spec_floor: bool = True
    safety_buffer: float = 0.05
    history_s: float = 6.0
    max_order: int = 2
    fit_alpha: float = 0.01
    fit_ambiguity: bool = False
    corridor_sigmas: float = 4.0
    corridor_margin: float = 0.1
    corridor_hits: int = 1
    replan_policy: str = "conflict"
    occlusion: bool = False
    dropout_prob: float = 0.0
    hold_s: float | None = None
    max_retries: int = 3
    brake_decel: float | None = None
    starts: str = "auto"
    max_time: float = 120.0
    solver: SolverOptions | None = None
    preflight: str = "refuse"
    dynamics: str = "kinematic"
    vehicle: object = None
    smoothness: float = 0.0


_CHOICES = {"replan_policy": ("conflict", "always"), "starts": ("auto", "single"),
            "preflight": ("refuse", "plan"), "dynamics": ("kinematic", "mujoco")}
_POSITIVE = ("nstep", "sense_period", "history_s", "corridor_hits", "max_time", "brake_decel")
_INTEGER = ("nstep", "pad_obstacles", "corridor_hits", "max_retries")
_NON_NEGATIVE = ("inflation", "recheck_tolerance", "safety_buffer", "corridor_sigmas",
                 "corridor_margin", "dropout_prob", "hold_s", "max_retries", "smoothness")


def check_options(options: MissionOptions) -> None:
    """Raises :class:`~jaxavoid.errors.MissionOptionsError` naming the first option the runner
    cannot use (an unknown choice, a count that is not an integer, or a number out of range;
    None means the default)."""
    for field, allowed in _CHOICES.items():
        value = getattr(options, field)
        if value not in allowed:
            raise MissionOptionsError(f"options.{field}", value,
                                      "must be " + " or ".join(map(repr, allowed)))
    for field in _INTEGER:
        value = getattr(options, field)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise MissionOptionsError(f"options.{field}", value, "must be an integer")
    for field in _POSITIVE + _NON_NEGATIVE:
        value = getattr(options, field)
        if value is None:
            continue
        low = "> 0" if field in _POSITIVE else ">= 0"
        if not (math.isfinite(value) and (value > 0 if field in _POSITIVE else value >= 0)):
            raise MissionOptionsError(f"options.{field}", value, f"must be finite and {low}")
