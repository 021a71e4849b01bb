"""`bridge pico`: a PICO headset, its controllers and motion trackers, polled through the
XRoboToolkit PC Service SDK (`xrobotoolkit-sdk` on PyPI, imported as `xrobotoolkit_sdk`; an
optional extra: `pip install -e '.[pico]'`), as TWIST2 and GR00T-WholeBodyControl read it.

Every SDK call is in `PicoDevices` (the adapter: connect, state, close); the poses become wire
bodies in pico_poses.py, the roles come from roles.py, the pacing from polling.py. The SDK talks
to the XRoboToolkit PC Service on this PC, which the headset's XRoboToolkit app streams to.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from server.operators.bridges.common import BridgeError, DeviceSample
from server.operators.bridges.pico_poses import PicoState, pico_bodies
from server.operators.bridges.polling import PolledCfg, PolledReader, import_sdk

__all__ = ["PicoCfg", "PicoDevices", "PicoReader", "PicoSource"]

_FIRST_FRAME_S = 1.0  # open() waits this long for a first frame, to name the trackers found


@dataclass(kw_only=True)
class PicoCfg(PolledCfg):
    """`bridge pico`: a PICO headset, controllers and motion trackers (XRoboToolkit PC Service).

    Attributes:
        roles: A JSON file mapping PICO motion tracker serial numbers to roles (waist,
            left_foot, right_foot; or hmd, left_controller, right_controller to replace the
            headset or a controller), for example {"PC2310MLJ5050086": "waist"}; without it
            the headset and the controllers play their own roles and trackers none.
    """


class PicoSource(Protocol):
    """The adapter PicoReader polls (PicoDevices, or a recorded sequence in tests)."""

    def connect(self) -> None: ...
    def state(self) -> PicoState: ...
    def close(self) -> None: ...


class _StdoutToStderr:
    """Sends file descriptor 1 to stderr while the SDK runs.

    The SDK's C++ code prints progress ("initialize sdk", "device found", ...) to stdout from its
    own threads, which would break the bridge's contract of one JSON summary line on stdout.
    """

    def __init__(self) -> None:
        self._saved: int | None = None

    def start(self) -> None:
        sys.stdout.flush()
        self._saved = os.dup(1)
        os.dup2(2, 1)

    def stop(self) -> None:
        if self._saved is None:
            return
        sys.stdout.flush()
        with contextlib.suppress(OSError, AttributeError, TypeError):
            ctypes.CDLL(None).fflush(None)  # C stdio's buffer still holds the SDK's last words
        os.dup2(self._saved, 1)
        os.close(self._saved)
        self._saved = None


class PicoDevices:
    """All calls into xrobotoolkit_sdk; imported by `connect`, so the project runs without it."""

    def __init__(self) -> None:
        self._xrt: Any = None
        self._stdout = _StdoutToStderr()

    def connect(self) -> None:
        """Start the SDK (it connects to the PC Service in the background).

        Raises:
            BridgeError: xrobotoolkit-sdk is missing, or its init fails.
        """
        xrt = import_sdk("xrobotoolkit_sdk", "xrobotoolkit-sdk", "pico")
        self._stdout.start()
        try:
            xrt.init()
        except RuntimeError as exc:
            self._stdout.stop()
            raise BridgeError(f"the XRoboToolkit SDK does not start ({exc}): is another "
                              "program using it in this process, and is the XRoboToolkit PC "
                              "Service installed?") from None
        self._xrt = xrt

    def state(self) -> PicoState:
        """The SDK's latest frame. The stamps are read first: a frame that lands during the
        reads is mixed in, and its new stamp makes the next poll send it whole."""
        xrt = self._xrt
        stamp, motion_stamp = int(xrt.get_time_stamp_ns()), int(xrt.get_motion_timestamp_ns())
        trackers: dict[str, tuple[float, ...]] = {}
        if int(xrt.num_motion_data_available()) > 0:
            poses = xrt.get_motion_tracker_pose()
            serials = xrt.get_motion_tracker_serial_numbers()
            for i, (serial, pose) in enumerate(zip(serials, poses, strict=False)):
                trackers[str(serial) or f"tracker-{i}"] = tuple(map(float, pose))
        return PicoState(timestamp_ns=stamp, motion_timestamp_ns=motion_stamp,
                         headset=tuple(map(float, xrt.get_headset_pose())),
                         left_controller=tuple(map(float, xrt.get_left_controller_pose())),
                         right_controller=tuple(map(float, xrt.get_right_controller_pose())),
                         trackers=trackers)

    def close(self) -> None:
        xrt, self._xrt = self._xrt, None
        if xrt is not None:
            xrt.close()
        self._stdout.stop()


class PicoReader(PolledReader):
    """Polls the SDK at cfg.rate_hz and sends each new headset frame as the six roles.

    A poll whose stamps equal the last frame's sends nothing (counted in `repeats`), and so
    does one before the first frame (stamps 0): the status line then says it is waiting.

    Args:
        cfg: The bridge's configuration.
        roles: Serial -> role (the roles file), or {}.
        devices: The adapter; PicoDevices() by default.
        **clock: `clock` and `sleep` for PolledReader.

    Attributes:
        repeats: Polls that found no new frame.
        left_out: Keys of devices seen that play no role.
    """

    kind = "pico"

    def __init__(self, cfg: PicoCfg, roles: Mapping[str, str],
                 devices: PicoSource | None = None, **clock: Any) -> None:
        super().__init__(cfg.rate_hz, **clock)
        self.cfg, self.roles = cfg, dict(roles)
        self.devices: PicoSource = PicoDevices() if devices is None else devices
        self.device = "the PICO headset via the XRoboToolkit PC Service"
        self.repeats = 0
        self.left_out: set[str] = set()
        self._last_stamps: tuple[int, int] | None = None
        self._trackers: list[str] = []

    def open(self) -> None:
        """Start the SDK and wait up to 1 s for a first frame, to name the trackers found.

        Raises:
            BridgeError: xrobotoolkit-sdk is missing or does not start.
        """
        self.devices.connect()
        try:
            deadline = time.monotonic() + _FIRST_FRAME_S
            state = self.devices.state()
            while state.timestamp_ns == 0 and time.monotonic() < deadline:
                time.sleep(0.02)
                state = self.devices.state()
        except Exception:
            self.devices.close()
            raise
        self._trackers = sorted(state.trackers)

    def describe(self) -> str:
        by_file = ", ".join(f"{role} {key}" for key, role in self.roles.items()) or "no roles file"
        seen = (f"motion trackers seen: {', '.join(self._trackers)}" if self._trackers
                else "no motion tracker seen yet")
        return f"{self.device} at {self.rate_hz:g} Hz ({by_file}; {seen})"

    def close(self) -> None:
        self.devices.close()

    def poll(self, tick: int, receive_ns: int) -> DeviceSample | None:
        state = self.devices.state()
        stamps = (state.timestamp_ns, state.motion_timestamp_ns)
        if stamps == (0, 0):
            return None  # nothing from the headset yet, or it went away (the SDK clears all)
        if stamps == self._last_stamps:
            self.repeats += 1
            return None
        self._last_stamps = stamps
        bodies, untracked, left_out, bad = pico_bodies(state, self.roles)
        self.bad_packets += bad
        self.left_out.update(left_out)
        # The SDK has no frame counter (frame_number None: consecutive seq, no drop count),
        # and its stamps are on the headset's clock, which is not this PC's: the poll's time
        # stands for the capture.
        return DeviceSample(frame_number=None, style="steamvr", basis="steamvr", bodies=bodies,
                            untracked=untracked, receive_ns=receive_ns,
                            extra={"device_ns": state.timestamp_ns})
