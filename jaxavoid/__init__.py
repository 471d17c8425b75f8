"""jaxavoid: JAX-accelerated batch trajectory optimisation for indoor UAV obstacle avoidance.

Units are metres and seconds; trajectories are ``(nstep, 3)`` arrays with time first.
"""

from . import nlp as nlp
from .cache import enable_compilation_cache as enable_compilation_cache
from .errors import (
    DemonstrationFileError as DemonstrationFileError,
    InvalidProblemError as InvalidProblemError,
    JaxavoidError as JaxavoidError,
    PerceptionError as PerceptionError,
    PrecisionError as PrecisionError,
    PreflightError as PreflightError,
    RouteError as RouteError,
    ScanError as ScanError,
    ScenarioFileError as ScenarioFileError,
    SolveError as SolveError,
    UnsafeExportError as UnsafeExportError,
)
from .nlp import VerifyReport as VerifyReport, verify as verify
from .problem import (
    Config as Config,
    Leg as Leg,
    Limits as Limits,
    Obstacles as Obstacles,
    Paths as Paths,
    Problem as Problem,
    Room as Room,
    Weights as Weights,
    make_leg as make_leg,
    make_obstacles as make_obstacles,
    make_paths as make_paths,
    make_problem as make_problem,
    make_room as make_room,
)
from .solver import solve as solve
from .solver.solution import (
    STATUS_MESSAGES as STATUS_MESSAGES,
    Solution as Solution,
    SolverOptions as SolverOptions,
    Status as Status,
)
from .validate import check_problem as check_problem
from .world.scenario import (
    Scenario as Scenario,
    load_room as load_room,
    load_scenario as load_scenario,
    paper_scenarios as paper_scenarios,
    save_room as save_room,
)

# Heavy optional parts (open3d, scipy) load on first use.
_LAZY = {
    "scan_to_room": "scan",
    "ScanParams": "scan",
    "ScanResult": "scan",
    "read_cloud": "scan",
    "write_cloud": "scan",
    "detect_obstacles": "scan.detect",
    "Detection": "scan.detect",
    "plan_route": "world.route",
    "PlannedRoute": "world.route",
    "Motion": "perception.motion",
    "motion_from_spec": "perception.motion",
    "SensorModel": "perception.sensor",
    "make_sensor": "perception.sensor",
    "simulate": "perception.sensor",
    "TrackFit": "perception.tracking",
    "fit_track": "perception.tracking",
    "fit_samples": "perception.tracking",
    "predict": "perception.tracking",
    "SafetyParams": "perception.safety",
    "safety_distance": "perception.safety",
    "obstacles_from_tracks": "perception.safety",
    "Conflict": "perception.conflict",
    "detect_conflict": "perception.conflict",
    "find_conflict": "perception.conflict",
    "perceive": "perception.pipeline",
    "scenario_perception": "perception.pipeline",
    "solve_batch": "batch",
    "sweep": "batch",
    "montecarlo": "batch",
    "collision_curve": "batch",
    "multistart": "batch",
    "sensitivity": "derivatives",
    "SensitivityReport": "derivatives",
    "fit_weights": "derivatives",
    "WeightFit": "derivatives",
    "tune_inflation": "derivatives",
    "InflationTuning": "derivatives",
    "run_mission": "mission",
    "MissionOptions": "mission",
    "MissionResult": "mission",
}


_LAZY_MODULES = {"reference": "solver.reference", "batch": "batch", "mission": "mission",
                 "perception": "perception", "world": "world", "scan": "scan", "output": "output",
                 "derivatives": "derivatives"}


def __getattr__(name):
    if name in _LAZY_MODULES:
        import importlib

        return importlib.import_module(f".{_LAZY_MODULES[name]}", __name__)
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'jaxavoid' has no attribute {name!r}")
