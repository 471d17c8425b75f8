"""Typed exceptions raised on bad input, before anything is traced.

Every message names the offending field and its value so a user can fix the input without
reading a stack trace from inside JAX.
"""

from __future__ import annotations


def _rebuild(cls: type, args: tuple, state: dict) -> JaxavoidError:
    error = cls.__new__(cls)
    Exception.__init__(error, *args)
    error.__dict__.update(state)
    return error


class JaxavoidError(Exception):
    """Base class of every error jaxavoid raises on purpose.

    Errors pickle with their attributes (``field``, ``value``, ...), whatever their
    constructor's signature, so they cross process pools intact.
    """

    def __reduce__(self):
        return (_rebuild, (type(self), self.args, dict(self.__dict__)))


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


class DemonstrationFileError(ScenarioFileError):
    """A demonstrated (flown) path file is missing or unparsable, or its rows do not fly the
    leg (path, field, value, reason)."""


class VehicleFileError(ScenarioFileError):
    """A vehicle file (airframe, rotors, controller gains, simulation rates) is missing,
    unparsable, or has an invalid field (path, field, value, reason)."""


class SolveError(JaxavoidError, RuntimeError):
    """Raised by ``solve(..., throw=True)`` when the solve did not end in a verified plan."""


class PerceptionError(FieldError):
    """Sensor samples, motions or fit settings that perception cannot use (field, value, reason)."""


class FleetError(FieldError):
    """A fleet input (paths, separations) that cannot be used."""


class MissionOptionsError(FieldError):
    """A :class:`~jaxavoid.mission.MissionOptions` field the mission runner cannot use."""


class PathError(FieldError):
    """A piecewise-linear path whose times and positions do not fit together."""


class ScanError(JaxavoidError, ValueError):
    """A point cloud that cannot be read or turned into a room."""


class RouteError(JaxavoidError, ValueError):
    """No route exists, or the start or goal lies inside an obstacle."""


class PreflightError(RouteError):
    """A leg of a mission's route fails the pre-flight check (before anything is flown).

    Attributes:
      field: the route field at fault, e.g. ``"route.waypoints[2]"`` or ``"route.leg[1]"``.
      value: its value (the waypoint in metres, or the leg's end points).
      waypoint: index of the waypoint at fault (for a leg: the waypoint it leaves).
      leg: index of the leg at fault, or None for a check of one waypoint.
      prism: name of the prism involved, or None.
      check: which check failed: ``"height"``, ``"inside_prism"``, ``"crosses_prism"``,
        ``"speed"`` or ``"boundary"``.
      reason: the explanation, with units.
    """

    def __init__(self, field: str, value, reason: str, *, check: str, waypoint: int,
                 leg: int | None = None, prism: str | None = None):
        self.field = field
        self.value = value
        self.reason = reason
        self.check = check
        self.waypoint = waypoint
        self.leg = leg
        self.prism = prism
        super().__init__(f"{field} = {value!r}: {reason}")


class UnsafeExportError(JaxavoidError, RuntimeError):
    """Refused to write a flight plan or trajectory of a mission that is not completed and safe.

    Attributes:
      status: the mission's status (``"completed"``, ``"aborted"``, ``"timeout"``).
      safe: whether the flown path kept every safety distance and prism clearance.
    """

    def __init__(self, status: str, safe: bool, reason: str):
        self.status = status
        self.safe = safe
        self.reason = reason
        super().__init__(f"mission status = {status!r}, safe = {safe}: {reason}")


class PrecisionError(InvalidProblemError):
    """``dtype="float64"`` was asked for while JAX's 64-bit mode is off."""
