"""The world the UAV flies in: room and scenario files (TOML), and routes between waypoints.

In: TOML files, or a :class:`RoomSpec` and waypoints. Out: :class:`Scenario` objects that build
:class:`~jaxavoid.problem.Problem` pytrees, and voxel A* routes (:func:`plan_route`).
"""

from .route import PlannedRoute as PlannedRoute, plan_route as plan_route
from .scenario import (
    PAPER_CASES as PAPER_CASES,
    SCENARIO_DIR as SCENARIO_DIR,
    ObstacleSpec as ObstacleSpec,
    Prism as Prism,
    RoomSpec as RoomSpec,
    Route as Route,
    Scenario as Scenario,
    load_room as load_room,
    load_scenario as load_scenario,
    paper_scenarios as paper_scenarios,
    save_room as save_room,
)
