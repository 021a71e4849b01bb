"""PICO poses from the XRoboToolkit SDK as SteamVR-style wire bodies (pure: values in, values out).

What `xrobotoolkit_sdk` (PyPI `xrobotoolkit-sdk` 1.1.0, the Python binding of the XRoboToolkit
PC Service SDK; source XR-Robotics/XRoboToolkit-PC-Service-Pybind `bindings/py_bindings.cpp`)
returns, read in that source:

- `get_headset_pose()`, `get_left_controller_pose()`, `get_right_controller_pose()`: 7 floats
  `[x, y, z, qx, qy, qz, qw]`, parsed in that order from the headset's "pose" string. A device
  that is not valid (`"valid": false`), missing, or not seen yet gives all zeros: a zero
  quaternion, which is no rotation, so it means "untracked" here.
- `num_motion_data_available()`, `get_motion_tracker_pose()` (one `[x, y, z, qx, qy, qz, qw]`
  per tracker, at most 3), `get_motion_tracker_serial_numbers()` (same order): the PICO motion
  trackers, known by serial number.
- `get_time_stamp_ns()`, `get_motion_timestamp_ns()`: the headset's stamps of its latest frame
  (its own clock, 0 before the first frame); they tell a new frame from a repeated one.

Axes: positions in metres in the headset's tracking space, +Y up, +X right, −Z forward (OpenXR's
convention): GR00T-WholeBodyControl turns them to Z up with `R_HEADSET_TO_WORLD = [[0, 0, −1],
[−1, 0, 0], [0, 1, 0]]` (`decoupled_wbc/control/teleop/streamers/pico_streamer.py`), which is
exactly our `steamvr` basis, so the bridge sends `"basis": "steamvr"`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from server.operators.bridges.messages import steamvr_bodies
from server.operators.bridges.roles import assign_roles

__all__ = ["FIXED_DEVICES", "PicoState", "pico_bodies", "pico_pose"]

Pose7 = tuple[float, ...]
#: Device key -> its own role, for the devices the SDK gives no serial.
FIXED_DEVICES: dict[str, str] = {"headset": "hmd", "left_controller": "left_controller",
                                 "right_controller": "right_controller"}
_MIN_QUAT_NORM = 0.5  # below: the SDK's cleared pose (zeros), never a real rotation


@dataclass(frozen=True)
class PicoState:
    """One poll of the SDK.

    Attributes:
        timestamp_ns: get_time_stamp_ns(), on the headset's clock; 0 before the first frame.
        motion_timestamp_ns: get_motion_timestamp_ns(); 0 without motion trackers.
        headset, left_controller, right_controller: (x, y, z, qx, qy, qz, qw) [m], all zeros
            when not tracked.
        trackers: Motion tracker serial -> (x, y, z, qx, qy, qz, qw).
    """

    timestamp_ns: int = 0
    motion_timestamp_ns: int = 0
    headset: Pose7 = (0.0,) * 7
    left_controller: Pose7 = (0.0,) * 7
    right_controller: Pose7 = (0.0,) * 7
    trackers: Mapping[str, Pose7] = field(default_factory=dict)

    def devices(self) -> dict[str, Pose7]:
        """Device key (FIXED_DEVICES' keys, tracker serials) -> pose."""
        return {"headset": self.headset, "left_controller": self.left_controller,
                "right_controller": self.right_controller, **self.trackers}


def pico_pose(values: Pose7) -> tuple[Pose7 | None, bool]:
    """(pose with a unit quaternion, or None when untracked; whether the values were bad).

    Bad: not 7 numbers, or not finite (sent as untracked too).
    """
    if len(values) != 7 or not all(math.isfinite(v) for v in values):
        return None, True
    qx, qy, qz, qw = values[3:]
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if norm < _MIN_QUAT_NORM:
        return None, False
    return (*values[:3], qx / norm, qy / norm, qz / norm, qw / norm), False


def pico_bodies(state: PicoState, roles: Mapping[str, str]
                ) -> tuple[list[dict], tuple[str, ...], list[str], int]:
    """The six roles' wire bodies from one poll.

    Args:
        state: The poll.
        roles: The roles file (motion tracker serial, or "headset" / "left_controller" /
            "right_controller", -> role).

    Returns:
        (bodies, untracked, left_out, bad): one body per role in ROLES order (matrix_3x4 from
        the quaternion, or "tracked": false), a motion tracker's with its "serial"; the
        untracked roles; the devices that play no role; how many poses were bad.
    """
    devices = state.devices()
    played, left_out = assign_roles(((k, FIXED_DEVICES.get(k)) for k in devices), roles)
    poses: dict[str, Pose7 | None] = {}
    bad = 0
    for role, key in played.items():
        pose, was_bad = pico_pose(devices[key]) if key in devices else (None, False)
        poses[role] = pose
        bad += was_bad
    bodies, untracked = steamvr_bodies(poses)
    for body in bodies:
        key = played[body["role"]]
        if key is not None and key not in FIXED_DEVICES:
            body["serial"] = key
    return bodies, untracked, left_out, bad
