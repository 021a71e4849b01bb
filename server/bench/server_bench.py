"""`extremcontrol bench server`: the real-time server's speed, latency and memory, as JSON.

Runs, in one process and one after the other:
- lock-step (`--fast`) with the IK policy: real-time factor and per-stage timings;
- real time, the synthetic operator publishing over zenoh at 120 Hz, reciprocating at 0.5 Hz:
  end-to-end latency at η = 0.9, ω_n = 10, sample-to-targets time, deadline misses; the same
  with ω_n = 15 and with a 100 Hz policy;
- optionally (`--memory-minutes N`) a long real-time run sampling the resident memory.
"""

from __future__ import annotations

import math
import threading
import time

from controller.theory import zoh_delay
from server.app.headless import HeadlessCfg, OperatorCfg, run_headless
from server.bench.mapping_bench import machine_info
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint
from server.loop.teleop_loop import LoopCfg
from server.operators.synthetic_operator import MotionCfg


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _run(duration_s: float, realtime: bool, **loop_kwargs) -> dict:
    cfg = HeadlessCfg(
        loop=LoopCfg(realtime=realtime, **loop_kwargs), duration_s=duration_s,
        operator=OperatorCfg(motion=MotionCfg(motion="reciprocate", frequency_hz=0.5)),
        zenoh=ZenohCfg(listen=[free_tcp_endpoint()]))
    report = run_headless(cfg, progress=False)
    omega = math.pi
    tuning_eta = report["eta"]["arms"]
    # The loop's q̇_t: the backward difference of held targets, or sampled at the newest sample.
    velocity = "backward" if cfg.loop.target_velocity == "backward" else "sampled"
    theory = 1e3 * float(zoh_delay(omega, report["omega_n"], tuning_eta,
                                   1.0 / report["policy_hz"], velocity=velocity)) + 500.0 / 120.0
    return {
        "realtime": realtime, "duration_s": duration_s, "policy_hz": report["policy_hz"],
        "omega_n": report["omega_n"], "eta": tuning_eta,
        "e2e_latency_ms": report["e2e_latency_ms"], "theory_e2e_ms": theory,
        "control_delay_ms": report["control_delay_ms"], "rtf": report["rtf"],
        "deadline_misses": report["deadline_misses"], "stalls": report["stalls"],
        "ticks": report["ticks"], "sample_to_targets_ms": report["sample_to_targets_ms"],
        "stage_latency_ms": report["stage_latency_ms"], "tracking": report["tracking"],
        "max_rss_mb": report["max_rss_mb"],
    }


def _memory_run(minutes: float) -> dict:
    samples: list[tuple[float, float]] = []
    stop = threading.Event()
    start = time.monotonic()

    def sample() -> None:
        while not stop.wait(10.0):
            samples.append((time.monotonic() - start, _rss_mb()))

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        result = _run(minutes * 60.0, True, eta=0.9)
    finally:
        stop.set()
        thread.join()
    after_warmup = [mb for t, mb in samples if t > 60.0] or [mb for _, mb in samples]
    return {"minutes": minutes, "rss_mb_samples": [round(mb, 1) for _, mb in samples],
            "rss_mb_first_after_warmup": after_warmup[0] if after_warmup else None,
            "rss_mb_max": max(mb for _, mb in samples) if samples else None,
            "rss_growth_mb": (after_warmup[-1] - after_warmup[0]) if after_warmup else None,
            "deadline_misses": result["deadline_misses"], "ticks": result["ticks"],
            "stalls": result["stalls"], "e2e_latency_ms": result["e2e_latency_ms"]}


def run_server_benchmark(duration_s: float = 20.0, memory_minutes: float = 0.0) -> dict:
    result = {"benchmark": "server", "machine": machine_info(), "rss_mb_start": _rss_mb()}
    result["lockstep_ik"] = _run(duration_s, False, eta=0.9)
    result["realtime_eta0.9_wn10"] = _run(duration_s, True, eta=0.9)
    result["realtime_eta0.9_wn15"] = _run(duration_s, True, eta=0.9, omega_n=15.0)
    result["realtime_eta0.9_wn10_100hz"] = _run(duration_s, True, eta=0.9, policy_hz=100.0)
    if memory_minutes > 0:
        result["memory"] = _memory_run(memory_minutes)
    return result
