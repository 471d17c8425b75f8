"""Typed exceptions raised on bad input, before anything is traced.

Every message names the offending field and its value so a user can fix the input without
reading a stack trace from inside JAX.
"""

from __future__ import annotations


class JaxavoidError(Exception):
    """Base class of every error jaxavoid raises on purpose."""


class InvalidProblemError(JaxavoidError, ValueError):
    """A problem field has a value the NLP cannot accept (non-finite, out of range, ...).

    Attributes:
      field: dotted name of the offending field, e.g. ``"limits.v_max"``.
      value: the offending value (as given, or a short summary of an array).
    """

    def __init__(self, field: str, value, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field} = {value!r}: {reason}")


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


class PerceptionError(JaxavoidError, ValueError):
    """Sensor samples or fit settings that a track fit cannot use."""


class ScanError(JaxavoidError, ValueError):
    """A point cloud that cannot be read or turned into a room."""


class RouteError(JaxavoidError, ValueError):
    """No route exists, or the start or goal lies inside an obstacle."""
