"""PoseFrame: one accepted capture frame of one source, as the loop reads it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PoseFrame"]


@dataclass(frozen=True)
class PoseFrame:
    """The six tracked links of one valid message, in our world frame. Arrays are read-only.

    Attributes:
        source: Source id from the message.
        seq: Sequence number from the message.
        capture_ns: The source's capture timestamp in [ns] (its own clock; never compared across
            machines).
        receive_ns: `time.monotonic_ns()` when the server received it (or the lock-step clock).
        positions: (6, 3) in [m], our world frame, `controller.links.LINK_NAMES` order.
        quats: (6, 4) unit quaternions (w, x, y, z), our world frame.
        style: "optitrack" or "steamvr". In SteamVR style the headset feeds the torso:
            positions[TORSO] is the headset position and quats[TORSO] is
            `controller.mapping.torso_quat_from_headset(pelvis_pos, pelvis_quat, headset_pos)`
            (the paper's Sec. V, "VR System": the headset's orientation is ignored).
    """

    source: str
    seq: int
    capture_ns: int
    receive_ns: int
    positions: np.ndarray
    quats: np.ndarray
    style: str

    def __post_init__(self) -> None:
        for name in ("positions", "quats"):
            a = np.array(getattr(self, name), dtype=float)  # own copy, then frozen
            a.setflags(write=False)
            object.__setattr__(self, name, a)
