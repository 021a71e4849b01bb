"""Exceptions raised by `policies`.

They derive from ValueError as well, so the command line prints their message in one line (a
checkpoint that does not fit is a user error, not a crash).
"""

from __future__ import annotations

__all__ = ["CheckpointError", "ObservationError", "PolicyError"]


class PolicyError(ValueError):
    """Base class of every error raised on purpose by `policies`."""


class CheckpointError(PolicyError):
    """A checkpoint cannot be loaded, or its metadata does not fit the model or the layout.

    The message lists every difference found, one per line.
    """


class ObservationError(PolicyError):
    """Observation inputs of the wrong shape, or a layout this build does not know."""
