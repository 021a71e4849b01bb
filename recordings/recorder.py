"""The episode recorder: the loop hands it every tick, a writer thread puts them on disk.

The loop thread only ever enqueues (`on_tick` costs a queue put, a few µs, and never blocks or
raises); one writer thread turns ticks into Arrow record batches and appends them, together with
the raw input stream and events, flushing at least every `flush_interval_s`. Start, stop and
discard go through the same queue, so every tick lands in the episode that was open when the
loop produced it. Memory stays bounded: the queue holds at most `queue_size` items (a few seconds)
and the writer at most one batch; when the disk falls that far behind, ticks are dropped and
counted rather than blocking the loop.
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

__all__ = ["Recorder", "RecorderCfg"]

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
    """

    flush_interval_s: float = 0.5
    batch_rows: int = 256
    queue_size: int = 2048
    compression: str | None = "zstd"
    fsync: bool = True


@dataclass
class _Active:
    """The loop-side view of the open episode."""

    id: str
    task: str
    policy_hz: float
    started: float
    enqueued: int = 0
    dropped: int = 0
    raw_dropped: int = 0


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
        self._queue: queue.Queue = queue.Queue(maxsize=self.cfg.queue_size)
        self._lock = threading.Lock()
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

    def on_raw(self, source: str, receive_ns: int, payload: bytes) -> None:
        """One received message, accepted or rejected (any thread; never blocks or raises)."""
        active = self._active
        if active is None:
            return
        try:
            self._queue.put_nowait((RAW, (source, receive_ns, payload)))
        except queue.Full:
            active.raw_dropped += 1
        except Exception:  # noqa: BLE001
            self.loop_errors += 1

    def tap(self, payload: bytes, receive_ns: int, frame) -> None:
        """`FrameStore.add_tap` signature: forwards to `on_raw`."""
        self.on_raw(getattr(frame, "source", "?") if frame is not None else "?", receive_ns,
                    payload)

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
            task: The task text (what the demonstration shows).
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
            A summary: episode, task, status, ticks, duration_s, dropped_ticks, bytes.
        """
        with self._lock:
            active = self._current()
            future: Future = Future()
            self._put_control((STOP, (future, active)))  # raises with the episode still open
            self._active = None
        if not wait:
            return {"episode": active.id, "task": active.task, "status": "finalising",
                    "ticks": active.enqueued, "duration_s": active.enqueued / active.policy_hz,
                    "dropped_ticks": active.dropped}
        return future.result(timeout=timeout_s)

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
        """For the console: recording?, episode, task, ticks written, seconds, dropped, bytes."""
        active = self._active
        status = {"recording": active is not None, "episode": None, "task": None,
                  "ticks": 0, "seconds": 0.0, "dropped": 0, "bytes": 0,
                  "backlog": self.backlog, "error": self._writer.error}
        if active is not None:
            status.update(episode=active.id, task=active.task, ticks=self._writer.ticks_written,
                          seconds=active.enqueued / active.policy_hz, dropped=active.dropped,
                          bytes=self._writer.bytes)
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
