"""Device frames as wire-format v1 bodies and messages (pure: values in, values out).

OptiTrack rigid bodies are renamed by the bridge's body map to the link they feed (``pelvis`` …
``right_foot``, ``head`` for the headset), so the server's default map takes them without a map
of its own; positions and quaternions are passed on as Motive streams them, with the stream's
basis declared, and the server converts them once (docs/wire-format.md, *Units and axes*). SteamVR
devices keep their wire roles; their (x, y, z, w) quaternions become the 3x4 matrices the
SteamVR style carries.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from controller.quaternion import quat_to_matrix
from server.io.body_map import HEADSET, IGNORE, BodyMap
from server.io.wire import WIRE_VERSION, encode_message
from server.operators.bridges.natnet_protocol import FrameOfData

__all__ = ["UNMAPPED_PREFIX", "FrameSequencer", "optitrack_bodies", "steamvr_bodies",
           "wire_message"]

#: Prefix of a rigid body the bridge's map does not name: the server rejects the frame as
#: unknown_body with this name in its message, as it would for a misspelt name.
UNMAPPED_PREFIX = "unmapped:"


def optitrack_bodies(frame: FrameOfData, names: Mapping[int, str], body_map: BodyMap
                     ) -> tuple[list[dict], tuple[str, ...], tuple[str, ...]]:
    """The wire bodies of a NatNet frame.

    A body is looked up in `body_map` by its Motive name, then by its id as a decimal string.
    Bodies mapped to "ignore" are left out, as are unknown ones when the map ignores unknown
    bodies; other unknown bodies are sent as ``unmapped:<name>``.

    Returns:
        (bodies, untracked, unmapped): wire body objects; the names of the mapped bodies that
        are untracked this frame; the names of the unknown bodies sent.
    """
    bodies: list[dict] = []
    untracked: list[str] = []
    unmapped: list[str] = []
    for rb in frame.rigid_bodies:
        name = names.get(rb.id)
        label = name if name is not None else str(rb.id)
        target = body_map.links.get(name) if name is not None else None
        if target is None:
            target = body_map.links.get(str(rb.id))
        if target == IGNORE or (target is None and body_map.ignore_unknown):
            continue
        if target is None:
            wire_name = UNMAPPED_PREFIX + label
            unmapped.append(label)
        else:
            wire_name = "head" if target == HEADSET else target
        body: dict = {"name": wire_name, "id": rb.id}
        if rb.tracked:
            body["position"] = list(rb.position)
            body["quat_xyzw"] = list(rb.quat_xyzw)
        else:
            body["tracked"] = False
            if target is not None:
                untracked.append(label)
        bodies.append(body)
    return bodies, tuple(untracked), tuple(unmapped)


def steamvr_bodies(poses: Mapping[str, tuple[float, ...] | None]
                   ) -> tuple[list[dict], tuple[str, ...]]:
    """SteamVR-style wire bodies from (x, y, z, qx, qy, qz, qw) poses per role.

    Returns:
        (bodies, untracked): the wire body objects; the roles that are untracked (None).
    """
    tracked = [pose for pose in poses.values() if pose is not None]
    # One batched conversion: a call per device costs ~0.2 ms each (einsum set-up), 6x per frame.
    rots = (quat_to_matrix(np.array([(p[6], p[3], p[4], p[5]) for p in tracked], dtype=float))
            .tolist() if tracked else [])
    bodies: list[dict] = []
    untracked: list[str] = []
    k = 0
    for role, pose in poses.items():
        if pose is None:
            bodies.append({"role": role, "tracked": False})
            untracked.append(role)
            continue
        rot = rots[k]
        k += 1
        rows = [[*rot[i], float(t)] for i, t in enumerate(pose[:3])]
        bodies.append({"role": role, "matrix_3x4": rows})
    return bodies, tuple(untracked)


def wire_message(*, source: str, seq: int, capture_ns: int, style: str, basis: str,
                 bodies: list[dict], extra: Mapping | None = None) -> bytes:
    """One wire-format v1 message (compact UTF-8 JSON) with the given bodies."""
    message = {"version": WIRE_VERSION, "source": source, "seq": seq,
               "capture_ns": max(int(capture_ns), 0), "style": style, "basis": basis,
               "bodies": bodies}
    if extra:
        message.update({k: v for k, v in extra.items() if k not in message})
    return encode_message(message)


class FrameSequencer:
    """Wire sequence numbers from a device's frame counter.

    The wire seq advances by the device's frame step, so a gap in it is a dropped device frame,
    and it always increases: a device counter that goes back (Motive restarted, a recorded take
    looping, the streamer restarted) starts a new run instead of being refused as out of order
    by the server. A repeated frame number is a duplicate and gets no seq.

    Attributes:
        dropped: Device frames missing between consecutive frames, in total.
        restarts: Times the device counter went back.
        duplicates: Frames that repeated the previous frame number.
    """

    def __init__(self) -> None:
        self._seq = -1
        self._last: int | None = None
        self.dropped = self.restarts = self.duplicates = 0

    def next(self, frame_number: int | None) -> tuple[int | None, int]:
        """(seq or None for a duplicate, frames dropped just before this one)."""
        last, self._last = self._last, frame_number
        if frame_number is None or last is None:
            self._seq += 1
            return self._seq, 0
        if frame_number == last:
            self.duplicates += 1
            return None, 0
        if frame_number < last:
            self.restarts += 1
            self._seq += 1
            return self._seq, 0
        gap = frame_number - last
        self._seq += gap
        self.dropped += gap - 1
        return self._seq, gap - 1
