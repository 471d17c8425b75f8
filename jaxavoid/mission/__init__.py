"""The mission: the paper's Figure 1 decision tree flown in closed loop.

In: a :class:`~jaxavoid.world.Scenario` and :class:`MissionOptions`. Out: a
:class:`MissionResult` (flown path, plans, decisions, clearances, report).
"""

from .runner import (
    MissionOptions as MissionOptions,
    MissionResult as MissionResult,
    run_mission as run_mission,
)
