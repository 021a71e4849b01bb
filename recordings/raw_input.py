"""The raw input stream of an episode: every message as received, with its receive time.

The file uses the layout of the server's replay format (one JSON header line, then one line per
message), so a recorded episode's raw input can be replayed like any replay file:

    {"format":"extremcontrol-replay","version":1,"created_unix_s":...,"meta":{...}}
    {"receive_ns":123456789,"message":{...the message exactly as received...}}
    {"receive_ns":123465123,"raw_b64":"..."}    (a payload that is not a one-line JSON object)

`RawInputWriter` is the small interface the recorder writes through (`write(receive_ns,
payload)`, `flush()`, `close()`); once `server.replay.ReplayWriter` is on main it can stand in
for it. The recorder flushes it at least twice a second; a crash can leave a truncated last
line, which the reader ignores and recovery cuts off.
"""

from __future__ import annotations

import base64
import json
import os
import time
from collections.abc import Iterator

__all__ = ["RAW_FORMAT", "RawInputWriter", "read_raw_header", "read_raw_input"]

RAW_FORMAT = "extremcontrol-replay"
RAW_VERSION = 1


def _embeddable(payload: bytes) -> bool:
    """True if the payload is one line of JSON holding an object (embedded verbatim)."""
    if b"\n" in payload or b"\r" in payload:
        return False
    try:
        return isinstance(json.loads(payload), dict)
    except (UnicodeDecodeError, ValueError, RecursionError):
        return False


class RawInputWriter:
    """Appends received messages to a raw-input file (buffered; `flush()` pushes to the OS).

    Args:
        path: The file; it must not exist yet.
        meta: JSON-able header data (episode id, calibration, ...).
    """

    def __init__(self, path: str | os.PathLike, meta: dict | None = None) -> None:
        self.path = os.fspath(path)
        self.messages = 0
        self._file = open(self.path, "xb")  # noqa: SIM115 - closed in close()
        header = {"format": RAW_FORMAT, "version": RAW_VERSION, "created_unix_s": time.time(),
                  "meta": meta or {}}
        self._file.write(json.dumps(header, separators=(",", ":")).encode() + b"\n")

    def write(self, receive_ns: int, payload: bytes) -> None:
        """Append one message with its receive time [ns]."""
        payload = bytes(payload)
        if _embeddable(payload):
            line = b'{"receive_ns":%d,"message":%s}\n' % (int(receive_ns), payload)
        else:
            line = json.dumps({"receive_ns": int(receive_ns),
                               "raw_b64": base64.b64encode(payload).decode("ascii")},
                              separators=(",", ":")).encode() + b"\n"
        self._file.write(line)
        self.messages += 1

    def flush(self, fsync: bool = False) -> None:
        self._file.flush()
        if fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()


def read_raw_header(path: str | os.PathLike) -> dict:
    """The header of a raw-input file; ValueError if it is not one."""
    with open(path, "rb") as f:
        first = f.readline()
    try:
        header = json.loads(first)
    except ValueError:
        header = None
    if not isinstance(header, dict) or header.get("format") != RAW_FORMAT:
        raise ValueError(f"{path} is not an {RAW_FORMAT} file")
    if header.get("version") != RAW_VERSION:
        raise ValueError(f"{path}: raw-input version {header.get('version')!r} is not known "
                         f"(this build reads {RAW_VERSION})")
    return header


def read_raw_input(path: str | os.PathLike) -> Iterator[tuple[int, bytes]]:
    """(receive_ns, payload) of every message, in file order, streaming.

    The payload of an embedded message is its JSON text as written (the bytes received). A
    truncated last line (a crash mid-write) is skipped; a bad line before the last raises
    ValueError naming it.
    """
    read_raw_header(path)
    with open(path, "rb") as f:
        f.readline()
        bad: int | None = None
        for number, line in enumerate(f, start=2):
            if bad is not None:
                raise ValueError(f"{path}: line {bad} is corrupt")
            entry = _parse(line) if line.endswith(b"\n") else None
            if entry is None:
                bad = number
                continue
            yield entry


_PREFIX = b'{"receive_ns":'
_MESSAGE = b',"message":'


def _parse(line: bytes) -> tuple[int, bytes] | None:
    line = line.rstrip(b"\r\n")
    if line.startswith(_PREFIX) and _MESSAGE in line and line.endswith(b"}"):
        stamp, _, rest = line[len(_PREFIX):].partition(_MESSAGE)
        payload = rest[:-1]
        if stamp.lstrip(b"-").isdigit() and _embeddable(payload):
            return int(stamp), payload
    try:
        entry = json.loads(line)
        if not isinstance(entry.get("receive_ns"), int):
            return None
        if "message" in entry:
            return entry["receive_ns"], json.dumps(entry["message"],
                                                   separators=(",", ":")).encode()
        return entry["receive_ns"], base64.b64decode(entry["raw_b64"], validate=True)
    except (ValueError, KeyError, TypeError, AttributeError):
        return None
