"""The UDP text packets of the paper's SteamVR streamer: bytes in, poses out; no sockets.

The format is the one `SteamVRPoseStreamer` sends (Genesis-Humanoid, branch `extremcontrol`,
`src/env/gs_env/real/steamvr/SteamVRPoseStreamer/Program.cs` and its README, at commit
8937f88 of 2026-02-27): one UTF-8 datagram per OpenVR frame, comma-separated, no spaces,
invariant-culture numbers::

    FRAME,<id>,HMD,x,y,z,qx,qy,qz,qw,LEFTHAND,x,y,z,qx,qy,qz,qw,LEFTBUTTON,<mask>,
    RIGHTHAND,...,RIGHTBUTTON,<mask>,WAIST,...,LEFTFOOT,...,RIGHTFOOT,...

(one line; wrapped here). `<id>` counts the streamer's loop from 1. Positions are metres and
quaternions (x, y, z, w), both in OpenVR's standing tracking space (right-handed, Y up, −Z
forward, X right: our `steamvr` basis), taken from `mDeviceToAbsoluteTracking`. A device that is
not connected or whose pose is not valid is sent as position (0, 0, 0) and quaternion
(0, 0, 0, 1): that exact pose means "untracked" here. The button masks: bit 0 primary, 1
secondary, 2 trigger click, 3 grip click, 4 joystick click.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["BUTTON_BLOCKS", "POSE_BLOCKS", "SteamVRFormatError", "SteamVRPacket", "parse_packet"]

#: Pose block label -> the wire format's SteamVR role.
POSE_BLOCKS: dict[str, str] = {"HMD": "hmd", "LEFTHAND": "left_controller",
                               "RIGHTHAND": "right_controller", "WAIST": "waist",
                               "LEFTFOOT": "left_foot", "RIGHTFOOT": "right_foot"}
#: Button block label -> the hand it belongs to.
BUTTON_BLOCKS: dict[str, str] = {"LEFTBUTTON": "left", "RIGHTBUTTON": "right"}
_UNTRACKED = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
MAX_PACKET_BYTES = 8192


class SteamVRFormatError(ValueError):
    """A datagram that is not a SteamVR streamer packet; the message says why."""


@dataclass(frozen=True)
class SteamVRPacket:
    """One parsed packet.

    Attributes:
        frame_id: The streamer's frame counter.
        poses: Per role (POSE_BLOCKS' values): (x, y, z, qx, qy, qz, qw) in the streamer's
            axes, or None when the device is untracked.
        buttons: Per hand ("left", "right"): the button mask (0 when the block is absent).
    """

    frame_id: int
    poses: dict[str, tuple[float, ...] | None]
    buttons: dict[str, int]


def _number(token: str, label: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise SteamVRFormatError(f"{label}: {token!r} is not a number") from None
    if not math.isfinite(value):
        raise SteamVRFormatError(f"{label}: {token!r} is not finite")
    return value


def parse_packet(data: bytes) -> SteamVRPacket:
    """Parse one datagram.

    Blocks may come in any order; every pose block must be present once.

    Raises:
        SteamVRFormatError: not UTF-8, not starting with FRAME,<id>, an unknown or repeated
            block, a block cut short, a number that is not a finite number, a missing pose block.
    """
    if len(data) > MAX_PACKET_BYTES:
        raise SteamVRFormatError(f"{len(data)} bytes; a packet is at most {MAX_PACKET_BYTES}")
    try:
        text = data.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise SteamVRFormatError("not UTF-8 text") from None
    parts = text.split(",")
    if len(parts) < 2 or parts[0] != "FRAME":
        raise SteamVRFormatError("does not start with FRAME,<id>")
    try:
        frame_id = int(parts[1])
    except ValueError:
        raise SteamVRFormatError(f"frame id {parts[1]!r} is not an integer") from None
    if frame_id < 0:
        raise SteamVRFormatError(f"frame id {frame_id} is negative")
    poses: dict[str, tuple[float, ...] | None] = {}
    buttons = {hand: 0 for hand in BUTTON_BLOCKS.values()}
    seen: set[str] = set()
    i = 2
    while i < len(parts):
        label = parts[i]
        if label in seen:
            raise SteamVRFormatError(f"block {label} appears twice")
        seen.add(label)
        if label in POSE_BLOCKS:
            if i + 8 > len(parts):
                raise SteamVRFormatError(f"block {label} has fewer than 7 numbers")
            pose = tuple(_number(t, label) for t in parts[i + 1:i + 8])
            if pose != _UNTRACKED:
                norm = math.sqrt(sum(v * v for v in pose[3:]))
                if not 0.5 < norm < 2.0:  # a zero or absurd quaternion is no rotation
                    raise SteamVRFormatError(f"block {label}: quaternion norm {norm:.3g}")
                pose = (*pose[:3], *(v / norm for v in pose[3:]))
            poses[POSE_BLOCKS[label]] = None if pose == _UNTRACKED else pose
            i += 8
        elif label in BUTTON_BLOCKS:
            if i + 2 > len(parts):
                raise SteamVRFormatError(f"block {label} has no mask")
            try:
                buttons[BUTTON_BLOCKS[label]] = int(parts[i + 1])
            except ValueError:
                raise SteamVRFormatError(f"{label}: {parts[i + 1]!r} is not an integer") from None
            i += 2
        else:
            raise SteamVRFormatError(f"unknown block {label!r}; known: "
                                     f"{', '.join([*POSE_BLOCKS, *BUTTON_BLOCKS])}")
    missing = [label for label in POSE_BLOCKS if label not in seen]
    if missing:
        raise SteamVRFormatError(f"no {', '.join(missing)} block")
    return SteamVRPacket(frame_id=frame_id, poses=poses, buttons=buttons)
