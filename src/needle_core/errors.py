"""Exception types of the model core.

Every error that reaches a user names the field, the value and the limit, so
that a message read in a terminal or a service response says what to change.
"""

from __future__ import annotations

__all__ = [
    "NeedleError",
    "ConfigError",
    "InputError",
    "UnreachableError",
    "LimitError",
    "MechanismError",
    "TrajectoryError",
    "TimingError",
]


class NeedleError(Exception):
    """Base class of every error raised by needle_core."""


class ConfigError(NeedleError):
    """A profile or configuration value is missing, malformed or out of range.

    Parameters
    ----------
    field : str
        Dotted key of the offending value, e.g. ``stage.lead_m``.
    value : object
        The value that was given.
    expected : str
        What was expected: a unit, a range or a type.
    """

    def __init__(self, field: str, value: object, expected: str) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field}: got {value!r}, expected {expected}")


class InputError(NeedleError):
    """A run-time input (a request, a message field) is malformed or out of range."""

    def __init__(self, field: str, value: object, limit: str) -> None:
        self.field = field
        self.value = value
        self.limit = limit
        super().__init__(f"{field}: got {value!r}, {limit}")


class UnreachableError(NeedleError):
    """A target lies outside the workspace, or only beyond a joint limit."""


class LimitError(NeedleError):
    """A trajectory exceeds a position, velocity, acceleration or rate limit."""


class MechanismError(NeedleError):
    """Joint angles that the coupled swim-wave mechanism cannot produce."""


class TrajectoryError(NeedleError):
    """A trajectory is malformed (times, lengths, names, non-finite values)."""


class TimingError(NeedleError):
    """A step schedule would break a driver timing rule."""
