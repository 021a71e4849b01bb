"""The replay format: wire messages as they arrived, one JSON line each, with receive times.

    {"format":"extremcontrol-replay","version":1,"created_unix_s":...,"meta":{...}}
    {"receive_ns":123456789,"message":{...the v1 message exactly as received...}}
    {"receive_ns":123465123,"raw_b64":"..."}    (a payload that was not a one-line JSON object)

Each line is written and flushed on its own, so a crash loses at most the line being written; the
reader ignores a truncated last line. A message that was a JSON object is embedded verbatim
(the same bytes come back), anything else (rejected input worth replaying) as base64.
"""

from __future__ import annotations

import base64
import json
import os
import re
import stat
import threading
import time
from collections.abc import Iterator

__all__ = ["REPLAY_FORMAT", "REPLAY_VERSION", "ReplayWriter", "read_replay",
           "read_replay_header"]

REPLAY_FORMAT = "extremcontrol-replay"
REPLAY_VERSION = 1
_LINE = re.compile(rb'\{"receive_ns":(-?\d+),"message":(.*)\}')


def _is_json_object_line(payload: bytes) -> bool:
    if b"\n" in payload or b"\r" in payload:
        return False
    try:
        return type(json.loads(payload.decode("utf-8"))) is dict
    except (UnicodeDecodeError, ValueError, RecursionError):
        return False


class ReplayWriter:
    """Appends messages to a replay file, one flushed line each. A context manager.

    Args:
        path: The file; it must not exist unless `overwrite`.
        meta: JSON-able data for the header (e.g. the calibration, the source's body map).
        overwrite: Replace an existing file.
        fsync: Also fsync each line (survives power loss; slower).
    """

    def __init__(self, path, meta: dict | None = None, *, overwrite: bool = False,
                 fsync: bool = False) -> None:
        self.path = os.fspath(path)
        self.lines = 0
        self._fsync = fsync
        self._lock = threading.Lock()  # zenoh may call taps from more than one thread
        try:
            self._file = open(self.path, "wb" if overwrite else "xb")  # noqa: SIM115
        except FileExistsError:
            raise ValueError(f"replay file {self.path} exists; choose another name") from None
        header = {"format": REPLAY_FORMAT, "version": REPLAY_VERSION,
                  "created_unix_s": time.time(), "meta": meta or {}}
        self._put(json.dumps(header, separators=(",", ":")).encode("utf-8"))

    def _put(self, line: bytes) -> None:
        self._file.write(line + b"\n")
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def write(self, receive_ns: int, payload: bytes) -> None:
        """Append one message with its receive time in [ns]; thread-safe."""
        payload = bytes(payload)
        if _is_json_object_line(payload):
            line = b'{"receive_ns":%d,"message":%s}' % (int(receive_ns), payload)
        else:
            line = json.dumps({"receive_ns": int(receive_ns),
                               "raw_b64": base64.b64encode(payload).decode("ascii")},
                              separators=(",", ":")).encode("utf-8")
        with self._lock:
            if self._file.closed:
                return  # a tap firing after the recording stopped
            self._put(line)
            self.lines += 1

    def tap(self, payload: bytes, receive_ns: int, frame=None) -> None:
        """`FrameStore.add_tap(writer.tap)` records every raw message, rejected ones too."""
        self.write(receive_ns, payload)

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.close()

    def __enter__(self) -> ReplayWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _open_regular(path):
    """`path` opened for reading in binary; ValueError "... is not a regular file" for a FIFO, a
    directory or a device. Checked before opening, and again on the open file, which is opened
    with O_NONBLOCK so that a FIFO (or one swapped in meanwhile) never blocks the open."""
    if not stat.S_ISREG(os.stat(path).st_mode):
        raise ValueError(f"{path} is not a regular file")
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ValueError(f"{path} is not a regular file")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_replay_header(path) -> dict:
    """The header object of a replay file; ValueError when it is not one (or not a regular
    file)."""
    with _open_regular(path) as f:
        first = f.readline(1 << 20)  # a header is one short line; do not read a whole file
    try:
        header = json.loads(first)
    except ValueError:
        header = None
    if not isinstance(header, dict) or header.get("format") != REPLAY_FORMAT:
        raise ValueError(f"{path} is not an {REPLAY_FORMAT} file")
    if header.get("version") != REPLAY_VERSION:
        raise ValueError(f"{path}: replay version {header.get('version')} is not known; this "
                         f"build reads {REPLAY_VERSION}")
    return header


def _parse_line(line: bytes) -> tuple[int, bytes] | None:
    m = _LINE.fullmatch(line)
    if m is not None and _is_json_object_line(m.group(2)):
        return int(m.group(1)), m.group(2)
    try:  # written by another tool: any JSON layout of the same fields
        entry = json.loads(line)
        receive_ns = entry["receive_ns"]
        if type(receive_ns) is not int:
            return None
        if "message" in entry:
            return receive_ns, json.dumps(entry["message"], separators=(",", ":")).encode()
        return receive_ns, base64.b64decode(entry["raw_b64"], validate=True)
    except (ValueError, KeyError, TypeError):
        return None


def read_replay(path) -> Iterator[tuple[int, bytes]]:
    """The (receive_ns, payload bytes) of every message in a replay file, in file order.

    A truncated or unreadable last line (a crash while writing) is ignored; an unreadable line
    before the last raises ValueError naming it.
    """
    read_replay_header(path)
    with _open_regular(path) as f:
        f.readline()
        pending: tuple[int, bytes] | None = None
        for number, raw in enumerate(f, start=2):
            if pending is not None:
                raise ValueError(f"{path}: line {pending[0]} is corrupt")
            entry = _parse_line(raw.rstrip(b"\r\n")) if raw.endswith(b"\n") else None
            if entry is None:
                pending = (number, raw)  # fatal only if another line follows
                continue
            yield entry
