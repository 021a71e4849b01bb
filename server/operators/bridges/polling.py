"""What the polled bridges share (`openvr`, `pico`): their configuration, the poll clock, and a
device reader that asks the SDK for its state at a fixed rate.

OpenVR and the PICO SDK push nothing: a program asks them for the latest poses. The reader does
that on absolute deadlines (start + k / rate), as the fixed-rate loops here do, so the rate does
not drift with the time each poll takes; a poll that comes too late answers the latest deadline
passed and the deadlines skipped are counted (the status line's *dropped*), never made up in a
burst.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

from server.operators.bridges.common import BridgeCfg, BridgeError, DeviceSample
from server.operators.bridges.roles import load_roles

__all__ = ["MAX_RATE_HZ", "PollClock", "PolledCfg", "PolledReader", "import_sdk"]

MAX_RATE_HZ = 1000.0


def import_sdk(module: str, package: str, extra: str) -> ModuleType:
    """The optional SDK `module`, imported when a bridge connects (never at import time).

    Raises:
        BridgeError: it is not installed, or its native library does not load; the message
            says what to install (PyPI `package`, the project's optional extra `extra`).
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = isinstance(exc, ModuleNotFoundError) and exc.name == module
        why = "is not installed" if missing else f"does not load ({exc})"
        raise BridgeError(f"the {package} package {why}: pip install -e '.[{extra}]' in the "
                          f"extremcontrol checkout (or pip install {package})") from None
    except OSError as exc:  # a bundled native library that does not load
        raise BridgeError(f"the {package} package does not load ({exc}); reinstall it: "
                          f"pip install -e '.[{extra}]'") from None


@dataclass(kw_only=True)
class PolledCfg(BridgeCfg):
    """A bridge that polls an SDK.

    Attributes:
        roles: A JSON file mapping device serial numbers to roles (hmd, left_controller,
            right_controller, waist, left_foot, right_foot), for example {"LHR-1A2B3C4D":
            "waist"}; without it the headset and the controllers play their own roles and
            trackers none.
        rate_hz: Poll rate in [Hz] (1..1000).
    """

    source: str = "vr"
    roles: str | None = None
    rate_hz: float = 120.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 1.0 <= self.rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"rate {self.rate_hz:g} Hz: give 1..{MAX_RATE_HZ:g}")

    def load_roles(self) -> dict[str, str]:
        """The roles file's serial -> role, or {} without one.

        Raises:
            BridgeError: the file is missing or not a roles file.
        """
        return {} if self.roles is None else load_roles(self.roles)


class PollClock:
    """Poll deadlines at a fixed rate, on absolute times.

    Args:
        rate_hz: Polls per second.
        start_s: The first deadline (tick 0), on the caller's clock [s].
    """

    def __init__(self, rate_hz: float, start_s: float) -> None:
        self.period_s = 1.0 / rate_hz
        self._start_s = start_s
        self._next = 0  # index of the next deadline

    def wait_s(self, now_s: float) -> float:
        """Seconds from now_s to the next deadline (0 when it has passed)."""
        return max(self._start_s + self._next * self.period_s - now_s, 0.0)

    def tick(self, now_s: float) -> tuple[int, int]:
        """(index of the deadline this poll answers, deadlines skipped just before it).

        Call it once wait_s is 0: it answers the latest deadline passed at now_s.
        """
        latest = int((now_s - self._start_s) / self.period_s)
        k = max(self._next, latest)  # max: rounding may put a due deadline just below
        skipped = k - self._next
        self._next = k + 1
        return k, skipped


class PolledReader:
    """A DeviceReader (server/operators/bridges/run.py) over an SDK that is polled.

    Subclasses open and close the SDK and implement `poll`: one device frame as a DeviceSample,
    or None when there is nothing new. The sample's frame number is the tick index when the
    subclass gives none, so a skipped deadline shows as a dropped frame.

    Args:
        rate_hz: Poll rate [Hz].
        clock: Seconds, monotonic (time.monotonic); sleep: waits that long (time.sleep).
            Tests keep both real; they are parameters so the loop has one place for time.
    """

    kind = "polled"

    def __init__(self, rate_hz: float, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.rate_hz = rate_hz
        self.device = ""
        self.bad_packets = 0  # device values that were no pose (non-finite, cut short)
        self.unmapped: set[str] = set()  # every body is sent under a role: none is unmapped
        self.skipped = 0  # deadlines skipped because a poll came late
        self._poll_clock_started = False
        self._clock, self._sleep = clock, sleep
        self._poll_clock: PollClock | None = None

    def poll(self, tick: int, receive_ns: int) -> DeviceSample | None:
        raise NotImplementedError

    def read(self, timeout_s: float) -> list[DeviceSample]:
        """The next poll's sample: waits for the next deadline, or returns [] if it is more than
        timeout_s away (or the device has nothing new)."""
        now = self._clock()
        if self._poll_clock is None:
            # Started at the first read, not at open: the wait for the server's subscriber
            # between the two is no skipped deadline.
            self._poll_clock = PollClock(self.rate_hz, now)
        wait = self._poll_clock.wait_s(now)
        if wait > timeout_s:
            self._sleep(max(timeout_s, 0.0))
            return []
        if wait > 0:
            self._sleep(wait)
        first = self._poll_clock_started is False
        self._poll_clock_started = True
        tick, skipped = self._poll_clock.tick(self._clock())
        # Before the first poll nothing was published, so deadlines passed then (a preempted
        # thread) are no dropped frames, as the wire's first seq says too.
        self.skipped += 0 if first else skipped
        sample = self.poll(tick, time.monotonic_ns())
        return [] if sample is None else [sample]
