"""Feature statistics computed in a streaming way, with LeRobot's keys and aggregation rule.

Per feature and per dimension: min, max, mean, std (population), count, and the quantiles
q01, q10, q50, q90, q99. Two passes over the data: the first gives the exact moments and the
range (chunks merged with Chan et al.'s parallel formula), the second fills a histogram over that
range from which the quantiles are interpolated (exact to one bin: range / 5000). Neither pass
holds more than one chunk. Episodes are then combined as LeRobot combines them: weighted means,
pooled variance, min of lower and max of upper quantiles.
"""

from __future__ import annotations

import numpy as np

__all__ = ["QUANTILES", "StreamingStats", "aggregate_stats"]

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)


class StreamingStats:
    """Statistics of an (N, D) stream fed in chunks: `update` for every chunk (pass 1), then
    `update_histogram` for every chunk again (pass 2), then `result()`.

    Args:
        dim: D, the feature's length.
        bins: Histogram bins per dimension for the quantiles.
    """

    def __init__(self, dim: int, bins: int = 5000):
        self.dim = dim
        self.bins = bins
        self.count = 0
        self._mean = np.zeros(dim)
        self._m2 = np.zeros(dim)
        self._min = np.full(dim, np.inf)
        self._max = np.full(dim, -np.inf)
        self._hist: np.ndarray | None = None

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, np.float64).reshape(len(x), self.dim)
        n = len(x)
        if n == 0:
            return
        mean = x.mean(axis=0)
        m2 = ((x - mean) ** 2).sum(axis=0)
        total = self.count + n
        delta = mean - self._mean
        self._mean = self._mean + delta * (n / total)
        self._m2 = self._m2 + m2 + delta**2 * (self.count * n / total)
        self.count = total
        self._min = np.minimum(self._min, x.min(axis=0))
        self._max = np.maximum(self._max, x.max(axis=0))

    def update_histogram(self, x: np.ndarray) -> None:
        x = np.asarray(x, np.float64).reshape(len(x), self.dim)
        if self._hist is None:
            self._hist = np.zeros((self.dim, self.bins), np.int64)
        width = np.where(self._max > self._min, self._max - self._min, 1.0)
        index = np.floor((x - self._min) / width * self.bins).astype(np.int64)
        np.clip(index, 0, self.bins - 1, out=index)
        flat = (index + np.arange(self.dim) * self.bins).reshape(-1)
        self._hist += np.bincount(flat, minlength=self.dim * self.bins).reshape(
            self.dim, self.bins)

    def _quantile(self, q: float) -> np.ndarray:
        out = np.empty(self.dim)
        target = q * self.count
        for d in range(self.dim):
            if self._max[d] <= self._min[d] or self._hist is None:
                out[d] = self._min[d]
                continue
            cumulative = np.cumsum(self._hist[d])
            i = int(np.searchsorted(cumulative, target))
            i = min(i, self.bins - 1)
            before = cumulative[i - 1] if i > 0 else 0
            inside = cumulative[i] - before
            width = (self._max[d] - self._min[d]) / self.bins
            fraction = (target - before) / inside if inside else 0.0
            out[d] = self._min[d] + (i + fraction) * width
        return out

    def result(self) -> dict[str, np.ndarray]:
        """{"min", "max", "mean", "std", "count", "q01", ...}; arrays of shape (D,), count (1,)."""
        if self.count == 0:
            raise ValueError("no samples")
        stats = {"min": self._min.copy(), "max": self._max.copy(), "mean": self._mean.copy(),
                 "std": np.sqrt(np.maximum(self._m2 / self.count, 0.0)),
                 "count": np.array([self.count])}
        for q, key in zip(QUANTILES, QUANTILE_KEYS, strict=True):
            stats[key] = self._quantile(q)
        return stats


def aggregate_stats(per_episode: list[dict[str, dict[str, np.ndarray]]]
                    ) -> dict[str, dict[str, np.ndarray]]:
    """Combine per-episode stats the way LeRobot does for its meta/stats.json."""
    out = {}
    for key in {k for stats in per_episode for k in stats}:
        items = [s[key] for s in per_episode if key in s]
        counts = np.array([int(s["count"][0]) for s in items], np.float64)
        total = counts.sum()
        means = np.stack([s["mean"] for s in items])
        shape = (-1,) + (1,) * (means.ndim - 1)
        w = counts.reshape(shape)
        mean = (means * w).sum(axis=0) / total
        variances = np.stack([s["std"] ** 2 for s in items])
        variance = ((variances + (means - mean) ** 2) * w).sum(axis=0) / total
        agg = {"min": np.min(np.stack([s["min"] for s in items]), axis=0),
               "max": np.max(np.stack([s["max"] for s in items]), axis=0),
               "mean": mean, "std": np.sqrt(variance), "count": np.array([int(total)])}
        for q in QUANTILE_KEYS:
            if all(q in s for s in items):
                values = np.stack([s[q] for s in items])
                agg[q] = values.min(axis=0) if int(q[1:]) <= 50 else values.max(axis=0)
        out[key] = agg
    return out
