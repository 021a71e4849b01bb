"""Exceptions raised by the controller package.

Every error raised on purpose by ``controller`` derives from :class:`ControllerError`, so callers
(the server, the console) can catch the whole family with one clause and show the message, which
is written to say what to fix.
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "ControllerError",
    "DelayEstimationError",
    "ParameterError",
    "ShapeError",
]


class ControllerError(Exception):
    """Base class of every error raised by the controller package."""


class ParameterError(ControllerError, ValueError):
    """A parameter lies outside its valid range (the message states the range)."""


class ShapeError(ControllerError, ValueError):
    """An array has the wrong shape (the message states the expected one)."""


class CalibrationError(ControllerError):
    """A calibration cannot be computed or loaded.

    Attributes:
        problems: One operator-readable sentence per problem found. The exception message joins
            them, one per line.
    """

    def __init__(self, problems: str | list[str]) -> None:
        self.problems: list[str] = [problems] if isinstance(problems, str) else list(problems)
        if len(self.problems) == 1:
            message = self.problems[0]
        else:
            message = "calibration rejected:\n" + "\n".join(f"- {p}" for p in self.problems)
        super().__init__(message)


class DelayEstimationError(ControllerError):
    """Signals cannot give a delay estimate (too short, flat, non-finite, or lag out of range)."""
