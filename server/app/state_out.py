"""Robot state and mapped targets out on zenoh at the policy rate, for other machines to watch
or record. Key `extremcontrol/g1/state`; payload JSON (documented in docs/wire-format.md).
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np

from server.io.zenoh_config import KEY_PREFIX
from server.loop.tick_record import TickRecord

STATE_KEY = f"{KEY_PREFIX}/state"
STATE_VERSION = 1


def _round(array: np.ndarray | None, digits: int = 6):
    return None if array is None else np.round(array, digits).tolist()


def encode_state(record: TickRecord, joint_names: tuple[str, ...] | None = None) -> bytes:
    """One tick as JSON bytes; `joint_names` is included when given (the first message)."""
    message = {
        "v": STATE_VERSION,
        "tick": record.tick,
        "time_s": record.time_s,
        "safety": record.safety,
        "q": _round(record.q),
        "qd": _round(record.qd),
        "q_target": _round(record.action),
        "torque": _round(record.torque, 4),
        "link_positions": _round(record.link_positions),
        "link_quats": _round(record.link_quats),
        "target_positions": _round(record.target_positions),
        "target_quats": _round(record.target_quats),
    }
    if joint_names is not None:
        message["joint_names"] = list(joint_names)
    return json.dumps(message, separators=(",", ":")).encode()


class StatePublisher:
    """A loop listener that puts each tick on `STATE_KEY` (joint names every 50 ticks).

    Used by the interactive server (server.app.runtime) and by real-time headless runs
    (server.app.headless), on the session of their zenoh ingest.

    Args:
        session: An open zenoh session (it stays open on `close`).
        joint_names: The model's actuator order, sent with every 50th message.
        key: The key to publish on.
    """

    def __init__(self, session, joint_names: Sequence[str], key: str = STATE_KEY):
        self._publisher = session.declare_publisher(key)
        self._joint_names = tuple(joint_names)
        self.sent = 0

    def on_tick(self, record: TickRecord) -> None:
        publisher = self._publisher
        if publisher is None:
            return
        names = self._joint_names if self.sent % 50 == 0 else None
        publisher.put(encode_state(record, names))
        self.sent += 1

    def close(self) -> None:
        """Undeclare the publisher (idempotent); later ticks are ignored."""
        publisher, self._publisher = self._publisher, None
        if publisher is not None:
            publisher.undeclare()
