"""`bridge openvr`: SteamVR's headset, controllers and trackers on this PC, polled through
pyopenvr (the `openvr` package on PyPI, an optional extra: `pip install -e '.[openvr]'`).

Every openvr call is in `OpenVRDevices` (the adapter: connect, poses, close); the poses become
wire bodies in openvr_poses.py, the roles come from roles.py, the pacing from polling.py. The
bridge joins SteamVR as a *background* application: it needs SteamVR running and never starts
it, renders nothing and takes no input focus.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from server.operators.bridges.common import BridgeError, DeviceSample
from server.operators.bridges.openvr_poses import DevicePose, openvr_bodies
from server.operators.bridges.polling import PolledCfg, PolledReader, import_sdk
from server.operators.bridges.roles import assign_roles, describe_roles

__all__ = ["OpenVRCfg", "OpenVRDevices", "OpenVRReader", "OpenVRSource"]


@dataclass(kw_only=True)
class OpenVRCfg(PolledCfg):
    """`bridge openvr`: SteamVR devices on this PC through OpenVR (pyopenvr), standing universe.

    Attributes:
        roles: A JSON file mapping device serial numbers (as SteamVR shows them, "LHR-...") to
            roles (hmd, left_controller, right_controller, waist, left_foot, right_foot), for
            example {"LHR-1A2B3C4D": "waist"}; without it the headset and the controllers play
            their own roles and trackers none.
    """


class OpenVRSource(Protocol):
    """The adapter OpenVRReader polls (OpenVRDevices, or a recorded sequence in tests)."""

    def connect(self) -> None: ...
    def poses(self) -> dict[str, DevicePose]: ...
    def close(self) -> None: ...


class OpenVRDevices:
    """All calls into pyopenvr: the runtime, the device list and the poses.

    `openvr` is imported by `connect`, so the project imports and runs without it.
    """

    def __init__(self) -> None:
        self._ov: Any = None
        self._vr: Any = None
        self._poses: Any = None
        self._known: dict[int, tuple[int, str]] = {}  # device index -> (device class, serial)

    def connect(self) -> None:
        """Join the running SteamVR.

        Raises:
            BridgeError: pyopenvr is missing, or SteamVR is not running (or has no runtime).
        """
        ov = import_sdk("openvr", "openvr", "openvr")
        try:
            vr = ov.init(ov.VRApplication_Background)
        except ov.error_code.OpenVRError as exc:
            detail = f"{type(exc).__name__}{': ' + str(exc) if str(exc) else ''}"
            raise BridgeError(f"SteamVR does not answer ({detail}): start SteamVR on this PC "
                              "first (the bridge joins it as a background application and "
                              "never starts it)") from None
        self._ov, self._vr = ov, vr
        self._poses = (ov.TrackedDevicePose_t * ov.k_unMaxTrackedDeviceCount)()
        self._hands = {ov.TrackedControllerRole_LeftHand: "left_controller",
                       ov.TrackedControllerRole_RightHand: "right_controller"}
        self._posed = {ov.TrackedDeviceClass_HMD, ov.TrackedDeviceClass_Controller,
                       ov.TrackedDeviceClass_GenericTracker}  # not base stations

    def _identify(self, index: int) -> tuple[int, str]:
        ov, vr = self._ov, self._vr
        device_class = int(vr.getTrackedDeviceClass(index))
        try:
            serial = vr.getStringTrackedDeviceProperty(index, ov.Prop_SerialNumber_String)
        except ov.error_code.OpenVRError:
            serial = ""
        known = (device_class, serial or f"device-{index}")
        self._known[index] = known
        return known

    def poses(self) -> dict[str, DevicePose]:
        """Serial number -> pose of every connected headset, controller and tracker, as of now
        (prediction 0 s) in the standing universe."""
        ov, vr = self._ov, self._vr
        vr.getDeviceToAbsoluteTrackingPose(ov.TrackingUniverseStanding, 0.0, self._poses)
        out: dict[str, DevicePose] = {}
        for index, pose in enumerate(self._poses):
            if not pose.bDeviceIsConnected:
                self._known.pop(index, None)  # the slot may hold another device later
                continue
            device_class, serial = self._known.get(index) or self._identify(index)
            if device_class not in self._posed:
                continue
            own: str | None = None
            if device_class == ov.TrackedDeviceClass_HMD:
                own = "hmd"
            elif device_class == ov.TrackedDeviceClass_Controller:
                # Asked every poll: SteamVR reassigns hands when controllers are swapped.
                own = self._hands.get(int(vr.getControllerRoleForTrackedDeviceIndex(index)))
            m = pose.mDeviceToAbsoluteTracking.m
            matrix = tuple((float(m[r][0]), float(m[r][1]), float(m[r][2]), float(m[r][3]))
                           for r in range(3))
            out[serial] = DevicePose(matrix, bool(pose.bPoseIsValid), own)
        return out

    def close(self) -> None:
        if self._vr is not None:
            self._vr = None
            self._ov.shutdown()


class OpenVRReader(PolledReader):
    """Polls SteamVR's poses at cfg.rate_hz and sends the six roles (SteamVR style).

    Args:
        cfg: The bridge's configuration.
        roles: Serial -> role (the roles file), or {}.
        devices: The adapter; OpenVRDevices() by default.
        **clock: `clock` and `sleep` for PolledReader.

    Attributes:
        left_out: Serials of devices seen that play no role.
    """

    kind = "openvr"

    def __init__(self, cfg: OpenVRCfg, roles: Mapping[str, str],
                 devices: OpenVRSource | None = None, **clock: Any) -> None:
        super().__init__(cfg.rate_hz, **clock)
        self.cfg, self.roles = cfg, dict(roles)
        self.devices: OpenVRSource = OpenVRDevices() if devices is None else devices
        self.device = "SteamVR"
        self.left_out: set[str] = set()
        self._found = ""

    def open(self) -> None:
        """Connect, and note which device plays which role (for the first status line).

        Raises:
            BridgeError: pyopenvr is missing or SteamVR is not running.
        """
        self.devices.connect()
        try:
            present = self.devices.poses()
        except Exception:
            self.devices.close()
            raise
        played, left_out = assign_roles(((s, d.own_role) for s, d in present.items()),
                                        self.roles)
        self._found = describe_roles(played, present, left_out)

    def describe(self) -> str:
        return (f"SteamVR (OpenVR, standing universe) at {self.rate_hz:g} Hz: {self._found}")

    def close(self) -> None:
        self.devices.close()

    def poll(self, tick: int, receive_ns: int) -> DeviceSample | None:
        bodies, untracked, left_out, bad = openvr_bodies(self.devices.poses(), self.roles)
        self.bad_packets += bad
        self.left_out.update(left_out)
        # The poses are for the instant of the call (prediction 0 s): receive_ns, taken just
        # before it, is their capture time on this PC's clock.
        return DeviceSample(frame_number=tick, style="steamvr", basis="steamvr", bodies=bodies,
                            untracked=untracked, receive_ns=receive_ns)
