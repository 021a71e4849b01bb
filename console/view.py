"""What the panels show, read from the loop once per refresh and shared by every browser.

Only reads: the newest immutable snapshot (its status dict is made on the loop thread), the
tuning in force (an immutable Tuning), the stage timings' ring buffers, the frame store's stream
health (under the store's own lock) and the saved calibration names.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from server.loop.snapshot import Snapshot


@dataclass(frozen=True)
class ConsoleView:
    """Attributes:
    snapshot: The newest snapshot.
    status: `snapshot.status` (policy, source, tuning, calibration, latency, tracking, rtf, ...).
    tuning: `loop.tuning.as_dict()`, the tuning in force now.
    stages: `loop.timing.summary(last=...)`, per stage {"p50", "p99", "max", "count"} [ms].
    stage_window_s: The span those timings cover [s].
    health: Per source, its StreamHealth.
    rejected: Rejected frames by cause, all sources.
    sources: Sources seen.
    calibrations: Saved calibration names.
    episodes: Recorded episodes, or None when the server records nothing.
    replay_supported: Whether the loop takes SetSource("replay:FILE").
    wall_s: time.monotonic() when read.
    """

    snapshot: Snapshot
    status: dict[str, Any]
    tuning: dict[str, Any]
    stages: dict[str, dict[str, float]]
    stage_window_s: float
    health: dict[str, Any]
    rejected: dict[str, int]
    sources: list[str]
    calibrations: list[str]
    episodes: list | None = None
    replay_supported: bool = False
    wall_s: float = field(default_factory=time.monotonic)


def gather(loop, stage_window_ticks: int = 500) -> ConsoleView:
    """Read everything the panels show from `loop` (any thread)."""
    snapshot = loop.snapshot
    store = loop.calibrations
    recordings = getattr(loop, "recordings", None)
    episodes = None
    if recordings is not None and hasattr(recordings, "list_episodes"):
        episodes = list(recordings.list_episodes())
    return ConsoleView(
        snapshot=snapshot, status=dict(snapshot.status), tuning=loop.tuning.as_dict(),
        stages=loop.timing.summary(last=stage_window_ticks),
        stage_window_s=stage_window_ticks * loop.cfg.policy_period_s,
        health=loop.store.health(), rejected=loop.store.rejected(),
        sources=loop.known_sources(), calibrations=store.names() if store is not None else [],
        episodes=episodes, replay_supported=bool(getattr(loop, "replay_supported", False)))
