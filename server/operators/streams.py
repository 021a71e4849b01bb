"""Operator sources without hardware: synthetic and replayed streams of wire messages.

A stream is a numbered sequence of messages with times relative to its start: message n is due
at `time_ns(n)` and `payload(n)` renders it. `payloads_until(t_s)` steps a stream in lock-step
with the loop's simulated clock; `ZenohPublisherThread` publishes one over zenoh in real time on
absolute deadlines, exactly like a real streamer.
"""

from __future__ import annotations

import bisect
import json
import math
import os
import threading
import time

import numpy as np

from server.io.bases import basis_matrix
from server.io.replay_format import read_replay
from server.io.wire import SOURCE_PATTERN, STYLES, encode, encode_message
from server.io.zenoh_config import ZenohCfg, input_key
from server.operators.synthetic_operator import BODY_NAMES, SwitchableOperator, SyntheticOperator

__all__ = ["STAMPS", "STEAMVR_DEVICES", "ReplayStream", "SyntheticStream", "ZenohPublisherThread"]

#: SteamVR role -> index into the synthetic operator's BODY_NAMES (the waist tracker is the
#: pelvis, the headset is the head; there is no torso tracker).
STEAMVR_DEVICES: dict[str, int] = {"waist": 0, "hmd": 6, "left_controller": 2,
                                   "right_controller": 3, "left_foot": 4, "right_foot": 5}
_OPTITRACK_BODIES = BODY_NAMES[:6]
STAMPS: tuple[str, ...] = ("deadline", "send", "stream")
_PLACEHOLDER_NS = 2**62 + 12345  # digits no real stamp has, swapped for the send time
_PLACEHOLDER = b'"capture_ns":%d' % _PLACEHOLDER_NS


class _Stream:
    """Lock-step stepping shared by every stream."""

    source: str
    count: int | None  # messages in the stream; None when endless

    def __init__(self) -> None:
        self._next = 0

    def time_ns(self, n: int) -> int:
        raise NotImplementedError

    def payload(self, n: int, capture_ns: int | None = None) -> bytes:
        raise NotImplementedError

    def payloads_until(self, t_s: float) -> list[tuple[int, bytes]]:
        """Every message due at or before `t_s` (seconds from the stream start) not produced
        yet, as (capture_ns, payload); capture_ns is the message's time from the start in [ns]."""
        limit = round(t_s * 1e9)
        out = []
        while (self.count is None or self._next < self.count) and \
                self.time_ns(self._next) <= limit:
            out.append((self.time_ns(self._next), self.payload(self._next)))
            self._next += 1
        return out

    def index_until(self, limit_ns: int) -> int:
        """The last message index due at or before `limit_ns` from the start (-1 if none)."""
        raise NotImplementedError

    def rewind(self) -> None:
        """Start lock-step stepping from the first message again."""
        self._next = 0


class SyntheticStream(_Stream):
    """A SyntheticOperator rendered as wire messages at `rate_hz`.

    Message n has seq n and is captured at n / rate_hz from the stream start. OptiTrack style
    sends the six tracked bodies by name (ids 1..6); SteamVR style sends the waist tracker (the
    pelvis), the headset (the head: the torso is estimated from it at ingestion), both
    controllers and both foot trackers.

    Args:
        operator: The synthetic operator.
        source: Source id.
        style: "optitrack" or "steamvr".
        rate_hz: Message rate in [Hz].
        basis: The stream's axes (a preset name or a 3x3 rotation); poses are written in them.
    """

    count = None

    def __init__(self, operator: SyntheticOperator, source: str = "synthetic",
                 style: str = "optitrack", rate_hz: float = 120.0,
                 basis="motive_yup") -> None:
        super().__init__()
        if style not in STYLES:
            raise ValueError(f"unknown style {style!r}; choose one of {', '.join(STYLES)}")
        if not SOURCE_PATTERN.fullmatch(source):
            raise ValueError(f"source id {source!r} must match "
                             "[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
        if not (1.0 <= rate_hz <= 2000.0):
            raise ValueError(f"rate_hz must be within [1, 2000] Hz, got {rate_hz}")
        basis_matrix(basis)  # fail early on a bad basis
        self.operator, self.source, self.style = operator, source, style
        self.rate_hz, self.basis = float(rate_hz), basis
        self.duration_s = math.inf
        if style == "steamvr":
            self._names = tuple(STEAMVR_DEVICES)
            self._index = list(STEAMVR_DEVICES.values())
            self._ids = None
        else:
            self._names, self._index = _OPTITRACK_BODIES, list(range(6))
            self._ids = list(range(1, 7))

    def time_ns(self, n: int) -> int:
        return round(n * 1e9 / self.rate_hz)

    def index_until(self, limit_ns: int) -> int:
        n = math.floor(limit_ns * self.rate_hz / 1e9) + 1
        while n >= 0 and self.time_ns(n) > limit_ns:  # exact despite float rounding
            n -= 1
        return n

    def poses(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The bodies message n carries, our frame: positions (k, 3), quats (k, 4)."""
        positions, quats = self.operator.tracker_poses(self.time_ns(n) / 1e9)
        return positions[self._index], quats[self._index]

    def payload(self, n: int, capture_ns: int | None = None) -> bytes:
        positions, quats = self.poses(n)
        return encode(source=self.source, seq=n,
                      capture_ns=self.time_ns(n) if capture_ns is None else capture_ns,
                      style=self.style, names=self._names, positions=positions, quats=quats,
                      basis=self.basis, ids=self._ids)


MAX_REPLAY_BYTES = 256 * 2**20
"""Largest replay file a ReplayStream plays [bytes]; its payloads are held in memory."""


class ReplayStream(_Stream):
    """The messages of a replay file at their recorded rate, times relative to the first.

    Args:
        path: A replay file (server/io/replay_format.py).
        source: The source id to publish as. A file holding several sources plays the one
            named `source`; a file holding one source plays it, renamed to `source` if given.
            Messages that are not JSON objects are replayed verbatim.
    """

    def __init__(self, path, source: str | None = None) -> None:
        super().__init__()
        if source is not None and not SOURCE_PATTERN.fullmatch(source):
            raise ValueError(f"source id {source!r} must match "
                             "[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
        size = os.stat(path).st_size
        if size > MAX_REPLAY_BYTES:
            raise ValueError(f"replay {path} is {size / 2**20:.0f} MiB; at most "
                             f"{MAX_REPLAY_BYTES // 2**20} MiB plays (about 30 minutes of six "
                             "bodies at 120 Hz): split it")
        # Only the payloads stay in memory; the parsed message is needed again only to rename
        # or restamp it, and is parsed then (one per publish, far under a period).
        messages = []  # (receive_ns, payload, source or None, is a JSON object)
        for receive_ns, payload in read_replay(path):
            try:
                msg = json.loads(payload)
            except ValueError:
                msg = None
            is_object = isinstance(msg, dict)
            named = msg.get("source") if is_object else None
            messages.append((receive_ns, payload, named if isinstance(named, str) else None,
                             is_object))
        found = sorted({m[2] for m in messages if m[2] is not None})
        if len(found) > 1:
            if source not in found:
                raise ValueError(f"replay {path} holds sources {', '.join(found)}; name one")
            messages = [e for e in messages if not e[3] or e[2] == source]
            rename = None
        else:
            rename = source if found and source != found[0] else None
        if not messages:
            raise ValueError(f"replay {path} holds no messages")
        self.source = source or (found[0] if found else "replay")
        self._rename = rename
        t0 = messages[0][0]
        self._times = [r - t0 for r, _, _, _ in messages]
        self._payloads = [p for _, p, _, _ in messages]
        self._is_object = [o for _, _, _, o in messages]
        self.count = len(messages)
        self.duration_s = self._times[-1] / 1e9
        gaps = np.diff(self._times)
        positive = gaps[gaps > 0]
        #: The recorded rate (median interval), in [Hz].
        self.rate_hz = 1e9 / float(np.median(positive)) if positive.size else 120.0

    def time_ns(self, n: int) -> int:
        return self._times[n]

    def index_until(self, limit_ns: int) -> int:
        return bisect.bisect_right(self._times, limit_ns) - 1

    def payload(self, n: int, capture_ns: int | None = None) -> bytes:
        if not self._is_object[n] or (capture_ns is None and self._rename is None):
            return self._payloads[n]
        msg = json.loads(self._payloads[n])
        if self._rename is not None:
            msg["source"] = self._rename
        if capture_ns is not None:
            msg["capture_ns"] = capture_ns
        try:
            return encode_message(msg)
        except ValueError:  # a recorded NaN: replay it as recorded
            return self._payloads[n]


class ZenohPublisherThread:
    """Publishes a stream over zenoh in real time on absolute deadlines, like a real streamer.

    Message n goes out at start + stream.time_ns(n). Its capture_ns is, by `stamp`:
    "deadline": that deadline on this machine's `time.monotonic_ns()` clock (a camera stamps
    exposure, then sends), so a receiver on the same machine measures latency from the
    scheduled capture, including this thread's wake-up error; "send": `time.monotonic_ns()` read
    just before the put (patched into the pre-encoded message), for transport latency alone;
    "stream": the stream's own time from its start. A thread that falls more than
    two periods behind (the machine stalled) skips to the message now due, as a camera drops
    frames, instead of sending a burst of stale ones.

    Args:
        stream: A SyntheticStream or ReplayStream.
        cfg: Session configuration (a publisher connects: ZenohCfg.publisher()).
        key: Key expression; input_key(stream.source) by default.
        duration_s: Stop after this much stream time; None plays the stream to its end.
        stamp: "deadline", "send" or "stream".
        wait_for_subscriber_s: Wait up to this long for a matching subscriber before starting.
        session: An open zenoh session to use instead of opening one.

    Attributes:
        sent: Messages published. skipped: Messages dropped after a stall.
        late_max_ms: The worst lateness of a send past its deadline, in [ms].
    """

    def __init__(self, stream, cfg: ZenohCfg | None = None, key: str | None = None, *,
                 duration_s: float | None = None, stamp: str = "deadline",
                 wait_for_subscriber_s: float = 0.0, session=None) -> None:
        if stamp not in STAMPS:
            raise ValueError(f"stamp must be one of {', '.join(STAMPS)}, got {stamp!r}")
        self.stream = stream
        self.cfg = cfg or ZenohCfg.publisher()
        self.key = key or input_key(stream.source)
        self.duration_s = duration_s
        self.stamp = stamp
        self.wait_for_subscriber_s = wait_for_subscriber_s
        self.sent = self.skipped = 0
        self.late_max_ms = 0.0
        self.matched = False
        self._session, self._owns_session = session, session is None
        self._publisher = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def start(self) -> ZenohPublisherThread:
        """Open the session (errors surface here), then publish from a daemon thread."""
        import zenoh

        if self._session is None:
            self._session = self.cfg.open()
        self._publisher = self._session.declare_publisher(
            self.key, encoding=zenoh.Encoding.APPLICATION_JSON, express=True,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME)
        deadline = time.monotonic() + self.wait_for_subscriber_s
        while True:
            self.matched = self._publisher.matching_status.matching
            if self.matched or time.monotonic() >= deadline:
                break
            time.sleep(0.01)
        self._thread = threading.Thread(target=self._run, name=f"publish-{self.stream.source}",
                                        daemon=True)
        self._thread.start()
        return self

    def _last_index(self) -> int | None:
        count = self.stream.count
        if self.duration_s is None:
            return None if count is None else count - 1
        return self.stream.index_until(round(self.duration_s * 1e9))

    def _run(self) -> None:
        try:
            last = self._last_index()
            start_ns = time.monotonic_ns()
            period_ns = 1e9 / self.stream.rate_hz
            n = 0
            while not self._stop.is_set() and (last is None or n <= last):
                due_ns = start_ns + self.stream.time_ns(n)
                stamp = {"deadline": due_ns, "send": _PLACEHOLDER_NS}.get(self.stamp)
                payload = self.stream.payload(n, stamp)  # encoded before the deadline
                wait_s = (due_ns - time.monotonic_ns()) / 1e9
                if wait_s > 0 and self._stop.wait(wait_s):
                    break
                now_ns = time.monotonic_ns()
                if self.stamp == "send":
                    payload = payload.replace(_PLACEHOLDER, b'"capture_ns":%d' % now_ns, 1)
                self._publisher.put(payload)
                late_ns = now_ns - due_ns
                self.sent += 1
                self.late_max_ms = max(self.late_max_ms, late_ns / 1e6)
                n += 1
                if late_ns > 2 * period_ns:
                    n = self._index_due(n, start_ns, last)
        except BaseException as exc:  # noqa: BLE001 - reported through .error
            self.error = exc

    def _index_due(self, n: int, start_ns: int, last: int | None) -> int:
        due = max(n, self.stream.index_until(time.monotonic_ns() - start_ns))
        if last is not None:
            due = min(due, last)
        self.skipped += due - n
        return due

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the stream to end; True when it has."""
        if self._thread is not None:
            self._thread.join(timeout_s)
        return not self.running

    def stop(self) -> None:
        """Stop publishing and release the publisher (and the session it opened)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        publisher, self._publisher = self._publisher, None
        if publisher is not None:
            publisher.undeclare()
        if self._session is not None and self._owns_session:
            self._session.close()
            self._session = None

    def __enter__(self) -> ZenohPublisherThread:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def build_synthetic_stream(argument: str | None, operator) -> SyntheticStream:
    """The registry's builder of `synthetic` (server/operators/source_registry.py).

    Args:
        argument: Unused (the source takes none).
        operator: The operator's settings: `body` (HumanBody), `motion` (MotionCfg), `style`,
            `rate_hz`. The stream's operator is switchable, so a running server can change its
            motion (`stream.operator.switch`); until then it moves exactly as the plain one.
    """
    switchable = SwitchableOperator(SyntheticOperator(operator.body, operator.motion))
    return SyntheticStream(switchable, source="synthetic", style=operator.style,
                           rate_hz=operator.rate_hz)


def build_replay_stream(argument: str | None, operator=None) -> ReplayStream:
    """The registry's builder of `replay:FILE`: the file's messages at their recorded rate."""
    return ReplayStream(argument)
