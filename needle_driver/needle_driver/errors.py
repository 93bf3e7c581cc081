"""Exception types of the driver package."""

from __future__ import annotations

from needle_core.errors import NeedleError

__all__ = ["BackendError"]


class BackendError(NeedleError):
    """A stepper backend cannot open its device, or refuses or fails a schedule.

    The message names the backend, what was asked and why it failed, so that a
    failed ``configure`` transition says what to install or connect.
    """
