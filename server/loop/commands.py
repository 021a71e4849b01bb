"""Commands to the loop. The console and the API only enqueue these; the loop applies them at
the top of a tick and answers through a Future (the result, or the CommandRejected that says why
nothing changed).
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
from collections.abc import Callable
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
class SetScene(Command):
    """Switch the task scene (the simulation is rebuilt off the loop thread, the robot starts
    standing and engages softly again); the scene in force is only reset. `throw_speed_mps`
    sets the `catch` scene's throw speed [m/s] (None keeps it)."""

    scene: str
    throw_speed_mps: float | None = None


@dataclass(frozen=True)
class ResetScene(Command):
    """Put the scene's objects where its task starts (`catch`: throw), the robot as it is."""

    throw_speed_mps: float | None = None


@dataclass(frozen=True)
class SetMotion(Command):
    """Change the synthetic operator's motion (and restart it from the calibration pose)."""

    motion: str


@dataclass(frozen=True)
class Resume(Command):
    """Leave safe hold (the operator acknowledges the stream is back); `confirm` engages even
    when the operator's mapped hands are far from the robot's (LoopCfg.engage_gate_m)."""

    confirm: bool = False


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


@dataclass
class Deferred:
    """A command whose work must not run in the loop thread (file system, network, child
    processes, building a simulation), split in steps so that the loop only swaps results in.

    1. `prepare()` runs on a worker thread before the command is claimed: it builds or checks
       what the command needs and changes nothing anyone can see (at most a temporary file).
    2. At the top of a later tick the loop claims the command. If its sender gave up meanwhile
       (cancelled), `discard(prepared)` undoes step 1's leftovers and nothing takes effect.
    3. `commit(prepared)`, where given, runs on a worker thread after the claim: the step that
       makes an outside effect final (renaming a file into place); its value replaces
       `prepared`.
    4. `install(prepared)` runs in the loop thread at the top of a later tick and must be cheap:
       it swaps the result in, and its return value answers the command.

    A CommandRejected (or any exception) from a step answers the command with it; nothing the
    loop owns has changed then.
    """

    prepare: Callable[[], Any]
    install: Callable[[Any], Any]
    commit: Callable[[Any], Any] | None = None
    discard: Callable[[Any], None] | None = None


def run_off_loop(work: Callable[[], Any], name: str = "loop-prepare") -> Future:
    """Run `work()` on a daemon thread of its own at normal scheduling; its Future.

    A thread per call (the loop bounds how many are in flight) rather than a pool, so that one
    call stuck in the file system (a hung network mount) holds up nothing else, and a daemon so
    that it cannot keep the process from exiting.
    """
    future: Future = Future()

    def run() -> None:
        _normal_scheduling()
        if not future.set_running_or_notify_cancel():
            return
        try:
            future.set_result(work())
        except BaseException as exc:  # noqa: BLE001 - handed to the loop through the Future
            future.set_exception(exc)

    threading.Thread(target=run, name=name, daemon=True).start()
    return future


def _normal_scheduling() -> None:
    # The thread inherits the loop's SCHED_FIFO priority (server.app.scheduling); preparing
    # is background work and must not compete with the loop at its level. This is
    # `server.app.scheduling.lower_current_thread`, which the loop may not import.
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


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
