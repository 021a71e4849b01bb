"""Robot state and mapped targets out on zenoh at the policy rate, for other machines to watch
or record. Key `extremcontrol/g1/state`; payload JSON (documented in docs/wire-format.md).
"""

from __future__ import annotations

import json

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
    """A loop listener that puts each tick on `STATE_KEY` (joint names every 50 ticks)."""

    def __init__(self, session, joint_names: tuple[str, ...], key: str = STATE_KEY):
        self._publisher = session.declare_publisher(key)
        self._joint_names = tuple(joint_names)
        self.sent = 0

    def on_tick(self, record: TickRecord) -> None:
        names = self._joint_names if self.sent % 50 == 0 else None
        self._publisher.put(encode_state(record, names))
        self.sent += 1
