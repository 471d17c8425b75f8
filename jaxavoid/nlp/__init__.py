"""The collocation NLP: cost and constraints, their structured linearization, the exact verifier.

In: a :class:`~jaxavoid.problem.Problem` and a decision vector ``x`` (interior points, then tf).
Out: cost, constraint margins (feasible when >= 0), Jacobian blocks, and an exact
:class:`VerifyReport` of a trajectory that is independent of the smoothed constraints.
"""

from .model import (
    INACTIVE as INACTIVE,
    Constraints as Constraints,
    accel_margin as accel_margin,
    constraints as constraints,
    cost as cost,
    duration_margin as duration_margin,
    end_clear_time as end_clear_time,
    end_hover_margin as end_hover_margin,
    height_margin as height_margin,
    horizontal_deviation as horizontal_deviation,
    initial_guess as initial_guess,
    node_margins as node_margins,
    num_variables as num_variables,
    objective as objective,
    obstacle_margin as obstacle_margin,
    obstacle_positions as obstacle_positions,
    obstacle_safety as obstacle_safety,
    pack as pack,
    path_margin as path_margin,
    path_positions as path_positions,
    prism_margin as prism_margin,
    prism_ratio as prism_ratio,
    scheduled_z as scheduled_z,
    second_differences as second_differences,
    segment_margins as segment_margins,
    segment_obstacle_margin as segment_obstacle_margin,
    segment_path_margin as segment_path_margin,
    segment_prism_margin as segment_prism_margin,
    smooth_prism_margin as smooth_prism_margin,
    speed_margin as speed_margin,
    time_powers as time_powers,
    times as times,
    unpack as unpack,
)
from .verifier import VerifyReport as VerifyReport, verify as verify
