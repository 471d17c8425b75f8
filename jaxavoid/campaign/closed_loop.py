"""Closed-loop campaign: many missions flown through the mission runner, scored from the truth.

:func:`fly` flies one mission (a scenario at a sensor noise level and seed, its ground truth
changed by a :class:`~jaxavoid.campaign.deviations.Deviation`) and scores it into an
:class:`Outcome`. :func:`summarize` counts outcomes per group with binomial confidence
intervals. The counts, per mission, from the obstacles' true motion over continuous time (the
flown path against every obstacle, :func:`jaxavoid.mission.geometry.true_min_distance`):

* **collision**: a true centre distance below the contact distance, the UAV's radius
  (``MissionOptions.safety.uav_radius``) plus the obstacle's; or a prism penetrated;
* **violation**: a true distance below the scenario's safety distance ``d_safety`` (the
  mission's :attr:`~jaxavoid.mission.MissionResult.safe`);
* **near miss**: no violation, but within :data:`NEAR_MISS` m of ``d_safety``.

A violation gets a cause (:func:`cause`): a change of the obstacle's motion too late for any
planner (``"inside the reaction time"``), one the runner noticed too late (``"late
detection"``), or ``"unexplained"``: a defect to be fixed.

A collision or violation after a deviation also gets the verdict of
:func:`jaxavoid.campaign.oracle.oracle`, flown from the UAV's state :data:`DETECTION_SAMPLES`
sensor periods after the change with the true motion known: ``"unavoidable"`` (certified: no
flight within ``a_max`` keeps the distance), ``"avoidable"`` (a maneuver keeps it: the
runner's reaction is to blame) or ``"undecided"``. A collision also gets the oracle's best
margin, and its verdict from the runner's first reaction to the change: a collision that is
certified unavoidable there was lost to the detection, not to the reaction.
"""

from __future__ import annotations

import dataclasses
import math
import traceback
from collections.abc import Sequence

import numpy as np

from ..mission import MissionOptions, MissionResult, run_mission
from ..mission.setup import maneuver_origin
from ..world.scenario import Scenario
from .deviations import Deviation, deviate
from .oracle import oracle, oracles

NEAR_MISS = 0.25
"""Margin above ``d_safety`` within which a closest approach counts as a near miss, m."""
DETECTION_SAMPLES = 3
"""Sensor samples the runner needs to notice a change (corridor hits plus one), for
:func:`cause`."""


@dataclasses.dataclass(frozen=True)
class Outcome:
    """One mission's score (distances in metres, times in seconds of mission time).

    Attributes:
      scenario, sigma, seed: what was flown. kind: the deviation's kind, deviation: it in words.
      status: the mission's status (``completed``, ``aborted``, ``timeout``) or ``error``.
      collision, violation, near_miss: see the module docstring.
      min_margin: smallest true distance minus ``d_safety`` over the obstacles (inf without).
      min_contact_margin: smallest true distance minus the contact distance.
      closest_time: mission time of the smallest margin.
      prism_clearance: smallest clearance to a counted prism (negative: penetrated).
      fallbacks, replans, solves: fallback brakes, plans flown after the first one, solves.
      fallback_modes: the mode of every fallback brake (``along path``, ``straight``,
        ``evade ...``).
      cause_class, cause: why a violation happened (:func:`cause`: one of :data:`CAUSES` and
        an explanation), empty otherwise.
      wall_s: seconds the simulation took. error: the message of an ``error`` status.
      oracle_contact, oracle_safety: for a collision (a violation) after a deviation, the
        oracle's verdict on keeping the contact distance (``d_safety``); empty otherwise.
      oracle_contact_margin: for a collision, the oracle's best margin on the contact distance,
        m (an avoidable one keeps contact by this much; nan otherwise).
      oracle_contact_noticed: for a collision, the oracle's contact verdict from the runner's
        first reaction to the change (:func:`cause`'s notice; ``"unnoticed"`` without one):
        ``"unavoidable"`` there puts the collision on the detection, not on the reaction.
    """

    scenario: str
    sigma: float
    seed: int
    kind: str
    deviation: str
    status: str
    collision: bool
    violation: bool
    near_miss: bool
    min_margin: float
    min_contact_margin: float
    closest_time: float
    prism_clearance: float
    fallbacks: int
    replans: int
    solves: int
    fallback_modes: tuple
    cause_class: str
    cause: str
    wall_s: float
    error: str = ""
    oracle_contact: str = ""
    oracle_safety: str = ""
    oracle_contact_margin: float = math.nan
    oracle_contact_noticed: str = ""


def with_sigma(scenario: Scenario, sigma: float) -> Scenario:
    """``scenario`` with sensor noise ``sigma`` m per axis."""
    return dataclasses.replace(scenario, sensing=dataclasses.replace(scenario.sensing,
                                                                     sigma=float(sigma)))


VERDICTS = ("unavoidable", "avoidable", "undecided", "")
"""Oracle verdicts of a collision or violation (empty: not checked, no deviation)."""
CAUSES = ("inside the reaction time", "late detection", "unexplained")
"""Classes of a safety-distance violation (see :func:`cause`)."""


def _noticed(events: Sequence[dict], after: float) -> float | None:
    """Mission time of the runner's first reaction to a change at ``after`` s: a corridor exit,
    a predicted conflict or a new obstacle (None: none)."""
    for e in events:
        if e["time"] < after - 1e-9:
            continue
        if e["event"] in ("corridor_exit", "new_obstacle") or (
                e["event"] == "conflict_check" and e.get("conflict")):
            return float(e["time"])
    return None


def cause(scenario: Scenario, deviation: Deviation, closest_time: float,
          options: MissionOptions, events: Sequence[dict] = ()) -> tuple[str, str]:
    """``(class, explanation)`` of a safety-distance violation at mission time
    ``closest_time``, one of :data:`CAUSES`:

    * ``"inside the reaction time"``: from the obstacle's change to the closest approach there
      was less than the reaction time: :data:`DETECTION_SAMPLES` sensor periods to notice it
      plus the time to brake from ``v_max`` at ``a_max``. No planner can avoid it;
    * ``"late detection"``: a prompt detection would have left enough time, but the runner
      noticed the change (its first corridor exit, conflict or new track in ``events``) less
      than the braking time before the closest approach;
    * ``"unexplained"``: no change, or one noticed with time to brake: a defect to fix.
    """
    if deviation.kind == "none":
        return "unexplained", "no deviation: the prediction failed at this noise level"
    period = options.sense_period or 1.0 / scenario.sensing.rate_hz
    brake = scenario.v_max / scenario.a_max
    reaction = DETECTION_SAMPLES * period + brake
    changed = maneuver_origin(scenario) + deviation.time
    lead = closest_time - changed
    noticed = _noticed(events, changed)
    seen = "never noticed" if noticed is None else f"noticed {noticed - changed:.2f} s after it"
    text = (f"{deviation.describe()}, {lead:.2f} s before the closest approach, {seen}; "
            f"reaction time {reaction:.2f} s, braking {brake:.2f} s")
    if lead < reaction:
        return "inside the reaction time", text
    if noticed is None or closest_time - noticed < brake:
        return "late detection", text
    return "unexplained", text


def score(result: MissionResult, options: MissionOptions) -> dict:
    """Collision, violation and near-miss flags and margins of a flown mission."""
    uav = options.safety.uav_radius
    margin, contact, when = math.inf, math.inf, math.nan
    for d, spec in zip(result.obstacle_distances, result.scenario.obstacles, strict=True):
        m = d["min_distance"] - d["d_safety_spec"]
        contact = min(contact, d["min_distance"] - (uav + spec.radius))
        if m < margin:
            margin, when = m, d["time"]
    prisms = [p["min_clearance_distance"] for p in result.prism_distances if p["counts"]]
    prism = min(prisms, default=math.inf)
    violation = not result.safe
    return dict(collision=contact < 0.0 or prism < -1e-6, violation=violation,
                near_miss=not violation and margin < NEAR_MISS, min_margin=margin,
                min_contact_margin=contact, closest_time=when, prism_clearance=prism)


def oracle_answers(flown: Scenario, deviation: Deviation, result: MissionResult,
                   options: MissionOptions, collided: bool) -> dict:
    """The oracle's answers on a mission after ``deviation`` (empty without one):
    ``{"contact", "safety"}``, the :class:`~jaxavoid.campaign.oracle.Avoidance` of the contact
    distance and of ``d_safety`` from :data:`DETECTION_SAMPLES` sensor periods after the change,
    and, when the mission ``collided``, ``"contact_noticed"``: that of the contact distance from
    the runner's first reaction to it (None when it never reacted)."""
    if deviation.kind == "none" or not flown.obstacles:
        return {}
    period = options.sense_period or 1.0 / flown.sensing.rate_hz
    t_origin = maneuver_origin(flown)
    changed = t_origin + deviation.time
    contact = [options.safety.uav_radius + o.radius for o in flown.obstacles]
    safety = [o.d_safety for o in flown.obstacles]
    at_detection = oracles(flown, result.path, changed + DETECTION_SAMPLES * period,
                           np.array([contact, safety]), t_origin)
    answers = dict(contact=at_detection[0], safety=at_detection[1])
    if collided:
        noticed = _noticed(result.events, changed)
        answers["contact_noticed"] = None if noticed is None else oracle(
            flown, result.path, noticed, np.array(contact), t_origin)
    return answers


def fly(scenario: Scenario, sigma: float, seed: int, deviation: Deviation = Deviation(),
        options: MissionOptions | None = None) -> Outcome:
    """Flies ``scenario`` at noise ``sigma`` with sensor seed ``seed`` and its truth changed by
    ``deviation``, and scores it. A mission that raises is an ``error`` outcome (counted, not
    hidden), with the exception's type, message and innermost frame."""
    options = dataclasses.replace(options or MissionOptions(), seed=int(seed))
    flown = deviate(with_sigma(scenario, sigma), deviation)
    base = dict(scenario=scenario.name, sigma=float(sigma), seed=int(seed),
                kind=deviation.kind, deviation=deviation.describe())
    try:
        result = run_mission(flown, options)
    except Exception as e:  # noqa: BLE001 - a campaign counts every failure class
        return Outcome(**base, status="error", collision=False, violation=False,
                       near_miss=False, min_margin=math.nan, min_contact_margin=math.nan,
                       closest_time=math.nan, prism_clearance=math.nan, fallbacks=0,
                       replans=0, solves=0, fallback_modes=(), cause_class="", cause="",
                       wall_s=0.0,
                       error=f"{type(e).__name__}: {e} "
                             f"(in {traceback.extract_tb(e.__traceback__)[-1].name})")
    s = score(result, options)
    events = [e["event"] for e in result.events]
    why = cause(flown, deviation, s["closest_time"], options, result.events) \
        if s["violation"] else ("", "")
    answers = oracle_answers(flown, deviation, result, options, s["collision"]) \
        if s["violation"] or s["collision"] else {}
    hit = s["collision"] and bool(answers)
    noticed = answers.get("contact_noticed")
    return Outcome(**base, status=result.status, **s, fallbacks=events.count("fallback_brake"),
                   replans=max(events.count("fly_plan") - 1, 0), solves=len(result.solves),
                   fallback_modes=tuple(e["mode"] for e in result.events
                                        if e["event"] == "fallback_brake"),
                   cause_class=why[0], cause=why[1], wall_s=float(result.wall_time),
                   oracle_contact=answers["contact"].verdict if hit else "",
                   oracle_safety=answers["safety"].verdict if s["violation"] and answers
                   else "",
                   oracle_contact_margin=answers["contact"].best_margin if hit else math.nan,
                   oracle_contact_noticed=(noticed.verdict if noticed else "unnoticed")
                   if hit else "")


def summarize(outcomes: Sequence[Outcome], level: float = 0.95) -> dict:
    """Counts of a group of outcomes, with Wilson intervals on the collision and violation
    probabilities: ``{missions, collisions, violations, near_misses, completed, aborted,
    errors, fallbacks, replans_per_mission, causes: {cause class: violations},
    collision_oracle / violation_oracle: {oracle verdict: collisions / violations},
    collision_oracle_noticed: {verdict from the runner's notice: collisions},
    p_collision: (p, lo, hi), p_violation: ...,
    min_margin}``."""
    from ..batch.monte_carlo import binomial_ci

    n = len(outcomes)
    collisions = sum(o.collision for o in outcomes)
    violations = sum(o.violation for o in outcomes)

    def interval(k):
        lo, hi = binomial_ci(np.asarray([k]), np.asarray([max(n, 1)]), level)
        return (k / max(n, 1), float(lo[0]), float(hi[0]))

    margins = [o.min_margin for o in outcomes if math.isfinite(o.min_margin)]
    return dict(
        missions=n, collisions=collisions, violations=violations,
        near_misses=sum(o.near_miss for o in outcomes),
        completed=sum(o.status == "completed" for o in outcomes),
        aborted=sum(o.status == "aborted" for o in outcomes),
        timeouts=sum(o.status == "timeout" for o in outcomes),
        errors=sum(o.status == "error" for o in outcomes),
        fallbacks=sum(o.fallbacks for o in outcomes),
        replans_per_mission=sum(o.replans for o in outcomes) / max(n, 1),
        causes={c: sum(o.violation and o.cause_class == c for o in outcomes) for c in CAUSES},
        collision_oracle={v: sum(o.collision and o.oracle_contact == v for o in outcomes)
                          for v in VERDICTS},
        collision_oracle_noticed={v: sum(o.collision and o.oracle_contact_noticed == v
                                         for o in outcomes) for v in VERDICTS + ("unnoticed",)},
        violation_oracle={v: sum(o.violation and o.oracle_safety == v for o in outcomes)
                          for v in VERDICTS},
        p_collision=interval(collisions), p_violation=interval(violations),
        min_margin=min(margins, default=math.inf))
