"""Per-stage timing of the loop: how long each stage of a tick took.

Stages, in tick order: `ingest_wait` (sample arrival to the tick that uses it), `mapping`,
`observation`, `policy`, `pd_apply` (new targets installed and the first physics step's torque
applied). Samples go into fixed-size ring buffers, so memory stays bounded on runs of any length.
"""

from __future__ import annotations

import numpy as np

STAGES: tuple[str, ...] = ("ingest_wait", "mapping", "observation", "policy", "pd_apply")


class StageTimes:
    """Ring buffers of stage durations in [ms].

    Args:
        capacity: Samples kept per stage (65536 covers 20 minutes at 50 Hz).
    """

    def __init__(self, capacity: int = 65536, stages: tuple[str, ...] = STAGES):
        self.stages = stages
        self._data = {s: np.zeros(capacity) for s in stages}
        self._count = dict.fromkeys(stages, 0)
        self._max = dict.fromkeys(stages, 0.0)
        self._capacity = capacity

    def add(self, stage: str, duration_ns: int) -> None:
        ms = duration_ns * 1e-6
        n = self._count[stage]
        self._data[stage][n % self._capacity] = ms
        self._count[stage] = n + 1
        if ms > self._max[stage]:
            self._max[stage] = ms

    def count(self, stage: str) -> int:
        return self._count[stage]

    def recent(self, stage: str, n: int | None = None) -> np.ndarray:
        """The last `n` (default: all kept) samples of `stage`, oldest first."""
        count = self._count[stage]
        kept = min(count, self._capacity)
        n = kept if n is None else min(n, kept)
        index = (np.arange(count - n, count)) % self._capacity
        return self._data[stage][index]

    def summary(self, last: int | None = None) -> dict[str, dict[str, float]]:
        """{stage: {"p50", "p99", "max", "count"}} in [ms] over the last `last` samples."""
        out = {}
        for stage in self.stages:
            samples = self.recent(stage, last)
            if samples.size == 0:
                out[stage] = {"p50": float("nan"), "p99": float("nan"), "max": float("nan"),
                              "count": 0}
                continue
            p50, p99 = np.percentile(samples, [50, 99])
            out[stage] = {"p50": float(p50), "p99": float(p99),
                          "max": float(samples.max() if last else self._max[stage]),
                          "count": int(self._count[stage])}
        return out
