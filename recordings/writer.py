"""The recorder's writer thread: it takes items off the recorder's queue and puts them on disk.

Items are `(kind, payload)` tuples: TICK (a TickRecord), RAW ((source, receive_ns, payload)),
EVENT (a dict), START (the EpisodeFiles of a new episode), STOP and DISCARD ((Future, the
loop-side episode state)), CLOSE. They come in the order the recorder enqueued them, so every
tick lands in the episode that was open when the loop produced it. The open episode is flushed
every `flush_interval_s`, also when no item arrives.
"""

from __future__ import annotations

import queue
import threading
import time

from recordings.errors import RecordingError

__all__ = ["WriterThread", "warm_up"]

TICK, RAW, EVENT, START, STOP, DISCARD, CLOSE = range(7)


class WriterThread:
    """Args:
    items: The recorder's queue.
    flush_interval_s: Longest time written rows wait before a flush [s].

    Attributes (read by the recorder; written only by this thread):
        current_id: The episode the writer has open (still set while it is being closed).
        ticks_written: Ticks of the open episode written so far.
        bytes: Bytes of the open episode at the last flush.
        error, write_errors: The last failure and how many items failed.
    """

    def __init__(self, items: queue.Queue, flush_interval_s: float):
        self.items = items
        self.interval = flush_interval_s
        self.files = None
        self.current_id: str | None = None
        self.ticks_written = 0
        self.bytes = 0
        self.error: str | None = None
        self.write_errors = 0
        self.thread = threading.Thread(target=self.run, name="recorder-writer", daemon=True)

    def run(self) -> None:
        next_flush = time.monotonic() + self.interval
        while True:
            try:
                kind, item = self.items.get(timeout=max(next_flush - time.monotonic(), 0.001))
            except queue.Empty:
                kind, item = None, None
            try:
                if kind == CLOSE:
                    return
                if kind is not None:
                    self.handle(kind, item)
                if time.monotonic() >= next_flush:
                    self.flush()
                    next_flush = time.monotonic() + self.interval
            except Exception as exc:  # noqa: BLE001 - the writer must survive, and say why
                self.write_errors += 1
                self.error = f"{type(exc).__name__}: {exc}"

    def handle(self, kind: int, item) -> None:
        files = self.files
        if kind == TICK:
            if files is not None:
                files.add_tick(item)
                self.ticks_written = files.ticks_written + files.builder.rows
        elif kind == RAW:
            if files is not None:
                files.add_raw(*item)
        elif kind == EVENT:
            if files is not None:
                files.add_event(item)
        elif kind == START:
            self.files, self.current_id = item, item.folder.name
            self.ticks_written = 0
        elif kind in (STOP, DISCARD):
            self._close(kind, *item)

    def _close(self, kind: int, future, active) -> None:
        files, self.files = self.files, None
        try:
            if files is None or files.folder.name != active.id:
                raise RecordingError(f"episode {active.id} was never opened by the writer")
            if kind == STOP:
                manifest = files.finish(dropped_ticks=active.dropped, ended_unix_s=time.time())
                result = {"episode": active.id, "task": active.task, "status": "finished",
                          "ticks": manifest["ticks"], "duration_s": manifest["duration_s"],
                          "dropped_ticks": active.dropped,
                          "bytes": sum(f["bytes"] for f in manifest["files"].values())}
            else:
                files.discard()
                result = {"episode": active.id, "status": "discarded"}
        except Exception as exc:
            future.set_exception(exc)
            raise
        finally:
            self.current_id = None
        future.set_result(result)

    def flush(self) -> None:
        files = self.files
        if files is not None:
            files.flush()
            self.ticks_written = files.ticks_written
            self.bytes = files.bytes_written


def warm_up(compression: str | None) -> None:
    """Build and serialise one dummy batch now, so that pyarrow's lazy first-use set-up (it
    imports pandas, ~0.25 s with the GIL held) does not happen on the writer thread while the
    loop is ticking."""
    import io

    import pyarrow.ipc as ipc

    from recordings.schema import TickBatchBuilder
    from recordings.synthetic_ticks import synthetic_tick

    builder = TickBatchBuilder(3, capacity=1)
    builder.add(synthetic_tick(20, num_joints=3))
    batch = builder.batch()
    with ipc.new_stream(io.BytesIO(), batch.schema,
                        options=ipc.IpcWriteOptions(compression=compression)) as writer:
        writer.write_batch(batch)
