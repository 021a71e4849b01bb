"""Stream delay for training: operator messages that arrive late by a varying amount.

`DelayedStream` wraps a lock-step stream (`server.operators.streams.SyntheticStream`): message n,
captured at c_n, arrives at a_n = max(a_{n-1}, c_n + d_n) with d_n uniform in [0, max_delay_s]
(in order, as one network link delivers). The loop takes the first element of what
`payloads_until` returns as the arrival time, and the payload keeps its true capture stamp, so
the frame a tick sees is older by a varying amount, as over a real network.
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["DelayedStream"]


class DelayedStream:
    """Args:
    inner: A lock-step stream with `payloads_until(t_s)` and `source`.
    max_delay_s: Largest extra delay of one message [s] (0: the inner stream unchanged).
    rng: Where the delays are drawn from.
    """

    def __init__(self, inner, max_delay_s: float, rng: np.random.Generator):
        self.inner = inner
        self.source = inner.source
        self.max_delay_s = float(max_delay_s)
        self._rng = rng
        self._pending: deque[tuple[int, bytes]] = deque()
        self._last_arrival_ns = 0

    def payloads_until(self, t_s: float) -> list[tuple[int, bytes]]:
        """Messages arrived by `t_s`, as (arrival_ns from the stream start, payload)."""
        for capture_ns, payload in self.inner.payloads_until(t_s):
            delay_ns = round(self._rng.uniform(0.0, self.max_delay_s) * 1e9)
            arrival = max(self._last_arrival_ns, capture_ns + delay_ns)
            self._last_arrival_ns = arrival
            self._pending.append((arrival, payload))
        limit = round(t_s * 1e9)
        out = []
        while self._pending and self._pending[0][0] <= limit:
            out.append(self._pending.popleft())
        return out
