"""Episode folders on disk: layout, atomic JSON, manifests, listing and crash recovery.

    ROOT/episodes/<episode id>/
        episode.json       written once at start (atomically): task, calibration, meta, schema
        ticks.arrows       Arrow IPC stream, one record batch per flush (at least every 0.5 s)
        raw_input.jsonl    every received message, in the replay format
        events.jsonl       things that happened mid-episode (recalibration), one JSON line each
        manifest.json      written last, atomically: status, counts, size and sha256 per file

An episode folder with a manifest is closed: nothing opens its files for writing again. One
without a manifest is either the episode being recorded or what a crash left; `recover_episode`
cuts every file back to its last complete record and writes a manifest that says "interrupted".
See docs/recordings.md.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.ipc as ipc

__all__ = ["EPISODE_FILE", "MANIFEST_FILE", "RAW_FILE", "TICKS_FILE", "atomic_write_json",
           "episode_dirs", "file_digests", "read_json", "recover_episode"]

EPISODE_FORMAT = "extremcontrol-episode"
EPISODE_VERSION = 1
EPISODE_FILE = "episode.json"
TICKS_FILE = "ticks.arrows"
RAW_FILE = "raw_input.jsonl"
EVENTS_FILE = "events.jsonl"
MANIFEST_FILE = "manifest.json"
DATA_FILES = (TICKS_FILE, RAW_FILE, EVENTS_FILE)
EPISODES_DIR = "episodes"
INCOMING_PREFIX = ".incoming-"
TRASH_PREFIX = ".trash-"
# Arrow's end-of-stream marker: a continuation token and a zero metadata length.
_ARROW_EOS = b"\xff\xff\xff\xff\x00\x00\x00\x00"


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_json(path: Path, data: dict) -> None:
    """Write `path` via `path.tmp`, fsync and rename: readers see the old file or the new one."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1, sort_keys=True, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)


def read_json(path: Path) -> dict | None:
    """The JSON object in `path`, or None if it is missing or unreadable."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def file_digests(folder: Path, names=DATA_FILES) -> dict[str, dict]:
    """{name: {"bytes", "sha256"}} of the files of `names` that exist in `folder`."""
    out = {}
    for name in names:
        path = folder / name
        if not path.is_file():
            continue
        digest = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        out[name] = {"bytes": path.stat().st_size, "sha256": digest.hexdigest()}
    return out


def episode_dirs(root: Path) -> list[Path]:
    """Episode folders under ROOT/episodes (not the hidden incoming/trash ones), oldest first
    (by the start time in their episode.json, then by name)."""
    base = root / EPISODES_DIR
    if not base.is_dir():
        return []
    folders = [p for p in base.iterdir() if p.is_dir() and not p.name.startswith(".")]

    def started(p: Path) -> tuple[float, str]:
        info = read_json(p / EPISODE_FILE) or {}
        value = info.get("started_unix_s")
        return (value if isinstance(value, int | float) else float("inf"), p.name)

    return sorted(folders, key=started)


def remove_leftovers(root: Path) -> list[str]:
    """Delete half-created (.incoming-*) and half-discarded (.trash-*) folders; their names."""
    base = root / EPISODES_DIR
    removed = []
    if base.is_dir():
        for p in base.iterdir():
            if p.is_dir() and p.name.startswith((INCOMING_PREFIX, TRASH_PREFIX)):
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p.name)
    return removed


# ---------------------------------------------------------------------------- recovery
def _arrow_prefix(path: Path) -> tuple[int, int, bool]:
    """(end offset of the last complete message, record batches, saw end-of-stream)."""
    end, batches = 0, 0
    with pa.memory_map(str(path)) as source:
        size = source.size()
        while source.tell() < size:
            try:
                message = ipc.read_message(source)
            except (EOFError, OSError, pa.ArrowInvalid):
                break
            if message is None:
                return end, batches, True
            end = source.tell()
            if message.type == "record batch":
                batches += 1
        if size - end >= len(_ARROW_EOS):
            source.seek(end)
            if source.read(len(_ARROW_EOS)) == _ARROW_EOS:
                return end, batches, True
    return end, batches, False


def _cut_arrow(path: Path) -> dict:
    size = path.stat().st_size
    end, batches, closed = _arrow_prefix(path)
    if end == 0:  # not even the schema made it: keep nothing but say so
        with open(path, "r+b") as f:
            f.truncate(0)
        return {"bytes_cut": size, "batches": 0}
    with open(path, "r+b") as f:
        f.truncate(end)
        f.seek(end)
        f.write(_ARROW_EOS)  # a clean end, so ordinary Arrow readers read it
        f.flush()
        os.fsync(f.fileno())
    return {"bytes_cut": size - end if not closed else size - end - len(_ARROW_EOS),
            "batches": batches}


def _cut_lines(path: Path) -> dict:
    """Cut a JSON-lines file after its last newline."""
    data = path.read_bytes()
    keep = data.rfind(b"\n") + 1
    if keep != len(data):
        with open(path, "r+b") as f:
            f.truncate(keep)
            os.fsync(f.fileno())
    return {"bytes_cut": len(data) - keep}


def recover_episode(folder: Path) -> dict:
    """Close an episode a crash left open: cut each file to its last complete record, write
    a manifest with status "interrupted". Never raises; problems go into the manifest.

    Returns:
        The manifest written.
    """
    from recordings.reader import count_ticks_and_times  # reader imports this module

    info = read_json(folder / EPISODE_FILE) or {}
    report: dict = {"recovered_unix_s": time.time(), "files": {}, "errors": []}
    for name, cut in ((TICKS_FILE, _cut_arrow), (RAW_FILE, _cut_lines),
                      (EVENTS_FILE, _cut_lines)):
        path = folder / name
        if not path.is_file():
            continue
        try:
            report["files"][name] = cut(path)
        except Exception as exc:  # noqa: BLE001 - recovery must go on and say what failed
            report["errors"].append(f"{name}: {type(exc).__name__}: {exc}")
    ticks, first, last = 0, None, None
    try:
        ticks, first, last = count_ticks_and_times(folder / TICKS_FILE)
    except Exception as exc:  # noqa: BLE001
        report["errors"].append(f"reading {TICKS_FILE}: {type(exc).__name__}: {exc}")
    raw = 0
    if (folder / RAW_FILE).is_file():
        with open(folder / RAW_FILE, "rb") as f:
            raw = max(sum(1 for _ in f) - 1, 0)
    if not info:
        report["errors"].append(f"{EPISODE_FILE} is missing or unreadable")
    manifest = make_manifest(folder, info, status="interrupted", ticks=ticks, first_time_s=first,
                             last_time_s=last, ended_unix_s=None, dropped_ticks=None,
                             raw_messages=raw, raw_by_source=None, recovery=report)
    atomic_write_json(folder / MANIFEST_FILE, manifest)
    for name in (EPISODE_FILE, *DATA_FILES, MANIFEST_FILE):  # closed now, like a finished one
        if (folder / name).is_file():
            (folder / name).chmod(0o444)
    return manifest


def make_manifest(folder: Path, info: dict, *, status: str, ticks: int,
                  first_time_s: float | None, last_time_s: float | None,
                  ended_unix_s: float | None, dropped_ticks: int | None, raw_messages: int,
                  raw_by_source: dict | None, recovery: dict | None = None) -> dict:
    duration = None
    policy_hz = (info.get("meta") or {}).get("policy_hz")
    if ticks and policy_hz:
        duration = ticks / float(policy_hz)
    return {
        "format": EPISODE_FORMAT, "version": EPISODE_VERSION, "id": folder.name,
        "status": status, "task": info.get("task"), "ticks": int(ticks),
        "duration_s": duration, "first_time_s": first_time_s, "last_time_s": last_time_s,
        "started_unix_s": info.get("started_unix_s"), "ended_unix_s": ended_unix_s,
        "dropped_ticks": dropped_ticks, "raw_messages": int(raw_messages),
        "raw_by_source": raw_by_source, "files": file_digests(folder), "recovery": recovery,
    }
