"""Errors of the recordings package. Messages are written for the user (the CLI prints them)."""

from __future__ import annotations

__all__ = ["EpisodeNotFoundError", "RecorderBusyError", "RecordingError"]


class RecordingError(ValueError):
    """Base class: a recording, episode or export request that cannot be carried out."""


class RecorderBusyError(RecordingError):
    """start() while an episode is recording, or stop()/discard() with none recording."""


class EpisodeNotFoundError(RecordingError, FileNotFoundError):
    """An episode id or folder that does not exist (the message lists the known ones)."""
