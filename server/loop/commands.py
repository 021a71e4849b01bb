"""Commands to the loop. The console and the API only enqueue these; the loop applies them at
the top of a tick and answers through a Future (the result, or the CommandRejected that says why
nothing changed).
"""

from __future__ import annotations

import queue
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Command:
    """Base class. Subclasses carry their arguments."""


@dataclass(frozen=True)
class Calibrate(Command):
    """Take the calibration from the active source's newest frame (the operator in the pose);
    with `operator`, also save it under that name (the name is checked first)."""

    operator: str | None = None


@dataclass(frozen=True)
class SaveCalibration(Command):
    name: str


@dataclass(frozen=True)
class LoadCalibration(Command):
    name: str


@dataclass(frozen=True)
class SetTuning(Command):
    """Any subset of ω_n, ζ and η (all groups, or per group); None leaves a value as it is."""

    omega_n: float | None = None
    zeta: float | None = None
    eta: float | None = None
    eta_arms: float | None = None
    eta_legs: float | None = None
    eta_waist: float | None = None
    eta_indirect: float | None = None


@dataclass(frozen=True)
class SetSource(Command):
    source: str


@dataclass(frozen=True)
class SetPolicy(Command):
    policy: str


@dataclass(frozen=True)
class SetMotion(Command):
    """Change the synthetic operator's motion (and restart it from the calibration pose)."""

    motion: str


@dataclass(frozen=True)
class Resume(Command):
    """Leave safe hold (the operator acknowledges the stream is back)."""


@dataclass(frozen=True)
class Recording(Command):
    """Start, stop or discard an episode; `task` is the episode's task text."""

    action: str
    task: str = ""


@dataclass
class _Pending:
    command: Command
    future: Future = field(default_factory=Future)


class CommandQueue:
    """A thread-safe queue of commands with a Future per command."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[_Pending] = queue.SimpleQueue()

    def submit(self, command: Command) -> Future:
        pending = _Pending(command)
        self._queue.put(pending)
        return pending.future

    def drain(self) -> list[_Pending]:
        items = []
        while True:
            try:
                items.append(self._queue.get_nowait())
            except queue.Empty:
                return items


def claim(future: Future) -> bool:
    """Mark a command as being applied; False if its sender gave up on it (cancelled), in which
    case it must not be applied: the sender has already told the operator it was not."""
    return future.set_running_or_notify_cancel()


def resolve(future: Future, result: Any = None, error: BaseException | None = None) -> None:
    """Complete a claimed command's future."""
    if error is None:
        future.set_result(result)
    else:
        future.set_exception(error)
