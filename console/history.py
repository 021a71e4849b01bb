"""Rolling time series for the live plots (the last minute of latency and tracking)."""

from __future__ import annotations

import threading
from collections import deque

import numpy as np


class RollingSeries:
    """Named series sampled together, kept over the last `window_s` seconds.

    A sample with a missing value (None or NaN) is dropped whole: the plots get plain float arrays
    with one shared time axis, uPlot cannot range over NaN, and a made-up value (0, or the last
    one repeated) would draw an estimate that does not exist.

    Args:
        names: The series, in plot order.
        window_s: Seconds kept [s].
    """

    def __init__(self, names: tuple[str, ...], window_s: float = 60.0):
        self.names = names
        self.window_s = window_s
        self._t: deque[float] = deque()
        self._values: dict[str, deque[float]] = {n: deque() for n in names}
        self._lock = threading.Lock()

    def add(self, time_s: float, values: dict[str, float | None]) -> bool:
        """Append one sample; False (dropped) if a value is missing."""
        row = [values.get(name) for name in self.names]
        if any(v is None or not np.isfinite(v) for v in row):
            return False
        with self._lock:
            self._t.append(float(time_s))
            for name, value in zip(self.names, row, strict=True):
                self._values[name].append(float(value))
            while self._t and self._t[0] < time_s - self.window_s:
                self._t.popleft()
                for series in self._values.values():
                    series.popleft()
        return True

    def __len__(self) -> int:
        return len(self._t)

    def arrays(self, relative_to: float | None = None) -> tuple[np.ndarray, ...]:
        """(t, *series) as float arrays; t relative to `relative_to` (e.g. now → t ≤ 0)."""
        with self._lock:
            t = np.array(self._t, dtype=float)
            series = [np.array(self._values[n], dtype=float) for n in self.names]
        if relative_to is not None:
            t = t - relative_to
        return (t, *series)
