"""Perception: ground-truth motions, the sensor model, track fitting, safety distances, conflicts.

In: obstacle motions (or sensor samples) and the UAV's leg or path. Out: fitted tracks,
:class:`~jaxavoid.problem.Obstacles` (polynomials, covariance, safety distances) for the NLP,
their host-side :class:`Prediction`, and :class:`Conflict` reports from the one conflict checker.
"""

from .conflict import (
    Conflict as Conflict,
    closest_approach as closest_approach,
    detect_conflict as detect_conflict,
    find_conflict as find_conflict,
    leg_margins as leg_margins,
    path_conflict as path_conflict,
)
from .motion import (
    Motion as Motion,
    motion_from_spec as motion_from_spec,
    stack_motions as stack_motions,
)
from .pipeline import (
    Perception as Perception,
    fit_all as fit_all,
    perceive as perceive,
    scenario_motions as scenario_motions,
    scenario_perception as scenario_perception,
    sense_all as sense_all,
    sense_and_fit as sense_and_fit,
    sensing_window as sensing_window,
)
from .prediction import Prediction as Prediction
from .safety import (
    SafetyParams as SafetyParams,
    obstacles_from_tracks as obstacles_from_tracks,
    safety_distance as safety_distance,
)
from .sensor import (
    Samples as Samples,
    SensorModel as SensorModel,
    make_sensor as make_sensor,
    simulate as simulate,
)
from .tracking import (
    TrackFit as TrackFit,
    fit_samples as fit_samples,
    fit_track as fit_track,
    predict as predict,
)
