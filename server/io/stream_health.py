"""Per-stream statistics: frames, rate and jitter over a recent window, age, staleness.

`StreamStats` is the accumulator a FrameStore keeps per source (not thread-safe on its own: the
store's lock guards it); `StreamHealth` is the immutable snapshot handed out.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["StreamHealth", "StreamStats"]


@dataclass(frozen=True)
class StreamHealth:
    """A snapshot of one source's stream.

    Attributes:
        source: Source id.
        frames: Valid frames accepted in total.
        rate_hz: Accepted frames per second over the recent window (0 with fewer than 2).
        jitter_ms: Standard deviation of the inter-arrival times over the window, in [ms].
        age_ms: Time since the newest valid frame arrived, in [ms]; inf before the first.
        last_seq: Sequence number of the newest valid frame; -1 before the first.
        stale: No valid frame for longer than the store's `stale_after_s` (or none yet).
        rejected: Rejected frames of this source by cause.
        restarts: Times the source restarted its sequence after going stale.
        last_rejection: "cause: detail" of the newest rejection, or None.
    """

    source: str
    frames: int
    rate_hz: float
    jitter_ms: float
    age_ms: float
    last_seq: int
    stale: bool
    rejected: dict[str, int] = field(default_factory=dict)
    restarts: int = 0
    last_rejection: str | None = None

    def as_dict(self) -> dict:
        """JSON-safe: an infinite age becomes None."""
        d = asdict(self)
        if not math.isfinite(d["age_ms"]):
            d["age_ms"] = None
        return d


class StreamStats:
    """Arrival times and counters of one source.

    Args:
        window_s: Length of the recent window for rate and jitter, in [s].
        max_samples: Cap on the arrival times kept (bounds memory at any stream rate).
    """

    def __init__(self, window_s: float = 2.0, max_samples: int = 4096) -> None:
        self.window_ns = int(window_s * 1e9)
        self.arrivals: deque[int] = deque(maxlen=max_samples)
        self.frames = 0
        self.last_seq = -1
        self.last_receive_ns: int | None = None
        self.restarts = 0
        self.rejected: Counter[str] = Counter()
        self.last_rejection: str | None = None

    def accept(self, receive_ns: int, seq: int) -> None:
        self.frames += 1
        self.last_seq = seq
        self.last_receive_ns = receive_ns
        self.arrivals.append(receive_ns)
        horizon = receive_ns - self.window_ns
        while self.arrivals and self.arrivals[0] < horizon:
            self.arrivals.popleft()

    def reject(self, cause: str, detail: str) -> None:
        self.rejected[cause] += 1
        self.last_rejection = f"{cause}: {detail}"

    def snapshot(self, source: str, now_ns: int, stale_after_s: float) -> StreamHealth:
        recent = np.array([t for t in self.arrivals if t >= now_ns - self.window_ns], dtype=float)
        rate = jitter = 0.0
        if recent.size >= 2:
            gaps = np.diff(recent)
            span = recent[-1] - recent[0]
            rate = (recent.size - 1) / span * 1e9 if span > 0 else 0.0
            jitter = float(gaps.std()) / 1e6
        if self.last_receive_ns is None:
            age_ms = math.inf
        else:
            age_ms = max(now_ns - self.last_receive_ns, 0) / 1e6
        return StreamHealth(source=source, frames=self.frames, rate_hz=float(rate),
                            jitter_ms=jitter, age_ms=age_ms, last_seq=self.last_seq,
                            stale=age_ms > stale_after_s * 1e3, rejected=dict(self.rejected),
                            restarts=self.restarts, last_rejection=self.last_rejection)
