"""The bridge loop: device reader in, wire messages out on zenoh, a status line each second.

The publisher is declared exactly as the reference publisher's (`ZenohPublisherThread`): key
extremcontrol/g1/input/<source>, JSON encoding, express, congestion control *drop*, real-time
priority. Frames are published as they arrive (the device sets the rate); nothing is buffered.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Protocol, TextIO

from server.io.zenoh_config import input_key
from server.operators.bridges.common import BridgeCfg, DeviceSample
from server.operators.bridges.messages import FrameSequencer, wire_message
from server.operators.bridges.stats import BridgeStats

__all__ = ["DeviceReader", "WirePublisher", "run_bridge"]

_POLL_S = 0.1  # longest wait in a device read, so a stop request is seen within it


class DeviceReader(Protocol):
    """What run_bridge needs of a device (NatNetReader, SteamVRUdpReader)."""

    kind: str
    device: str
    bad_packets: int
    unmapped: set[str]

    def open(self) -> None: ...
    def read(self, timeout_s: float) -> list[DeviceSample]: ...
    def describe(self) -> str: ...
    def close(self) -> None: ...


class WirePublisher:
    """A zenoh session and publisher for one source's wire messages.

    Raises:
        ValueError: the session cannot open (a bad endpoint or zenoh config file).
    """

    def __init__(self, cfg: BridgeCfg) -> None:
        import zenoh

        self.key = input_key(cfg.source)
        self._session = cfg.zenoh_cfg().open()
        try:
            self._publisher = self._session.declare_publisher(
                self.key, encoding=zenoh.Encoding.APPLICATION_JSON, express=True,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME)
        except Exception:
            self._session.close()
            raise

    def wait_for_subscriber(self, timeout_s: float, stop: threading.Event) -> bool:
        """True once a subscriber (the server) matches the key, False after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while not self._publisher.matching_status.matching:
            if time.monotonic() >= deadline or stop.wait(0.01):
                return False
        return True

    def put(self, payload: bytes) -> None:
        self._publisher.put(payload)

    def close(self) -> None:
        self._publisher.undeclare()
        self._session.close()


def run_bridge(cfg: BridgeCfg, reader: DeviceReader, stop: threading.Event, *,
               out: TextIO | None = None) -> dict:
    """Publish the device's frames until `stop` is set; returns the summary.

    Args:
        cfg: Where to publish, and how to report.
        reader: The device (not opened yet; opened first, before zenoh, and closed here).
        stop: Set it (from a signal handler or another thread) to stop within ~0.1 s.
        out: Where status lines go (stderr by default).

    Raises:
        BridgeError: the device cannot be reached; ValueError: zenoh cannot open.
    """
    out = sys.stderr if out is None else out
    stats = BridgeStats(reader.kind, cfg.source, reader.device)
    sequencer = FrameSequencer()
    reader.open()  # first: an unreachable device fails before zenoh is opened
    try:
        publisher = WirePublisher(cfg)
        try:
            say = (lambda text: None) if cfg.quiet else (lambda text: print(text, file=out,
                                                                             flush=True))
            say(f"bridge {reader.kind}: reading {reader.describe()}, publishing on "
                f"{publisher.key}")
            if not publisher.wait_for_subscriber(cfg.wait_s, stop):
                say(f"bridge {reader.kind}: no subscriber on {publisher.key} yet (is the "
                    "server running and --connect its --listen endpoint?); publishing anyway")
            start = time.monotonic()
            next_status = start + cfg.status_interval_s
            bad_seen = 0
            while not stop.is_set():
                for sample in reader.read(min(_POLL_S, max(next_status - time.monotonic(), 0))):
                    _publish(cfg, sample, sequencer, publisher, stats)
                if reader.bad_packets != bad_seen:
                    stats.bad_packets(reader.bad_packets - bad_seen)
                    bad_seen = reader.bad_packets
                now = time.monotonic()
                if now >= next_status:
                    stats.unmapped.update(reader.unmapped)
                    say(stats.status_line(now, cfg.status_interval_s))
                    next_status += cfg.status_interval_s * max(
                        1, int((now - next_status) // cfg.status_interval_s) + 1)
            summary = stats.summary()
            summary.update(restarts=sequencer.restarts, key=publisher.key,
                           elapsed_s=round(time.monotonic() - start, 3))
            return summary
        finally:
            publisher.close()
    finally:
        reader.close()


def _publish(cfg: BridgeCfg, sample: DeviceSample, sequencer: FrameSequencer,
             publisher: WirePublisher, stats: BridgeStats) -> None:
    seq, dropped = sequencer.next(sample.frame_number)
    if seq is None:
        stats.duplicate(time.monotonic())
        return
    try:
        message = wire_message(source=cfg.source, seq=seq,
                               capture_ns=sample.receive_ns - sample.device_latency_ns,
                               style=sample.style, basis=sample.basis, bodies=sample.bodies,
                               extra=sample.extra)
    except ValueError:  # a non-finite number got through: count it, keep the bridge running
        stats.bad_packets(1)
        return
    publisher.put(message)
    latency_ns = time.monotonic_ns() - sample.receive_ns + sample.device_latency_ns
    stats.frame(dropped=dropped, untracked=sample.untracked, latency_ns=latency_ns,
                at_s=time.monotonic())
