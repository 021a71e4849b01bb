"""A bridge's counters: the per-second status line and the final summary (pure)."""

from __future__ import annotations

import numpy as np

__all__ = ["BridgeStats"]


class BridgeStats:
    """Counts what a bridge received and published, per status interval and in total.

    Args:
        kind: The bridge ("optitrack", "steamvr-udp"), for the status line.
        source: The wire source id.
        device: Where the device is (HOST:PORT), for the waiting line.
    """

    def __init__(self, kind: str, source: str, device: str) -> None:
        self.kind, self.source, self.device = kind, source, device
        self.received = self.sent = self.dropped = self.untracked_frames = 0
        self.malformed = self.duplicates = 0
        self.unmapped: set[str] = set()
        self._latencies_ms: list[float] = []
        self._all_latency_ms: list[float] = []  # bounded: one value kept per interval
        self._latency_max_ms = 0.0
        self._interval = self._new_interval()
        self._last_receive_s: float | None = None

    @staticmethod
    def _new_interval() -> dict:
        return {"sent": 0, "dropped": 0, "untracked": 0, "malformed": 0, "names": set()}

    def frame(self, *, dropped: int, untracked: tuple[str, ...], latency_ns: int,
              at_s: float) -> None:
        """One published frame: device frames missed before it, its untracked bodies, and its
        latency from the device (exposure, where known, else arrival) to the publish."""
        self.received += 1
        self.sent += 1
        self.dropped += dropped
        iv = self._interval
        iv["sent"] += 1
        iv["dropped"] += dropped
        if untracked:
            self.untracked_frames += 1
            iv["untracked"] += 1
            iv["names"].update(untracked)
        latency_ms = latency_ns / 1e6
        self._latencies_ms.append(latency_ms)
        self._latency_max_ms = max(self._latency_max_ms, latency_ms)
        self._last_receive_s = at_s

    def duplicate(self, at_s: float) -> None:
        self.received += 1
        self.duplicates += 1
        self._last_receive_s = at_s

    def bad_packets(self, n: int) -> None:
        """Datagrams that did not parse (not published)."""
        self.malformed += n
        self._interval["malformed"] += n

    def status_line(self, now_s: float, interval_s: float) -> str:
        """The line for the interval that ends now; starts the next interval."""
        iv, self._interval = self._interval, self._new_interval()
        lat, self._latencies_ms = self._latencies_ms, []
        head = f"bridge {self.kind} → {self.source}:"
        if iv["sent"] == 0:
            since = ("no frame yet" if self._last_receive_s is None
                     else f"no frame for {now_s - self._last_receive_s:.0f} s")
            line = f"{head} waiting for {self.device} ({since})"
        else:
            p50 = float(np.median(lat))
            self._all_latency_ms.append(p50)
            untracked = f"untracked {iv['untracked']} frames"
            if iv["names"]:
                untracked += f" ({', '.join(sorted(iv['names']))})"
            line = (f"{head} {iv['sent'] / interval_s:.1f} Hz | dropped {iv['dropped']} | "
                    f"{untracked} | latency p50 {p50:.2f} ms, max {max(lat):.2f} ms")
        if iv["malformed"]:
            line += f" | {iv['malformed']} bad packets"
        line += (f" | total sent {self.sent}, dropped {self.dropped}, "
                 f"untracked {self.untracked_frames}")
        if self.unmapped:
            line += (f" | not in the body map (the server rejects these frames): "
                     f"{', '.join(sorted(self.unmapped))}")
        return line

    def summary(self) -> dict:
        """Totals, JSON-ready; latency_ms_p50 is the median of the intervals' medians."""
        lat = self._all_latency_ms + ([float(np.median(self._latencies_ms))]
                                      if self._latencies_ms else [])
        return {"bridge": self.kind, "source": self.source, "device": self.device,
                "received": self.received, "sent": self.sent, "dropped": self.dropped,
                "untracked_frames": self.untracked_frames, "duplicates": self.duplicates,
                "bad_packets": self.malformed, "unmapped": sorted(self.unmapped),
                "latency_ms_p50": round(float(np.median(lat)), 3) if lat else None,
                "latency_ms_max": round(self._latency_max_ms, 3) if self.sent else None}
