"""Recording benchmark: `extremcontrol bench recording --json -`.

Three parts, numbers as JSON:

* fast: a 10-minute episode at 50 Hz (30,000 synthetic ticks, one raw message each) fed as fast
  as the writer accepts (the feeder waits while the queue is three quarters full): ticks
  dropped, writer throughput, on_tick cost in the feeding thread (p50/p99), peak RSS growth.
* paced: a stand-in for the loop on absolute 20 ms deadlines doing the real physics work of a
  tick (20 MuJoCo steps of the fixed-base G1 under the PD law at 1 kHz) and handing a TickRecord
  built from the real state to the recorder; run once without and once with recording, counting
  missed deadlines and the tick's duration, so the recorder's cost shows as a difference.
* export: the 30,000-tick episode exported to a LeRobot dataset without video.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from recordings.dataset.export_lerobot import ExportCfg, export_lerobot
from recordings.recorder import Recorder
from recordings.synthetic_ticks import raw_payload, synthetic_joint_names, synthetic_tick

__all__ = ["run_recording_benchmark"]


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


class _RssSampler:
    """Peak resident memory while it runs, sampled every 20 ms."""

    def __init__(self):
        self.baseline = _rss_mb()
        self.peak = self.baseline
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.wait(0.02):
            self.peak = max(self.peak, _rss_mb())

    def stop(self) -> dict:
        self._stop.set()
        self._thread.join()
        return {"rss_baseline_mb": self.baseline, "rss_peak_mb": self.peak,
                "rss_growth_mb": self.peak - self.baseline}


def _percentiles_us(samples_ns) -> dict:
    a = np.asarray(samples_ns) * 1e-3
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


def _fast(root: Path, ticks: int) -> tuple[dict, str]:
    meta = {"joint_names": synthetic_joint_names(), "policy_hz": 50.0}
    records = [synthetic_tick(k) for k in range(min(ticks, 500))]  # reused: generation is slow
    recorder = Recorder(root)
    limit = recorder.cfg.queue_size * 3 // 4
    costs = np.zeros(ticks, np.int64)  # preallocated: the benchmark's own memory stays flat
    sampler = _RssSampler()
    start = time.perf_counter()
    episode = recorder.start("benchmark", None, meta)
    for k in range(ticks):
        # Ticks numbered on (the exporter refuses a tick count that goes back).
        record = dataclasses.replace(records[k % len(records)], tick=k + 1, time_s=k / 50.0)
        t0 = time.perf_counter_ns()
        recorder.on_tick(record)
        costs[k] = time.perf_counter_ns() - t0
        recorder.on_raw("synthetic", record.wall_ns, raw_payload(k))
        while recorder.backlog > limit:
            time.sleep(0.0005)
    summary = recorder.stop(wait=True)
    seconds = time.perf_counter() - start
    memory = sampler.stop()
    recorder.close()
    return {"ticks": ticks, "ticks_written": summary["ticks"],
            "dropped_ticks": summary["dropped_ticks"], "seconds": seconds,
            "ticks_per_s": ticks / seconds, "episode_bytes": summary["bytes"],
            "bytes_per_tick": summary["bytes"] / ticks, "on_tick_us": _percentiles_us(costs),
            **memory}, episode


def _tick_record(k: int, sim, q_target, kp, kd, torque):
    from server.loop.tick_record import TickRecord
    from server.loop.timing import STAGES

    positions, quats = sim.link_poses()
    linear, angular = sim.pelvis_velocity()
    return TickRecord(
        tick=k, time_s=sim.time, wall_ns=time.monotonic_ns(), frame=None,
        target_positions=positions + 0.01, target_quats=quats, observation=None,
        action=q_target.copy(), target_velocity=np.zeros(29), q=sim.q, qd=sim.qd,
        torque=torque, kp=kp, kd=kd, eta=np.full(29, 0.9), link_positions=positions,
        link_quats=quats, pelvis_linear_velocity=linear, pelvis_angular_velocity=angular,
        stage_ms=dict.fromkeys(STAGES, 0.1), errors=np.zeros((3, 6)), safety="running")


def _paced(root: Path | None, seconds: float) -> dict:
    """A 50 Hz loop doing 20 physics steps per tick; with a recorder when `root` is given."""
    from controller.pd import pd_torque
    from sim.model import G1ModelCfg
    from sim.simulation import G1Sim

    sim = G1Sim(G1ModelCfg(base_mode="fixed", timestep=0.001))
    q_target = sim.q
    kp, kd = np.full(29, 40.0), np.full(29, 2.0)
    recorder = Recorder(root) if root is not None else None
    if recorder is not None:
        recorder.start("paced", None, {"joint_names": list(sim.joint_names), "policy_hz": 50.0})
    period_ns = 20_000_000
    ticks = round(seconds * 50)
    misses, work, costs = 0, [], []
    start = time.monotonic_ns()
    for k in range(ticks):
        deadline = start + k * period_ns
        now = time.monotonic_ns()
        if now < deadline:
            time.sleep((deadline - now) * 1e-9)
        t0 = time.perf_counter_ns()
        torque = np.zeros(29)
        for _ in range(20):
            torque = pd_torque(sim.q, sim.qd, q_target, 0.0, kp, kd, 0.0, sim.effort_limit)
            sim.step(torque + sim.gravity_torque())
        record = _tick_record(k, sim, q_target, kp, kd, torque)
        t1 = time.perf_counter_ns()
        if recorder is not None:
            recorder.on_tick(record)
        t2 = time.perf_counter_ns()
        work.append(t2 - t0)
        costs.append(t2 - t1)
        if time.monotonic_ns() > start + (k + 1) * period_ns:
            misses += 1
    out = {"ticks": ticks, "deadline_misses": misses, "tick_work_us": _percentiles_us(work)}
    if recorder is not None:
        summary = recorder.stop(wait=True)
        recorder.close()
        out |= {"ticks_written": summary["ticks"], "dropped_ticks": summary["dropped_ticks"],
                "bytes_per_tick": summary["bytes"] / ticks, "on_tick_us": _percentiles_us(costs)}
    return out


def run_recording_benchmark(ticks: int = 30_000, paced_s: float = 20.0,
                            root: str | None = None) -> dict:
    """Run all three parts in a temporary folder (or under `root`); returns the JSON dict."""
    base = Path(root) if root else Path(tempfile.mkdtemp(prefix="bench-recording-"))
    try:
        fast, episode = _fast(base / "fast", ticks)
        t0 = time.perf_counter()
        export = export_lerobot(ExportCfg(out=base / "lerobot", root=base / "fast"),
                                progress=False)
        export_s = time.perf_counter() - t0
        paced = {"without_recording": _paced(None, paced_s),
                 "with_recording": _paced(base / "paced", paced_s)}
    finally:
        if not root:
            shutil.rmtree(base, ignore_errors=True)
    return {"fast": fast, "export": {"frames": export["frames"], "seconds": export_s,
                                     "video": False},
            "paced": paced, "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}
