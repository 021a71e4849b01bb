"""OpenVR device poses as SteamVR-style wire bodies (pure: values in, values out; no openvr).

`IVRSystem::GetDeviceToAbsoluteTrackingPose` gives, per device, `mDeviceToAbsoluteTracking`
(an `HmdMatrix34_t`, `m[3][4]`: the rotation's rows with the translation in metres as the fourth
column) in the chosen universe, and `bPoseIsValid`. In the standing universe the axes are
right-handed, +Y up, +X right, −Z forward (pyopenvr's `HmdMatrix34_t` docstring; our `steamvr`
basis), which is what the wire's SteamVR style carries unchanged: `m[i][j]` goes to
`matrix_3x4[i][j]` (docs/wire-format.md, *SteamVR style bodies*).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

from server.operators.bridges.roles import assign_roles

__all__ = ["DevicePose", "Matrix34", "openvr_bodies"]

#: 3 rows of 4 numbers, row-major [R | t].
Matrix34 = tuple[tuple[float, float, float, float], ...]


class DevicePose(NamedTuple):
    """One device's pose this poll.

    Attributes:
        matrix: mDeviceToAbsoluteTracking as 3 rows of 4 floats (rotation | translation [m]).
        valid: bPoseIsValid.
        own_role: The role OpenVR gives it: "hmd" (the headset), "left_controller" /
            "right_controller" (a controller's TrackedControllerRole), else None (trackers, and
            controllers without a hand).
    """

    matrix: Matrix34
    valid: bool
    own_role: str | None = None


def _usable(matrix: Matrix34) -> bool:
    return len(matrix) == 3 and all(len(row) == 4 and all(math.isfinite(v) for v in row)
                                    for row in matrix)


def openvr_bodies(devices: Mapping[str, DevicePose], roles: Mapping[str, str]
                  ) -> tuple[list[dict], tuple[str, ...], list[str], int]:
    """The six roles' wire bodies from one poll.

    Args:
        devices: Serial number -> pose, for the devices connected now.
        roles: The roles file (serial -> role).

    Returns:
        (bodies, untracked, left_out, bad): one body per role in ROLES order, ``{"role": r,
        "matrix_3x4": rows, "serial": s}`` or ``{"role": r, "tracked": false}`` (no device
        plays the role, it is not connected, its pose is not valid, or its matrix is not
        finite); the untracked roles; the serials of connected devices that play no role; how
        many matrices were not finite or not 3x4 (sent as untracked).
    """
    played, left_out = assign_roles(((s, d.own_role) for s, d in devices.items()), roles)
    bodies: list[dict] = []
    untracked: list[str] = []
    bad = 0
    for role, serial in played.items():
        pose = devices.get(serial) if serial is not None else None
        usable = pose is not None and _usable(pose.matrix)
        if pose is not None and not usable:
            bad += 1
        if pose is None or not pose.valid or not usable:
            body: dict = {"role": role, "tracked": False}
            if serial is not None:
                body["serial"] = serial
            bodies.append(body)
            untracked.append(role)
            continue
        bodies.append({"role": role, "matrix_3x4": [[float(v) for v in row]
                                                    for row in pose.matrix],
                       "serial": serial})
    return bodies, tuple(untracked), left_out, bad
