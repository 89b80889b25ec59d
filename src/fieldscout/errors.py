"""The exception tree of fieldscout.

Every error that the library raises on purpose derives from :class:`FieldscoutError`, so that the
command line can turn it into one clear line and exit status 2. Subclasses also derive from the
matching built-in (``ValueError``...) so that ordinary ``except ValueError`` code keeps working.
"""

from __future__ import annotations

__all__ = [
    "ConvergenceError",
    "FieldscoutError",
    "InfeasiblePlanError",
    "InputError",
    "PlanCheckError",
]


class FieldscoutError(Exception):
    """Base class of all errors raised on purpose by fieldscout."""


class InputError(FieldscoutError, ValueError):
    """An argument, file or array that the library cannot accept; the message names it."""


class ConvergenceError(FieldscoutError, RuntimeError):
    """Loopy belief propagation did not reach its tolerance, even with the damping fallback."""


class InfeasiblePlanError(FieldscoutError, RuntimeError):
    """Not even one goal can be visited within the flight budget."""


class PlanCheckError(FieldscoutError, AssertionError):
    """A plan violates its task: a goal uncovered, a cost that does not add up, the budget."""
