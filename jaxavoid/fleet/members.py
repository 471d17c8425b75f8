"""The UAVs of a fleet and the problem each one solves against the others' plans.

A :class:`FleetMember` is one UAV's leg: its own :class:`~jaxavoid.problem.Problem` (room,
leg, limits, weights, the people it predicts), the clock time its leg starts and its radius.
:func:`member_problems` gives every member the plans of the UAVs it must keep clear of, as
:class:`~jaxavoid.problem.Paths` on its own maneuver clock, padded to one shape for the whole
fleet so every round is one batch of one compiled program.

Units: metres and seconds; clock times are the fleet's common clock.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..errors import FleetError
from ..problem import Problem, make_paths
from .separation import TimedPath


@dataclasses.dataclass(frozen=True)
class FleetMember:
    """One UAV's leg to plan.

    Attributes:
      problem: its problem without other UAVs (``paths`` is replaced by the fleet's).
      start_time: the clock time its leg starts, seconds (before it, it waits at the start).
      radius: the UAV's radius, metres (> 0); two UAVs keep ``r_i + r_j + margin`` apart.
      name: a label for reports and figures.
    """

    problem: Problem
    start_time: float = 0.0
    radius: float = 0.3
    name: str = ""

    def __post_init__(self) -> None:
        for field in ("start_time", "radius"):
            value = getattr(self, field)
            if isinstance(value, bool) or not np.isfinite(value):
                raise FleetError(f"member.{field}", value, "must be a finite number")
        if not self.radius > 0:
            raise FleetError("member.radius", self.radius, "must be > 0 m")
        if np.ndim(self.problem.leg.start) != 1:
            raise FleetError("member.problem", np.shape(self.problem.leg.start),
                             "must be one unbatched problem")

    def hover(self) -> TimedPath:
        """Its fallback: braking at the start and hovering there (a one-node path)."""
        return TimedPath([self.start_time], np.asarray(self.problem.leg.start)[None])


@dataclasses.dataclass(frozen=True)
class FixedPlan:
    """A UAV that does not plan now (its plan is committed) but that planners keep clear of.

    Attributes:
      path: its plan on the fleet clock (held at its ends).
      radius: its radius, metres (> 0).
      name: a label.
    """

    path: TimedPath
    radius: float = 0.3
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.path, TimedPath):
            raise FleetError("fixed.path", type(self.path).__name__, "must be a TimedPath")
        if isinstance(self.radius, bool) or not (np.isfinite(self.radius) and self.radius > 0):
            raise FleetError("fixed.radius", self.radius, "must be > 0 m")


def required_separation(members: Sequence[FleetMember], margin: float,
                        others: Sequence[float] = ()) -> np.ndarray:
    """``(N, N)`` required distances ``r_i + r_j + margin`` (metres; 0 on the diagonal) of the
    members, then of ``others`` (the radii of UAVs with fixed plans), N = U + len(others)."""
    if isinstance(margin, bool) or not (np.isfinite(margin) and margin >= 0):
        raise FleetError("margin", margin, "must be a finite number >= 0 (m)")
    radii = np.array([m.radius for m in members] + list(others), dtype=float)
    need = radii[:, None] + radii[None, :] + margin
    np.fill_diagonal(need, 0.0)
    return need


def member_problems(members: Sequence[FleetMember], plans: Sequence[TimedPath],
                    visible: np.ndarray, required: np.ndarray, nodes: int, *,
                    slots: int | None = None) -> list[Problem]:
    """Every member's problem with the plans it must keep clear of.

    Args:
      plans: each member's current plan on the fleet clock, then the fixed plans of UAVs
        that do not plan now (N plans in all).
      visible: ``(U, N)`` bool, ``visible[k, j]``: member k plans against plan j.
      required: ``(N, N)`` separations, metres (:func:`required_separation`).
      nodes: nodes per path slot (at least the longest plan).
      slots: path slots per problem (default ``N - 1``, at least one).

    Returns:
      one problem per member, the invisible plans' slots masked, times on the member's own
      maneuver clock.
    """
    count = len(plans)
    out = []
    for k, member in enumerate(members):
        others = [j for j in range(count) if j != k and visible[k, j]]
        dtype = np.asarray(member.problem.leg.start).dtype
        paths = make_paths([(plans[j].times, plans[j].nodes) for j in others],
                           [required[k, j] for j in others], start_time=member.start_time,
                           pad_to=max(count - 1, 1) if slots is None else slots,
                           nodes_to=nodes, dtype=dtype)
        out.append(member.problem._replace(paths=paths))
    return out


def plan_of(member: FleetMember, positions: np.ndarray, times: np.ndarray) -> TimedPath:
    """A solved plan (``positions (nstep, 3)`` metres at maneuver ``times (nstep,)`` seconds)
    on the fleet clock."""
    return TimedPath(member.start_time + np.asarray(times, float), np.asarray(positions, float))
