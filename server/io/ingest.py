"""Ingestion: the newest valid frame per source, written by zenoh's thread, read by the loop.

`FrameStore.receive` decodes, validates and converts a message outside any lock, then takes the
lock only to check the sequence number, swap the source's newest frame and bump counters, so the
loop's `latest` never waits for a decode (the paper's non-blocking pipeline: at query time the
frame is at most one stream cycle old). `ZenohIngest` subscribes to every input key and feeds a
store from zenoh's callback thread.

Sequence rule: a frame whose seq is not above the last accepted one of its source is
``out_of_order``, except when the source has gone stale (no valid frame for `stale_after_s`):
then it is taken as a restarted streamer and accepted (counted in `StreamHealth.restarts`).
"""

from __future__ import annotations

import os
import threading
import time
from collections import Counter
from collections.abc import Mapping

from server.io.body_map import BODY_MAP_CAUSES, BodyMap, default_body_map, load_body_map
from server.io.frames import PoseFrame
from server.io.stream_health import StreamHealth, StreamStats
from server.io.wire import SOURCE_PATTERN, WIRE_CAUSES, WireError, decode
from server.io.zenoh_config import INPUT_KEY_EXPR, ZenohCfg, source_of_key

__all__ = ["REJECTION_CAUSES", "FrameStore", "StreamHealth", "ZenohIngest", "load_body_maps"]

#: Every cause a frame can be rejected for, in the order the checks run.
REJECTION_CAUSES: tuple[str, ...] = (WIRE_CAUSES + BODY_MAP_CAUSES
                                     + ("out_of_order", "too_many_sources"))


def load_body_maps(files: Mapping[str, str | os.PathLike]) -> dict[str, BodyMap]:
    """Per source id, the body map read from its file (server.io.body_map.load_body_map).

    Read once, when a server or a headless run starts, so a bad file stops the start instead of
    rejecting every frame later.

    Raises:
        ValueError: A source id that is not one, or a file that is missing, unreadable or not a
            body map; the message names the source and the file.
    """
    maps = {}
    for source, path in files.items():
        if not SOURCE_PATTERN.fullmatch(source):
            raise ValueError(f"body map for {source!r}: a source id must match "
                             "[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
        try:
            maps[source] = load_body_map(path)
        except (OSError, ValueError) as exc:
            detail = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise ValueError(f"body map for source {source!r} ({path}): {detail}") from None
    return maps


class FrameStore:
    """Thread-safe store of the newest valid frame of each source.

    Args:
        body_maps: Per source id, the body map to use; other sources use the default map of
            their style (server.io.body_map.default_body_map).
        stale_after_s: A source with no valid frame for longer than this is stale, in [s].
        window_s: Window of the rate and jitter statistics, in [s].
        max_sources: Most sources tracked; frames of further new sources are rejected as
            too_many_sources (so a flood of made-up source ids cannot grow memory).
    """

    def __init__(self, body_maps: Mapping[str, BodyMap] | None = None,
                 stale_after_s: float = 0.25, *, window_s: float = 2.0,
                 max_sources: int = 64) -> None:
        if stale_after_s <= 0:
            raise ValueError(f"stale_after_s must be positive, got {stale_after_s}")
        self.body_maps = dict(body_maps or {})
        self.stale_after_s = stale_after_s
        self._stale_ns = int(stale_after_s * 1e9)
        self._window_s = window_s
        self._max_sources = max_sources
        self._cond = threading.Condition(threading.Lock())
        self._latest: dict[str, PoseFrame] = {}
        self._stats: dict[str, StreamStats] = {}  # sources with a valid frame
        self._rejected_only: dict[str, StreamStats] = {}  # seen, but never valid (yet)
        self._totals: Counter[str] = Counter()
        self._accepted = 0
        self._last_rejection: tuple[str, str | None, str] | None = None
        self._taps: tuple = ()
        self.tap_errors = 0

    def add_tap(self, tap) -> None:
        """Call `tap(payload, receive_ns, frame_or_None)` after every receive, accepted or not.

        For raw-input recording and measurements; it runs on the receiving thread, outside the
        lock, so keep it short. An exception in a tap is counted in `tap_errors`, never raised.
        """
        self._taps = (*self._taps, tap)

    def remove_tap(self, tap) -> None:
        self._taps = tuple(t for t in self._taps if t is not tap)

    # ------------------------------------------------------------------ writing (any thread)
    def receive(self, payload: bytes, receive_ns: int | None = None, *,
                key: str | None = None) -> PoseFrame | None:
        """Decode, validate and convert a message; keep it if it is its source's newest valid one.

        Never raises for any payload: a rejected frame is counted by cause and gives None.

        Args:
            payload: The message bytes.
            receive_ns: Arrival time in [ns] (`time.monotonic_ns()` when None; the loop's clock in
                lock-step runs).
            key: The zenoh key it came on; its last chunk must equal the message's source.

        Returns:
            The accepted frame, or None when rejected.
        """
        if receive_ns is None:
            receive_ns = time.monotonic_ns()
        frame = self._receive(payload, receive_ns, key)
        for tap in self._taps:
            try:
                tap(payload, receive_ns, frame)
            except Exception:  # noqa: BLE001 - a tap must not break ingestion
                self.tap_errors += 1
        return frame

    def _receive(self, payload: bytes, receive_ns: int, key: str | None) -> PoseFrame | None:
        """The body of `receive`: returns the accepted frame or None."""
        try:
            wire = decode(payload, expect_source=None if key is None else source_of_key(key))
            body_map = self.body_maps.get(wire.source) or default_body_map(wire.style)
            positions, quats = body_map.assign(wire)
            frame = PoseFrame(source=wire.source, seq=wire.seq, capture_ns=wire.capture_ns,
                              receive_ns=receive_ns, positions=positions, quats=quats,
                              style=wire.style)
        except WireError as exc:
            self._reject(exc.cause, exc.source, exc.detail)
            return None
        except Exception as exc:  # noqa: BLE001 - a bug must not take the input thread down
            self._reject("malformed", None, f"unexpected {type(exc).__name__}: {exc}")
            return None
        with self._cond:
            stats = self._stats.get(frame.source)
            if stats is None:
                if len(self._stats) >= self._max_sources:
                    self._reject_locked("too_many_sources", None,
                                        f"already tracking {self._max_sources} sources")
                    return None
                stats = self._rejected_only.pop(frame.source, None) or StreamStats(
                    self._window_s)
                self._stats[frame.source] = stats
            elif frame.seq <= stats.last_seq:
                # seq >= 0 > the initial last_seq of -1, so this source has accepted a frame.
                assert stats.last_receive_ns is not None
                if receive_ns - stats.last_receive_ns <= self._stale_ns:
                    self._reject_locked("out_of_order", frame.source,
                                        f"seq {frame.seq} after {stats.last_seq}")
                    return None
                stats.restarts += 1
            stats.accept(receive_ns, frame.seq)
            self._latest[frame.source] = frame
            self._accepted += 1
            self._cond.notify_all()
        return frame

    def _reject(self, cause: str, source: str | None, detail: str) -> None:
        with self._cond:
            self._reject_locked(cause, source, detail)

    def _reject_locked(self, cause: str, source: str | None, detail: str) -> None:
        self._totals[cause] += 1
        self._last_rejection = (cause, source, detail)
        if source is None:
            return
        stats = self._stats.get(source) or self._rejected_only.get(source)
        if stats is None and len(self._rejected_only) < self._max_sources:
            stats = self._rejected_only[source] = StreamStats(self._window_s)
        if stats is not None:
            stats.reject(cause, detail)

    def forget(self, source: str) -> None:
        """Drop a source: its frame, statistics and sequence memory."""
        with self._cond:
            self._latest.pop(source, None)
            self._stats.pop(source, None)
            self._rejected_only.pop(source, None)

    # ------------------------------------------------------------------ reading (any thread)
    def latest(self, source: str) -> PoseFrame | None:
        """The newest valid frame of `source`, or None."""
        return self._latest.get(source)  # a dict read is atomic; frames are immutable

    def sources(self) -> list[str]:
        """Sources that sent at least one valid frame, sorted."""
        with self._cond:
            return sorted(self._stats)

    def is_stale(self, source: str, now_ns: int | None = None) -> bool:
        """True when `source` has no valid frame newer than `stale_after_s` (or none at all)."""
        frame = self._latest.get(source)
        if frame is None:
            return True
        now_ns = time.monotonic_ns() if now_ns is None else now_ns
        return now_ns - frame.receive_ns > self._stale_ns

    def health(self, now_ns: int | None = None) -> dict[str, StreamHealth]:
        """Per source (valid or only rejected so far), a snapshot of its stream's health."""
        now_ns = time.monotonic_ns() if now_ns is None else now_ns
        with self._cond:
            everyone = self._rejected_only | self._stats
            return {s: st.snapshot(s, now_ns, self.stale_after_s)
                    for s, st in sorted(everyone.items())}

    def rejected(self) -> dict[str, int]:
        """Rejected frames by cause, every cause listed, over all sources (and unparseable ones)."""
        with self._cond:
            return {cause: self._totals.get(cause, 0) for cause in REJECTION_CAUSES}

    def accepted(self) -> int:
        """Valid frames accepted in total."""
        return self._accepted

    def last_rejection(self) -> tuple[str, str | None, str] | None:
        """(cause, source or None, detail) of the newest rejection, for a streamer's developer."""
        return self._last_rejection

    def wait_for(self, source: str | None = None, timeout_s: float | None = None
                 ) -> PoseFrame | None:
        """Block until `source` (any source when None) has a valid frame; None on timeout.

        For start-up only (a headless run waiting for an external streamer), never the loop.
        """
        def ready() -> PoseFrame | None:
            if source is not None:
                return self._latest.get(source)
            return next(iter(self._latest.values()), None)

        with self._cond:
            self._cond.wait_for(lambda: ready() is not None, timeout_s)
            return ready()


class ZenohIngest:
    """Subscribes to every input key (`INPUT_KEY_EXPR`) and feeds a FrameStore.

    Stamps `time.monotonic_ns()` first thing in zenoh's callback, so `receive_ns` excludes the
    decode. A context manager; `close` undeclares the subscriber and closes the session it opened.

    Args:
        store: Where frames go.
        cfg: Session configuration (the server side listens by default).
        session: An open zenoh session to use instead of opening one (it stays open on close).
    """

    def __init__(self, store: FrameStore, cfg: ZenohCfg | None = None, *, session=None) -> None:
        self.store = store
        self.cfg = cfg or ZenohCfg()
        self.samples = 0
        self._owns_session = session is None
        self._session = self.cfg.open() if session is None else session
        try:
            self._subscriber = self._session.declare_subscriber(INPUT_KEY_EXPR, self._on_sample)
        except Exception:
            self.close()
            raise

    @property
    def session(self):
        """The zenoh session (the lead's state publisher may share it)."""
        return self._session

    def _on_sample(self, sample) -> None:
        receive_ns = time.monotonic_ns()
        self.samples += 1
        try:
            payload, key = sample.payload.to_bytes(), str(sample.key_expr)
        except Exception as exc:  # noqa: BLE001
            self.store._reject("malformed", None, f"unreadable sample: {exc}")
            return
        self.store.receive(payload, receive_ns, key=key)

    def close(self) -> None:
        """Stop receiving; idempotent."""
        subscriber, self._subscriber = getattr(self, "_subscriber", None), None
        if subscriber is not None:
            subscriber.undeclare()
        session, self._session = self._session, None
        if session is not None and self._owns_session:
            session.close()

    def __enter__(self) -> ZenohIngest:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
