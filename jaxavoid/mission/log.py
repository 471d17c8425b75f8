"""What a mission records as it flies: timed events, solves, conflicts and adopted plans.

Every part of the runner writes into one :class:`MissionLog`; :func:`json_ready` turns what it
holds (numpy scalars and arrays included) into plain JSON values.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


def json_ready(x: object) -> object:
    """JSON-ready copy of ``x``: numpy to Python, tuples to lists, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_ready(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


@dataclasses.dataclass
class MissionLog:
    """The mission's records, in the order they happened.

    Attributes:
      events: ``{"time": T (s, rounded to 0.1 ms), "event": kind, ...}`` dicts.
      solves: one record per avoidance solve (all its starts).
      conflicts: the predicted conflicts that led to a solve.
      plans: adopted NLP plans, ``{"kind", "t0", "path"}``.
    """

    events: list = dataclasses.field(default_factory=list)
    solves: list = dataclasses.field(default_factory=list)
    conflicts: list = dataclasses.field(default_factory=list)
    plans: list = dataclasses.field(default_factory=list)

    def event(self, T: float, kind: str, /, **info: object) -> None:
        """Records event ``kind`` at mission time ``T`` s with JSON-ready ``info``."""
        self.events.append({"time": round(float(T), 4), "event": kind, **json_ready(info)})

    def events_of(self, kind: str) -> list[dict]:
        """The recorded events of one kind."""
        return [e for e in self.events if e["event"] == kind]
