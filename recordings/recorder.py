"""The episode recorder: the loop hands it every tick, a writer thread puts them on disk.

The loop thread only ever enqueues (`on_tick` costs a queue put, a few µs, and never blocks or
raises); one writer thread turns ticks into Arrow record batches and appends them, together with
the raw input stream and events, flushing at least every `flush_interval_s`. Start, stop and
discard go through the same queue, so every tick lands in the episode that was open when the
loop produced it. Memory stays bounded: the queue holds at most `queue_size` items (a few seconds)
and the writer at most one batch; when the disk falls that far behind, ticks are dropped and
counted rather than blocking the loop.

The raw input is what a client controls, so it is capped before it is queued (`on_raw`, on the
receiving thread): a rejected payload longer than `raw_rejected_keep_bytes` keeps only its head
(`recordings.raw_input.TruncatedPayload`), any payload over `raw_payload_max_bytes` too; a token
bucket on the receive clock admits at most `raw_input_bytes_per_s` of stored lines (plus one
`raw_input_burst_bytes` burst), rejected payloads only from the upper half of the bucket so that
a flood of garbage cannot starve the valid frames; and the queue holds at most
`raw_queue_bytes` of raw payloads. What does not fit is dropped; both are counted (status,
stop summary, and a `raw_input_limited` event in the episode).
"""

from __future__ import annotations

import fcntl
import os
import queue
import secrets
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path

from recordings.episode_writer import EpisodeFiles, episode_info
from recordings.errors import RecorderBusyError, RecordingError
from recordings.raw_input import TruncatedPayload
from recordings.storage import (
    EPISODE_FILE,
    EPISODES_DIR,
    MANIFEST_FILE,
    episode_dirs,
    read_json,
    recover_episode,
    remove_leftovers,
)
from recordings.writer import CLOSE, DISCARD, EVENT, RAW, START, STOP, TICK, WriterThread, warm_up

__all__ = ["MAX_TASK_CHARS", "Recorder", "RecorderCfg"]

MAX_TASK_CHARS = 1000
"""Longest task text of an episode [characters]: it is stored in episode.json and every export."""

@dataclass(kw_only=True)
class RecorderCfg:
    """The recorder's flush, batch and queue settings.

    Attributes:
        flush_interval_s: Longest time rows wait in memory before being flushed [s]; a SIGKILL
            loses at most about this much.
        batch_rows: Rows per Arrow record batch at most (a batch is also written when full).
        queue_size: Items (ticks, raw messages) the loop may be ahead of the writer; beyond, ticks
            are dropped and counted.
        compression: Arrow IPC buffer compression: "zstd", "lz4" or None.
        fsync: fsync at every flush (also survives power loss; costs only the writer thread).
        raw_input_bytes_per_s: Raw input stored per second of the receive clock at most
            [bytes/s], counted as the line each message takes (base64 size plus 96); the
            default holds ~2800 messages/s of 1 KiB (a 240 Hz mocap stream takes ~0.3 MB/s).
        raw_input_burst_bytes: Size of the token bucket [bytes]: how far a stream may run above
            the rate for a moment. Rejected payloads only draw from its upper half.
        raw_rejected_keep_bytes: A rejected payload longer than this keeps only its first
            `raw_rejected_keep_bytes` [bytes], marked as truncated.
        raw_payload_max_bytes: Any payload longer than this is truncated likewise [bytes]; the
            wire format accepts none longer (`server.io.wire.MAX_PAYLOAD_BYTES`).
        raw_queue_bytes: Raw payload bytes the queue may hold at most [bytes]; beyond (a stuck
            disk), raw messages are dropped and counted.
    """

    flush_interval_s: float = 0.5
    batch_rows: int = 256
    queue_size: int = 2048
    compression: str | None = "zstd"
    fsync: bool = True
    raw_input_bytes_per_s: float = 4.0 * 1024 * 1024
    raw_input_burst_bytes: int = 1024 * 1024
    raw_rejected_keep_bytes: int = 256
    raw_payload_max_bytes: int = 65536
    raw_queue_bytes: int = 8 * 1024 * 1024

    def __post_init__(self) -> None:
        if not self.raw_input_bytes_per_s > 0:
            raise ValueError(f"raw_input_bytes_per_s must be positive, got "
                             f"{self.raw_input_bytes_per_s}")
        for name in ("raw_rejected_keep_bytes", "raw_payload_max_bytes"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        # One largest line must fit in half the bucket and in the queue, or no such payload
        # could ever be stored.
        largest = _line_cost(max(self.raw_payload_max_bytes, self.raw_rejected_keep_bytes))
        if self.raw_input_burst_bytes < 2 * largest:
            raise ValueError(f"raw_input_burst_bytes must be at least {2 * largest} (twice the "
                             f"line of a {self.raw_payload_max_bytes}-byte payload), got "
                             f"{self.raw_input_burst_bytes}")
        if self.raw_queue_bytes < self.raw_payload_max_bytes + 1:
            raise ValueError(f"raw_queue_bytes must exceed raw_payload_max_bytes "
                             f"({self.raw_payload_max_bytes}), got {self.raw_queue_bytes}")


def _line_cost(payload_bytes: int) -> int:
    """Upper bound of the raw-input line of a payload of `payload_bytes` [bytes]: its base64
    (every line form is at most that: embedded JSON is shorter) plus the JSON around it
    (at most 83 bytes: two 20-digit integers, keys, quotes, newline)."""
    return 4 * ((payload_bytes + 1 + 2) // 3) + 96  # + 1: a truncated head's NUL mark


class _Queue(queue.Queue):
    """The recorder's queue; also keeps the bytes of the raw payloads it holds (`raw_bytes`),
    updated under the queue's own mutex as items go in and out."""

    def _init(self, maxsize: int) -> None:
        super()._init(maxsize)
        self.raw_bytes = 0

    def _put(self, item) -> None:
        super()._put(item)
        if item[0] == RAW:
            self.raw_bytes += len(item[1][2])

    def _get(self):
        item = super()._get()
        if item[0] == RAW:
            self.raw_bytes -= len(item[1][2])
        return item


@dataclass
class _Active:
    """The loop-side view of the open episode."""

    id: str
    task: str
    policy_hz: float
    started: float
    enqueued: int = 0
    dropped: int = 0
    raw_dropped: int = 0  # raw messages not stored at all (bucket empty, queue full)
    raw_dropped_bytes: int = 0  # their received length
    raw_truncated: int = 0  # raw messages stored as their head only
    raw_bytes: int = 0  # line bytes admitted (the bucket's count)
    bucket: float = -1.0  # tokens [bytes]; < 0 until the first raw message fills it
    bucket_ns: int = 0  # receive time of the last refill [ns]

    def raw_counts(self) -> dict:
        return {"raw_dropped": self.raw_dropped, "raw_dropped_bytes": self.raw_dropped_bytes,
                "raw_truncated": self.raw_truncated}


class Recorder:
    """Records episodes under ROOT/episodes. One per process and root (a lock file says so).

    Args:
        root: The data folder.
        cfg: Flush, batch and queue settings.

    Raises:
        RecordingError: Another process records into the same root.
    """

    def __init__(self, root: str | os.PathLike, cfg: RecorderCfg | None = None):
        self.root = Path(root)
        self.cfg = cfg or RecorderCfg()
        (self.root / EPISODES_DIR).mkdir(parents=True, exist_ok=True)
        self._lock_file = open(self.root / ".recorder.lock", "a")  # noqa: SIM115
        try:
            fcntl.flock(self._lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock_file.close()
            raise RecordingError(f"another process is recording into {self.root}") from None
        self._queue: _Queue = _Queue(maxsize=self.cfg.queue_size)
        self._lock = threading.Lock()
        self._raw_lock = threading.Lock()  # the token bucket: taps may run on several threads
        self._active: _Active | None = None
        self.loop_errors = 0
        self._closed = False
        warm_up(self.cfg.compression)
        self._writer = WriterThread(self._queue, self.cfg.flush_interval_s)
        self._writer.thread.start()

    # ------------------------------------------------------------------ loop thread
    def on_tick(self, record) -> None:
        """Hand over one TickRecord (cheap, never blocks, never raises). Its arrays must not be
        mutated afterwards; the loop builds fresh ones every tick."""
        active = self._active
        if active is None:
            return
        try:
            self._queue.put_nowait((TICK, record))
            active.enqueued += 1
        except queue.Full:
            active.dropped += 1
        except Exception:  # noqa: BLE001 - nothing may reach the loop
            self.loop_errors += 1

    def on_raw(self, source: str, receive_ns: int, payload: bytes, *,
               rejected: bool = False) -> None:
        """One received message, accepted or rejected (any thread; never blocks or raises).

        Capped as the module says: a rejected payload (or any over `raw_payload_max_bytes`)
        keeps only its head; what the token bucket or the queue's byte bound cannot take is
        dropped and counted.

        Args:
            source: Its source id ("?" when it could not be read).
            receive_ns: Its receive time [ns] (the clock the bucket refills on).
            payload: The bytes as received.
            rejected: The store rejected it.
        """
        active = self._active
        if active is None:
            return
        try:
            cfg = self.cfg
            size = len(payload)
            keep = cfg.raw_rejected_keep_bytes if rejected else cfg.raw_payload_max_bytes
            if size > keep:
                # Slice first: the stored head no longer references a huge payload.
                payload = TruncatedPayload(bytes(payload[:cfg.raw_rejected_keep_bytes]), size)
            elif type(payload) is not bytes:
                payload = bytes(payload)
            cost = _line_cost(len(payload))
            with self._raw_lock:
                if active.bucket < 0:
                    active.bucket, active.bucket_ns = float(cfg.raw_input_burst_bytes), receive_ns
                elif receive_ns > active.bucket_ns:  # only forward time refills
                    active.bucket = min(float(cfg.raw_input_burst_bytes), active.bucket
                                        + (receive_ns - active.bucket_ns) * 1e-9
                                        * cfg.raw_input_bytes_per_s)
                    active.bucket_ns = receive_ns
                floor = 0.5 * cfg.raw_input_burst_bytes if rejected else 0.0
                if (active.bucket - cost < floor
                        or self._queue.raw_bytes + len(payload) > cfg.raw_queue_bytes):
                    active.raw_dropped += 1
                    active.raw_dropped_bytes += size
                    return
                try:
                    self._queue.put_nowait((RAW, (source, receive_ns, payload)))
                except queue.Full:
                    active.raw_dropped += 1
                    active.raw_dropped_bytes += size
                    return
                active.bucket -= cost
                active.raw_bytes += cost
                if isinstance(payload, TruncatedPayload):
                    active.raw_truncated += 1
        except Exception:  # noqa: BLE001
            self.loop_errors += 1

    def tap(self, payload: bytes, receive_ns: int, frame) -> None:
        """`FrameStore.add_tap` signature: forwards to `on_raw` (frame None: rejected)."""
        self.on_raw(getattr(frame, "source", "?") if frame is not None else "?", receive_ns,
                    payload, rejected=frame is None)

    def on_event(self, kind: str, data: dict, time_s: float | None = None) -> None:
        """Something that happened mid-episode (e.g. a recalibration), into events.jsonl."""
        if self._active is None:
            return
        event = {"kind": kind, "time_s": time_s, "unix_s": time.time(), "data": data}
        try:
            self._queue.put_nowait((EVENT, event))
        except Exception:  # noqa: BLE001
            self.loop_errors += 1

    @property
    def error(self) -> str | None:
        """The writer's last error (disk full, ...), or None."""
        return self._writer.error

    @property
    def write_errors(self) -> int:
        """Items the writer failed to write (each also sets `error`)."""
        return self._writer.write_errors

    @property
    def is_recording(self) -> bool:
        return self._active is not None

    @property
    def backlog(self) -> int:
        """Items waiting for the writer."""
        return self._queue.qsize()

    # ------------------------------------------------------------------ commands
    def start(self, task: str, calibration: dict | None, meta: dict) -> str:
        """Open a new episode; returns its id.

        Args:
            task: The task text (what the demonstration shows), at most MAX_TASK_CHARS.
            calibration: The calibration in force (`MappingCalibration.to_dict()`), or None.
            meta: Loop configuration: must hold "joint_names" (model order) and "policy_hz";
                policy, base mode, timestep, η, ω_n, source... are stored as given.
        """
        with self._lock:
            if self._closed:
                raise RecordingError("the recorder is closed")
            if self._active is not None:
                raise RecorderBusyError(f"episode {self._active.id} is recording: stop or "
                                        "discard it first")
            if not isinstance(task, str) or len(task) > MAX_TASK_CHARS:
                raise RecordingError(f"the task must be text of at most {MAX_TASK_CHARS} "
                                     "characters")
            names = meta.get("joint_names")
            if not names or not all(isinstance(n, str) for n in names):
                raise RecordingError("meta['joint_names'] must list the joint names")
            policy_hz = float(meta.get("policy_hz") or 0)
            if policy_hz <= 0:
                raise RecordingError("meta['policy_hz'] must be the (positive) policy rate")
            episode_id = self._new_id()
            info = episode_info(episode_id, str(task), calibration, meta)
            try:
                files = EpisodeFiles.create(self.root, episode_id, info,
                                            batch_rows=self.cfg.batch_rows,
                                            compression=self.cfg.compression,
                                            fsync=self.cfg.fsync)
            except OSError as exc:
                raise RecordingError(f"cannot create episode under {self.root}: {exc}") from None
            try:
                self._put_control((START, files))
            except RecordingError:
                files.close()
                raise
            self._active = _Active(episode_id, str(task), policy_hz, time.monotonic())
            return episode_id

    def stop(self, wait: bool = True, timeout_s: float = 60.0) -> dict:
        """Finish the open episode: flush, close, write its manifest.

        Args:
            wait: Wait for the writer to finish (the loop thread should pass False: the summary
                then says "finalising" and the manifest follows within a second or so).
            timeout_s: How long to wait.

        Returns:
            A summary: episode, task, status, ticks, duration_s, dropped_ticks, bytes, and the
            raw input's caps: raw_dropped, raw_dropped_bytes, raw_truncated.
        """
        with self._lock:
            active = self._current()
            future: Future = Future()
            self._note_raw_limits(active)
            self._put_control((STOP, (future, active)))  # raises with the episode still open
            self._active = None
        if not wait:
            return {"episode": active.id, "task": active.task, "status": "finalising",
                    "ticks": active.enqueued, "duration_s": active.enqueued / active.policy_hz,
                    "dropped_ticks": active.dropped, **active.raw_counts()}
        return {**future.result(timeout=timeout_s), **active.raw_counts()}

    def _note_raw_limits(self, active: _Active) -> None:
        """Store in the episode (events.jsonl, kind "raw_input_limited") what the raw input's
        caps dropped or truncated, when they did; the last item before the episode closes."""
        if not (active.raw_dropped or active.raw_truncated):
            return
        cfg = self.cfg
        event = {"kind": "raw_input_limited", "time_s": None, "unix_s": time.time(),
                 "data": {**active.raw_counts(), "raw_bytes": active.raw_bytes,
                          "raw_input_bytes_per_s": cfg.raw_input_bytes_per_s,
                          "raw_input_burst_bytes": cfg.raw_input_burst_bytes,
                          "raw_rejected_keep_bytes": cfg.raw_rejected_keep_bytes}}
        try:
            self._queue.put_nowait((EVENT, event))
        except queue.Full:  # the summary and the status still say it
            self.loop_errors += 1

    def discard(self, wait: bool = True, timeout_s: float = 60.0) -> dict:
        """Throw the open episode away (its folder is deleted)."""
        with self._lock:
            active = self._current()
            future: Future = Future()
            self._put_control((DISCARD, (future, active)))
            self._active = None
        if wait:
            future.result(timeout=timeout_s)
        return {"episode": active.id, "status": "discarded"}

    def _current(self) -> _Active:
        active = self._active
        if active is None:
            raise RecorderBusyError("no episode is recording")
        return active

    def _put_control(self, item) -> None:
        # Control comes from the loop thread: wait briefly at most, never for seconds. A queue
        # that stays full means the writer is stuck; the caller's episode stays as it was.
        try:
            self._queue.put(item, timeout=0.1)
        except queue.Full:
            reason = self._writer.error or "its queue is full"
            raise RecordingError(f"the recorder's writer is stuck (disk?): {reason}; "
                                 "try again") from None

    def _new_id(self) -> str:
        now = time.time()
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(now)) + f"{now % 1:.3f}"[1:]
        while True:
            episode_id = f"{stamp}-{secrets.token_hex(3)}"
            if not (self.root / EPISODES_DIR / episode_id).exists():
                return episode_id

    # ------------------------------------------------------------------ startup and listing
    def recover(self) -> list[str]:
        """Close every episode a crash left open (marked "interrupted"); their ids."""
        remove_leftovers(self.root)
        recovered = []
        active = self._active.id if self._active else None
        for folder in episode_dirs(self.root):
            if folder.name in (active, self._writer.current_id):
                continue
            if not (folder / MANIFEST_FILE).is_file():
                recover_episode(folder)
                recovered.append(folder.name)
        return recovered

    def list_episodes(self) -> list[dict]:
        """Every episode, oldest first: id, task, status, ticks, duration_s, start, bytes."""
        out = []
        active = self._active
        for folder in episode_dirs(self.root):
            manifest = read_json(folder / MANIFEST_FILE)
            if manifest is not None:
                out.append({k: manifest.get(k) for k in (
                    "id", "task", "status", "ticks", "duration_s", "started_unix_s",
                    "ended_unix_s", "dropped_ticks")}
                    | {"bytes": sum(f["bytes"] for f in manifest["files"].values())})
                continue
            info = read_json(folder / EPISODE_FILE) or {}
            recording = active is not None and active.id == folder.name
            out.append({"id": folder.name, "task": info.get("task"),
                        "status": "recording" if recording else (
                            "finalising" if folder.name == self._writer.current_id else "open"),
                        "ticks": active.enqueued if recording else None,
                        "duration_s": None, "started_unix_s": info.get("started_unix_s"),
                        "ended_unix_s": None, "dropped_ticks": None, "bytes": None})
        return out

    def status(self) -> dict:
        """For the console: recording?, episode, task, ticks written, seconds, dropped, bytes;
        raw_dropped, raw_dropped_bytes, raw_truncated: what the raw input's caps did."""
        active = self._active
        status = {"recording": active is not None, "episode": None, "task": None,
                  "ticks": 0, "seconds": 0.0, "dropped": 0, "bytes": 0,
                  "backlog": self.backlog, "error": self._writer.error,
                  "raw_dropped": 0, "raw_dropped_bytes": 0, "raw_truncated": 0}
        if active is not None:
            status.update(episode=active.id, task=active.task, ticks=self._writer.ticks_written,
                          seconds=active.enqueued / active.policy_hz, dropped=active.dropped,
                          bytes=self._writer.bytes, **active.raw_counts())
        return status

    def close(self) -> None:
        """Finish an open episode, stop the writer and release the root."""
        if self._closed:
            return
        if self._active is not None:
            try:
                self.stop(wait=True)
            except Exception:  # noqa: BLE001 - closing must go on; recovery marks the episode
                pass
        with self._lock:
            self._closed = True
            self._queue.put((CLOSE, None))
        self._writer.thread.join(timeout=60.0)
        fcntl.flock(self._lock_file, fcntl.LOCK_UN)
        self._lock_file.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
