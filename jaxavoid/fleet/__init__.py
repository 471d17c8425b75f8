"""Several UAVs in one building: deconflicted plans, solved as one batch per round, and the
exact separation check between their plans.

* :func:`plan_fleet` ``(members, config, scheme=...) -> FleetPlan``: the ``priority`` and
  ``jacobi`` schemes (:mod:`jaxavoid.fleet.plan`);
* :class:`FleetMember`: one UAV's problem, start time and radius (:mod:`.members`);
* :func:`closest_approach`, :func:`pairwise_approaches`, :func:`conflicts`: the exact check of
  piecewise-linear plans (:mod:`.separation`).
"""

from .generator import random_fleet
from .members import FixedPlan, FleetMember, member_problems, plan_of, required_separation
from .plan import SCHEMES, FleetPlan, RoundReport, plan_fleet
from .separation import Approach, TimedPath, closest_approach, conflicts, pairwise_approaches

__all__ = ["SCHEMES", "Approach", "FixedPlan", "FleetMember", "FleetPlan", "RoundReport",
           "TimedPath", "closest_approach", "conflicts", "member_problems", "pairwise_approaches",
           "plan_fleet", "plan_of", "random_fleet", "required_separation"]
