"""`extremcontrol bench ingest`: what one input frame costs, and zenoh's loopback latency.

- decode+validate+convert per frame (FrameStore.receive: JSON parse, checks, basis conversion,
  body map, store swap), for each style, over a reaching motion;
- publish -> receive latency on loopback between two zenoh sessions in one process and across
  processes (`python -m server.cli publish` in a child process), on the shared monotonic clock,
  to the moment zenoh's callback starts (before decoding). Two stamps: "send" (read just before
  the put: transport alone) and "deadline" (the scheduled capture time: adds the publisher's
  wake-up error, as a camera's exposure-to-send time would).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from server.bench.mapping_bench import machine_info
from server.io.ingest import FrameStore, ZenohIngest
from server.io.wire import decode
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint
from server.operators.publisher import DEFAULT_BASES
from server.operators.streams import SyntheticStream, ZenohPublisherThread
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

__all__ = ["measure_latency", "run_ingest_benchmark"]


def _stats_us(samples_ns) -> dict[str, float]:
    us = np.asarray(samples_ns, dtype=float) / 1e3
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "max": float(us.max())}


def _ingest_cost(style: str, frames: int) -> dict[str, object]:
    operator = SyntheticOperator(HumanBody(), MotionCfg(motion="reach", calibration_s=0.5))
    stream = SyntheticStream(operator, style=style, basis=DEFAULT_BASES[style])
    payloads = [stream.payload(n) for n in range(frames)]
    store = FrameStore()
    receive_ns, decode_ns = [], []
    for n, payload in enumerate(payloads):
        start = time.perf_counter_ns()
        frame = store.receive(payload, n)
        receive_ns.append(time.perf_counter_ns() - start)
        if frame is None:
            raise RuntimeError(f"benchmark frame rejected: {store.last_rejection()}")
    for payload in payloads:
        start = time.perf_counter_ns()
        decode(payload)
        decode_ns.append(time.perf_counter_ns() - start)
    return {"receive_us": _stats_us(receive_ns), "decode_only_us": _stats_us(decode_ns),
            "payload_bytes": int(np.median([len(p) for p in payloads]))}


def _latency_tap(latencies: list[int]):
    def tap(payload, receive_ns, frame) -> None:
        if frame is not None:
            latencies.append(receive_ns - frame.capture_ns)
    return tap


def measure_latency(seconds: float = 5.0, rate_hz: float = 120.0, *,
                    cross_process: bool = False, stamp: str = "send") -> dict[str, object]:
    """Loopback publish -> receive latency in [ms] between two zenoh sessions."""
    endpoint = free_tcp_endpoint()
    store = FrameStore()
    latencies: list[int] = []
    store.add_tap(_latency_tap(latencies))
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])):
        if cross_process:
            cmd = [sys.executable, "-m", "server.cli", "publish", "--source", "bench",
                   "--connect", endpoint, "--rate", str(rate_hz), "--duration", str(seconds),
                   "--stamp", stamp, "--quiet"]
            root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
            done = subprocess.run(cmd, cwd=root, capture_output=True, text=True,
                                  timeout=seconds + 60)
            if done.returncode != 0:
                raise RuntimeError(f"publisher failed: {done.stderr.strip()}")
        else:
            operator = SyntheticOperator(HumanBody(), MotionCfg(motion="reach"))
            stream = SyntheticStream(operator, source="bench", rate_hz=rate_hz)
            with ZenohPublisherThread(stream, ZenohCfg.publisher(endpoint),
                                      duration_s=seconds, stamp=stamp,
                                      wait_for_subscriber_s=5.0) as pub:
                pub.join(seconds + 10)
        time.sleep(0.2)  # the last messages in flight
    if len(latencies) < 10:
        raise RuntimeError(f"only {len(latencies)} messages arrived")
    ms = np.asarray(latencies, dtype=float) / 1e6
    return {"stamp": stamp, "messages": len(latencies), "median_ms": float(np.median(ms)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()),
            "rejected": {k: v for k, v in store.rejected().items() if v}}


def run_ingest_benchmark(frames: int = 2000, latency_s: float = 5.0,
                         cross_process: bool = True) -> dict[str, object]:
    """The JSON-ready result of the whole benchmark."""
    if frames < 10:
        raise ValueError(f"frames must be at least 10, got {frames}")
    result: dict[str, object] = {"benchmark": "ingest", "frames": frames,
                                 "ingest": {s: _ingest_cost(s, frames) for s in DEFAULT_BASES}}
    if latency_s > 0:
        result["latency_s"] = latency_s
        result["rate_hz"] = 120.0
        for where in ("in_process", "cross_process") if cross_process else ("in_process",):
            result[f"zenoh_latency_{where}"] = {
                stamp: measure_latency(latency_s, cross_process=where == "cross_process",
                                       stamp=stamp) for stamp in ("send", "deadline")}
    result["machine"] = machine_info()
    return result
