"""jaxavoid: JAX-accelerated batch trajectory optimisation for indoor UAV obstacle avoidance.

Units are metres and seconds; trajectories are ``(nstep, 3)`` arrays with time first.
"""

from . import nlp as nlp
from .errors import (
    InvalidProblemError as InvalidProblemError,
    JaxavoidError as JaxavoidError,
    PerceptionError as PerceptionError,
    RouteError as RouteError,
    ScanError as ScanError,
    ScenarioFileError as ScenarioFileError,
    SolveError as SolveError,
)
from .problem import (
    Config as Config,
    Leg as Leg,
    Limits as Limits,
    Obstacles as Obstacles,
    Problem as Problem,
    Room as Room,
    Weights as Weights,
    make_leg as make_leg,
    make_obstacles as make_obstacles,
    make_problem as make_problem,
    make_room as make_room,
)
from .scenario import (
    Scenario as Scenario,
    load_room as load_room,
    load_scenario as load_scenario,
    paper_scenarios as paper_scenarios,
    save_room as save_room,
)
from .solution import (
    STATUS_MESSAGES as STATUS_MESSAGES,
    Solution as Solution,
    SolverOptions as SolverOptions,
    Status as Status,
)
from .solver import solve as solve
from .validate import check_problem as check_problem
from .verify import VerifyReport as VerifyReport, verify as verify

# Heavy optional parts (open3d, scipy) load on first use.
_LAZY = {
    "scan_to_room": "scan",
    "ScanParams": "scan",
    "ScanResult": "scan",
    "read_cloud": "scan",
    "write_cloud": "scan",
    "detect_obstacles": "detect",
    "Detection": "detect",
    "plan_route": "route",
    "PlannedRoute": "route",
    "Motion": "motion",
    "motion_from_spec": "motion",
    "SensorModel": "sensor",
    "make_sensor": "sensor",
    "simulate": "sensor",
    "TrackFit": "tracking",
    "fit_track": "tracking",
    "fit_samples": "tracking",
    "predict": "tracking",
    "SafetyParams": "safety",
    "safety_distance": "safety",
    "obstacles_from_tracks": "safety",
    "Conflict": "safety",
    "detect_conflict": "safety",
    "find_conflict": "perception",
    "perceive": "perception",
    "scenario_perception": "perception",
    "solve_batch": "batch",
    "sweep": "batch",
    "montecarlo": "batch",
    "collision_curve": "batch",
    "multistart": "batch",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'jaxavoid' has no attribute {name!r}")
