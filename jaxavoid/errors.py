"""Typed exceptions raised on bad input, before anything is traced.

Every message names the offending field and its value so a user can fix the input without
reading a stack trace from inside JAX.
"""

from __future__ import annotations


class JaxavoidError(Exception):
    """Base class of every error jaxavoid raises on purpose."""


class FieldError(JaxavoidError, ValueError):
    """Base of the errors about one input field; the message reads ``"field = value: reason"``.

    Attributes:
      field: dotted name of the offending field, e.g. ``"limits.v_max"``.
      value: the offending value (as given, or a short summary of an array).
      reason: what is wrong with it, with units where they matter.
    """

    def __init__(self, field: str, value, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field} = {value!r}: {reason}")


class InvalidProblemError(FieldError):
    """A problem field has a value the NLP cannot accept (non-finite, out of range, ...)."""


class ScenarioFileError(JaxavoidError, ValueError):
    """A room or scenario file is missing, unparsable, or has an invalid field."""

    def __init__(self, path, field: str | None, value, reason: str):
        self.path = str(path)
        self.field = field
        self.value = value
        self.reason = reason
        where = f"{self.path}: {field}" if field else self.path
        shown = "" if value is None else f" = {value!r}"
        super().__init__(f"{where}{shown}: {reason}")


class SolveError(JaxavoidError, RuntimeError):
    """Raised by ``solve(..., throw=True)`` when the solve did not end in a verified plan."""


class PerceptionError(FieldError):
    """Sensor samples, motions or fit settings that perception cannot use (field, value, reason)."""


class MissionOptionsError(FieldError):
    """A :class:`~jaxavoid.mission.MissionOptions` field the mission runner cannot use."""


class PathError(FieldError):
    """A piecewise-linear path whose times and positions do not fit together."""


class ScanError(JaxavoidError, ValueError):
    """A point cloud that cannot be read or turned into a room."""


class RouteError(JaxavoidError, ValueError):
    """No route exists, or the start or goal lies inside an obstacle."""
