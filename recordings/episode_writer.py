"""The files of one open episode, written by the recorder's writer thread.

`EpisodeFiles.create` runs in the caller of `Recorder.start` (it makes the folder and writes
episode.json, so a bad root fails the start command); everything after runs on the writer thread.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections import Counter
from pathlib import Path

import pyarrow.ipc as ipc

from recordings.raw_input import RawInputWriter
from recordings.schema import COLUMNS, TickBatchBuilder, column_shape
from recordings.storage import (
    EPISODE_FILE,
    EPISODE_FORMAT,
    EPISODE_VERSION,
    EPISODES_DIR,
    EVENTS_FILE,
    INCOMING_PREFIX,
    MANIFEST_FILE,
    RAW_FILE,
    TICKS_FILE,
    TRASH_PREFIX,
    atomic_write_json,
    fsync_dir,
    make_manifest,
)

__all__ = ["EpisodeFiles", "episode_info", "jsonable"]


class EpisodeFiles:
    """Open files of one episode and the rows not yet flushed.

    Args:
        folder: The episode folder (already holding episode.json).
        info: The episode.json content.
        batch_rows: Rows per record batch at most.
        compression: Arrow IPC buffer compression ("zstd", "lz4" or None).
        fsync: fsync the files at every flush (survives power loss, not only a killed process).
    """

    def __init__(self, folder: Path, info: dict, *, batch_rows: int, compression: str | None,
                 fsync: bool):
        self.folder = folder
        self.info = info
        self.fsync = fsync
        self.builder = TickBatchBuilder(len(info["joint_names"]), capacity=batch_rows)
        self._ticks_file = open(folder / TICKS_FILE, "xb")  # noqa: SIM115 - closed in close()
        options = ipc.IpcWriteOptions(compression=compression)
        self._ticks = ipc.new_stream(self._ticks_file, self.builder.schema, options=options)
        self.raw = RawInputWriter(folder / RAW_FILE, meta={
            "episode": folder.name, "calibration": info.get("calibration"),
            "source": (info.get("meta") or {}).get("source")})
        self._events = open(folder / EVENTS_FILE, "xb")  # noqa: SIM115
        self.ticks_written = 0
        self.first_time_s: float | None = None
        self.last_time_s: float | None = None
        self.raw_by_source: Counter[str] = Counter()
        self.pending = False
        self.closed = False
        self._flush_all()

    @classmethod
    def create(cls, root: Path, episode_id: str, info: dict, **kwargs) -> EpisodeFiles:
        """Make ROOT/episodes/<id> with its episode.json, atomically (built under a hidden
        name, then renamed), and open its files."""
        base = root / EPISODES_DIR
        incoming = base / f"{INCOMING_PREFIX}{episode_id}"
        incoming.mkdir(parents=True)
        atomic_write_json(incoming / EPISODE_FILE, info)
        folder = base / episode_id
        os.rename(incoming, folder)
        fsync_dir(base)
        return cls(folder, info, **kwargs)

    # ------------------------------------------------------------------ writer thread
    def add_tick(self, record) -> None:
        self.builder.add(record)
        if self.first_time_s is None:
            self.first_time_s = float(record.time_s)
        self.last_time_s = float(record.time_s)
        self.pending = True
        if self.builder.full:
            self._write_batch()

    def add_raw(self, source: str, receive_ns: int, payload: bytes) -> None:
        self.raw.write(receive_ns, payload)
        self.raw_by_source[source] += 1
        self.pending = True

    def add_event(self, event: dict) -> None:
        self._events.write(json.dumps(event, separators=(",", ":"), default=jsonable).encode()
                           + b"\n")
        self.pending = True

    def _write_batch(self) -> None:
        rows = self.builder.rows
        batch = self.builder.batch()
        if batch is not None:
            self._ticks.write_batch(batch)
            self.ticks_written += rows

    def _flush_all(self) -> None:
        self._ticks_file.flush()
        self.raw.flush()
        self._events.flush()
        if self.fsync:
            for f in (self._ticks_file, self._events):
                os.fsync(f.fileno())
            self.raw.flush(fsync=True)

    def flush(self) -> None:
        """Write the pending rows as a batch and push every file to the OS (and disk)."""
        if not self.pending:
            return
        self._write_batch()
        self._flush_all()
        self.pending = False

    @property
    def bytes_written(self) -> int:
        return self._ticks_file.tell() + self.raw._file.tell() + self._events.tell()

    def close(self) -> None:
        if self.closed:
            return
        self._write_batch()
        self._ticks.close()  # writes Arrow's end-of-stream marker
        for f in (self._ticks_file, self._events):
            f.flush()
            os.fsync(f.fileno())
            f.close()
        self.raw.close()
        self.closed = True

    def finish(self, *, dropped_ticks: int, ended_unix_s: float) -> dict:
        """Close the files and write the manifest (last, atomically); make the files read-only."""
        self.close()
        manifest = make_manifest(
            self.folder, self.info, status="finished", ticks=self.ticks_written,
            first_time_s=self.first_time_s, last_time_s=self.last_time_s,
            ended_unix_s=ended_unix_s, dropped_ticks=dropped_ticks,
            raw_messages=self.raw.messages, raw_by_source=dict(self.raw_by_source))
        for name in (EPISODE_FILE, TICKS_FILE, RAW_FILE, EVENTS_FILE):
            path = self.folder / name
            if path.exists():
                path.chmod(0o444)
        atomic_write_json(self.folder / MANIFEST_FILE, manifest)
        (self.folder / MANIFEST_FILE).chmod(0o444)
        return manifest

    def discard(self) -> None:
        """Close and delete the episode (renamed away first, so a crash cannot revive it)."""
        try:
            self.close()
        finally:
            trash = self.folder.parent / f"{TRASH_PREFIX}{self.folder.name}"
            os.rename(self.folder, trash)
            fsync_dir(self.folder.parent)
            shutil.rmtree(trash, ignore_errors=True)


def episode_info(episode_id: str, task: str, calibration: dict | None, meta: dict) -> dict:
    """The content of episode.json."""
    joint_names = [str(n) for n in meta["joint_names"]]
    columns = {c.name: {"kind": c.kind, "shape": list(column_shape(c, len(joint_names))),
                        "nullable": c.nullable, "unit": c.unit} for c in COLUMNS}
    return {
        "format": EPISODE_FORMAT, "version": EPISODE_VERSION, "id": episode_id, "task": task,
        "started_unix_s": time.time(), "calibration": jsonable(calibration),
        "joint_names": joint_names, "meta": jsonable(meta), "columns": columns,
        "files": {"ticks": TICKS_FILE, "raw_input": RAW_FILE, "events": EVENTS_FILE},
    }


def jsonable(value):
    """numpy → plain lists and floats; non-finite floats → None (JSON has no NaN)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
