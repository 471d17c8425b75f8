"""Perception: ground-truth motions, the sensor model, track fitting, safety distances, conflicts.

In: obstacle motions (or sensor samples) and the UAV's leg. Out: fitted tracks and
:class:`~jaxavoid.problem.Obstacles` (polynomials, covariance, safety distances) for the NLP.
"""

from .motion import (
    Motion as Motion,
    motion_from_spec as motion_from_spec,
    stack_motions as stack_motions,
)
from .pipeline import (
    Perception as Perception,
    find_conflict as find_conflict,
    perceive as perceive,
    scenario_perception as scenario_perception,
)
from .safety import (
    Conflict as Conflict,
    SafetyParams as SafetyParams,
    detect_conflict as detect_conflict,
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
