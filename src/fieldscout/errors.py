"""The exception and warning tree of fieldscout.

Every error that the library raises on purpose derives from :class:`FieldscoutError`, so that the
command line can turn it into one clear line and exit status 2. Subclasses also derive from the
matching built-in (``ValueError``...) so that ordinary ``except ValueError`` code keeps working.
"""

from __future__ import annotations

__all__ = [
    "AutopilotRefusedError",
    "BudgetExceededError",
    "CameraError",
    "ConvergenceError",
    "ConvergenceWarning",
    "FieldscoutError",
    "InfeasiblePlanError",
    "InputError",
    "JournalMismatchError",
    "LinkLostError",
    "PlanCheckError",
    "PreflightError",
    "VehicleError",
]


class FieldscoutError(Exception):
    """Base class of all errors raised on purpose by fieldscout."""


class InputError(FieldscoutError, ValueError):
    """An argument, file or array that the library cannot accept; the message names it."""


class JournalMismatchError(InputError):
    """A journal replayed against a mission it does not belong to (another field, other settings,
    other decisions)."""


class ConvergenceError(FieldscoutError, RuntimeError):
    """Loopy belief propagation did not reach its tolerance, even with the damping fallback."""


class ConvergenceWarning(RuntimeWarning):
    """Loopy belief propagation missed its tolerance; filter it with ``warnings.simplefilter``."""


class InfeasiblePlanError(FieldscoutError, RuntimeError):
    """Not even one goal can be visited within the flight budget."""


class PlanCheckError(FieldscoutError, AssertionError):
    """A plan violates its task: a goal uncovered, a cost that does not add up, the budget."""


class BudgetExceededError(FieldscoutError):
    """A vehicle was asked to fly or observe beyond its budget (with its return reserve)."""


class VehicleError(FieldscoutError, RuntimeError):
    """The vehicle refused a command or a mission, or reported a fault; the message says which."""


class LinkLostError(VehicleError):
    """No message from the vehicle within the link timeout."""


class AutopilotRefusedError(VehicleError):
    """The autopilot refused a command (``COMMAND_ACK`` DENIED, FAILED, UNSUPPORTED...) or an upload
    (``MISSION_ACK`` other than ACCEPTED); the message names the command or upload, the result the
    autopilot sent and its last STATUSTEXT."""

    def __init__(self, message: str, result: int | None = None):
        super().__init__(message)
        #: the MAV_RESULT or MAV_MISSION_RESULT number the autopilot sent, when it sent one
        self.result = result


class PreflightError(VehicleError):
    """A check before take-off failed: no 3D GPS fix, battery too low or unknown, home too far from
    the launch plot, the vehicle not armed by the pilot, an airframe fieldscout cannot fly."""


class CameraError(FieldscoutError, RuntimeError):
    """The camera plug-in failed mid-mission: it raised, or told something that is not a class."""
