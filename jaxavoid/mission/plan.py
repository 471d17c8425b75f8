"""The plan the UAV flies now, and the path it has flown so far.

The kinematic UAV is where its plan says, linear between the plan's nodes. :class:`PlanState`
holds the current plan (a :class:`~jaxavoid.world.path.Path` in mission time), its
:class:`PlanKind` and the time it was adopted; replacing the plan keeps the part flown of the
old one, so :meth:`PlanState.flown` is the exact flown polyline.
"""

from __future__ import annotations

import enum

import numpy as np

from ..world.path import Path, concat, hover


class PlanKind(enum.Enum):
    """What the current plan is for (its value is the name written in reports)."""

    WINDOW = "window"  # hovering while the sensors sample a window
    SCHEDULED = "scheduled"  # the scheduled straight leg
    AVOID = "avoid"  # a verified avoidance plan for the leg
    REPLAN = "replan"  # a verified re-plan in flight
    BRAKE = "brake"  # the fallback's braking to rest
    HOLD = "hold"  # the fallback's hover before a retry
    DONE = "done"  # the mission has ended

    @property
    def to_waypoint(self) -> bool:
        """The plan ends at the leg's waypoint (flying it through is reaching the waypoint)."""
        return self in (PlanKind.SCHEDULED, PlanKind.AVOID, PlanKind.REPLAN)


class PlanState:
    """The current plan and the pieces of the earlier ones that were flown.

    Attributes:
      plan: the current plan. kind: its kind. since: mission time it was adopted, s.
      pieces: the flown parts of earlier plans, in order.
    """

    def __init__(self, plan: Path, kind: PlanKind, T: float):
        self.plan = plan
        self.kind = kind
        self.since = float(T)
        self.pieces: list[Path] = []
        self._first = plan

    def set(self, path: Path, kind: PlanKind, T: float) -> None:
        """Adopts ``path`` at mission time ``T`` s; the old plan counts as flown up to ``T``."""
        if T > self.since + 1e-12:
            self.pieces.append(self.plan.slice(self.since, T))
        self.plan, self.kind, self.since = path, kind, T

    def truncate(self, T: float) -> None:
        """Ends the mission at ``T`` s: the current plan is cut there and becomes ``DONE``."""
        self.plan = self.plan.slice(self.since, min(T, self.plan.end))
        self.kind = PlanKind.DONE

    @property
    def end(self) -> float:
        """End time of the current plan, s."""
        return self.plan.end

    def flown(self) -> Path:
        """The path flown to the current plan's end."""
        pieces = list(self.pieces)
        if self.plan.end > self.since + 1e-12:
            pieces.append(self.plan.slice(self.since, self.plan.end))
        return concat(pieces) if pieces else hover(self._first.positions[0], self._first.start,
                                                   0.0)

    def remaining(self, T: float) -> Path:
        """The current plan from ``T`` s to its end."""
        return self.plan.slice(T, self.plan.end)

    def position(self, T: float) -> np.ndarray:
        """Position ``(3,)`` m at ``T`` s on the current plan."""
        return self.plan.at(T)[0]

    def velocity(self, T: float) -> np.ndarray:
        """Current velocity ``(3,)`` m/s (left-continuous: the segment just flown)."""
        if T > self.since + 1e-9:
            return self.plan.velocity(T)[0]
        if self.pieces:
            return self.pieces[-1].velocity(self.pieces[-1].end)[0]
        return np.zeros(3)
