"""Real-time scheduling (Linux SCHED_FIFO) for the server's threads, where the OS permits it.

Why the whole process and not only the loop thread: on a machine that the console's browser
shares (software WebGL takes about 1.5 of the 2 cores here), the OS scheduler hands the cores to
the browser and the server's threads wait tens of milliseconds for one. A console or ingestion
thread descheduled while it holds the interpreter lock then stalls the loop as well (priority
inversion), so raising the loop thread alone makes things worse, not better (measured in
`extremcontrol bench console`). Every thread of the server therefore runs SCHED_FIFO, the loop
one level above the rest: threads inherit the policy of the thread that starts them. Long
background work (export, video rendering, reading a replay file, the calibration picture) runs
at normal priority (`normal_priority`, `lower_current_thread`), and so do the processes it
starts. The kernel's real-time throttling (95% of each second by default) keeps a runaway
thread from locking the machine up.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import asdict, dataclass

PRIORITY_RANGE = (2, 99)


@dataclass(frozen=True)
class Scheduling:
    """What the server got. `policy` is "fifo" or "normal"; `reason` says why normal."""

    policy: str
    loop_priority: int = 0
    thread_priority: int = 0
    reason: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def check_priority(priority: int) -> None:
    """Raise ValueError unless `priority` is 0 (off) or in PRIORITY_RANGE."""
    low, high = PRIORITY_RANGE
    if priority != 0 and not low <= priority <= high:
        raise ValueError(f"--rt-priority must be 0 (normal scheduling) or {low}..{high}, "
                         f"got {priority}")


def _fifo(tid: int, priority: int) -> None:
    # No SCHED_RESET_ON_FORK: it would also reset the threads the server starts (clone).
    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))


def _denied(exc: OSError) -> str:
    return (f"SCHED_FIFO not permitted ({exc.strerror}): run as root, grant CAP_SYS_NICE, or "
            "raise the rtprio limit (ulimit -r); the server runs at normal priority")


@contextlib.contextmanager
def inherited_fifo(priority: int) -> Iterator[Scheduling]:
    """Run the calling thread at SCHED_FIFO `priority` − 1 inside the block, so that every
    thread it starts there (and every thread those start) inherits it; restore it afterwards.

    Yields the Scheduling obtained; never raises for lack of permission (`policy` "normal" and
    a reason instead). `priority` 0 or a platform without SCHED_FIFO does nothing.
    """
    check_priority(priority)
    if priority == 0:
        yield Scheduling("normal", reason="real-time priority off (--rt-priority 0)")
        return
    if not hasattr(os, "sched_setscheduler"):
        yield Scheduling("normal", reason="this platform has no SCHED_FIFO")
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        _fifo(0, priority - 1)
    except OSError as exc:
        yield Scheduling("normal", reason=_denied(exc))
        return
    try:
        yield Scheduling("fifo", loop_priority=priority, thread_priority=priority - 1)
    finally:
        os.sched_setscheduler(0, policy, param)


def raise_current_thread(priority: int) -> None:
    """Put the calling thread (the loop) at SCHED_FIFO `priority`; silently keep its policy
    where that is not permitted (the process-wide attempt already reported why)."""
    if priority == 0 or not hasattr(os, "sched_setscheduler"):
        return
    with contextlib.suppress(OSError):
        _fifo(0, priority)


def lower_current_thread() -> None:
    """Put the calling thread (and what it starts) at normal scheduling, for long background
    work that must not take a core from everything else. Always permitted."""
    if hasattr(os, "sched_setscheduler"):
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@contextlib.contextmanager
def normal_priority() -> Iterator[None]:
    """Run the block (and the processes it starts) at normal scheduling, then restore."""
    if not hasattr(os, "sched_setscheduler"):
        yield
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    lower_current_thread()
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)


def set_all_threads(priority: int | None, loop_tid: int | None = None,
                    loop_priority: int = 0, keep: tuple[int, ...] = ()) -> int:
    """Set every thread of this process but those in `keep` to SCHED_FIFO `priority` (None:
    normal scheduling), the thread `loop_tid` to `loop_priority`. For benchmarks that compare
    both in one process; keep the thread that starts processes (a browser) out of it, or they
    inherit the policy.

    Returns the number of threads changed; raises PermissionError where FIFO is not permitted.
    """
    changed = 0
    for name in os.listdir("/proc/self/task"):
        tid = int(name)
        if tid in keep:
            continue
        try:
            if priority is None:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            else:
                _fifo(tid, loop_priority if tid == loop_tid else priority)
            changed += 1
        except ProcessLookupError:  # the thread ended meanwhile
            pass
    return changed


def thread_policy(tid: int = 0) -> tuple[str, int]:
    """("fifo" | "normal" | other, priority) of a thread of this process."""
    policy = os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK
    name = {os.SCHED_FIFO: "fifo", os.SCHED_OTHER: "normal"}.get(policy, str(policy))
    return name, os.sched_getparam(tid).sched_priority
