"""The mission: the paper's Figure 1 decision tree flown in closed loop.

In: a :class:`~jaxavoid.world.Scenario` and :class:`MissionOptions`. Out: a
:class:`MissionResult` (flown path, plans, decisions, clearances, report).
Parts: ``options`` (the settings), ``setup`` (what a mission fixes), ``tracks`` (sampling,
corridor test, fitting), ``planner`` (starts and solves), ``plan`` (plan state), ``runner``
(fly, decide, fall back),
``fallback`` (the brake or evasive stop of a fallback),
``summary`` (result and scores), ``geometry`` (distances, braking), ``log`` (records),
``uav`` (the kinematic or simulated UAV), ``pool`` (many missions in several processes).
"""

from .plan import PlanKind as PlanKind
from .pool import run_missions as run_missions
from .runner import (
    MissionOptions as MissionOptions,
    MissionStatus as MissionStatus,
    check_options as check_options,
    run_mission as run_mission,
    warmup as warmup,
    warmup_tracks as warmup_tracks,
)
from .summary import MissionResult as MissionResult
