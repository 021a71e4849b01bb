"""The raw input stream of an episode: every message as received, with its receive time.

The file uses the layout of the server's replay format (one JSON header line, then one line per
message), so a recorded episode's raw input can be replayed like any replay file:

    {"format":"extremcontrol-replay","version":1,"created_unix_s":...,"meta":{...}}
    {"receive_ns":123456789,"message":{...the message exactly as received...}}
    {"receive_ns":123465123,"raw_b64":"..."}    (a payload that is not a one-line JSON object)
    {"receive_ns":123470000,"raw_b64":"...","truncated":1048576}   (a rejected payload, cut)

A payload the recorder kept only the head of (`TruncatedPayload`: a rejected message longer than
`RecorderCfg.raw_rejected_keep_bytes`) is stored as `raw_b64` of that head followed by one NUL
byte, with `truncated` giving the length received [bytes]. No JSON text holds a NUL byte, so
every reader (`read_replay` yields head + NUL) and every replay rejects it as `malformed`, as the
live server rejected the whole payload, even where the head alone would parse as a valid frame.

`RawInputWriter` is the small writer the recorder's writer thread uses (`write(receive_ns,
payload)`, `flush()`, `close()`): unlike `server.io.replay_format.ReplayWriter` it takes no lock and
flushes in batches, since only that thread writes. The recorder flushes it at least twice a
second; a crash can leave a truncated last line, which the reader ignores and recovery cuts off.
Reading is `server.io.replay_format.read_replay`.
"""

from __future__ import annotations

import base64
import json
import os
import time

from server.io.replay_format import REPLAY_FORMAT, REPLAY_VERSION, read_replay, read_replay_header

__all__ = ["RAW_FORMAT", "TRUNCATION_MARK", "RawInputWriter", "TruncatedPayload",
           "read_raw_header", "read_raw_input"]

RAW_FORMAT = REPLAY_FORMAT
RAW_VERSION = REPLAY_VERSION
#: Appended to the stored head of a truncated payload: a byte no JSON text may hold, so the
#: stored bytes can never decode as a frame.
TRUNCATION_MARK = b"\x00"


class TruncatedPayload(bytes):
    """The head of a payload too long to keep, and the length that was received.

    A bytes subclass, so it travels through the recorder's queue and `EpisodeFiles.add_raw`
    like any payload; `RawInputWriter.write` recognises it and marks the line.

    Args:
        head: The first bytes kept.
        received_bytes: Length of the payload as received [bytes].
    """

    received_bytes: int

    def __new__(cls, head: bytes, received_bytes: int) -> TruncatedPayload:
        self = super().__new__(cls, head)
        self.received_bytes = int(received_bytes)
        return self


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
        self.truncated = 0  # lines holding a TruncatedPayload
        self._file = open(self.path, "xb")  # noqa: SIM115 - closed in close()
        header = {"format": RAW_FORMAT, "version": RAW_VERSION, "created_unix_s": time.time(),
                  "meta": meta or {}}
        self._file.write(json.dumps(header, separators=(",", ":")).encode() + b"\n")

    def write(self, receive_ns: int, payload: bytes) -> None:
        """Append one message with its receive time [ns] (a `TruncatedPayload` is marked)."""
        if isinstance(payload, TruncatedPayload):
            line = json.dumps({"receive_ns": int(receive_ns), "raw_b64": base64.b64encode(
                bytes(payload) + TRUNCATION_MARK).decode("ascii"),
                "truncated": payload.received_bytes}, separators=(",", ":")).encode() + b"\n"
            self._file.write(line)
            self.messages += 1
            self.truncated += 1
            return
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


# The reading side is the server's replay reader: one format, one parser.
read_raw_header = read_replay_header
read_raw_input = read_replay
