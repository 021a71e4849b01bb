"""Headless runs publish robot state like the interactive server: a real-time run on loopback
zenoh (free tcp endpoints) puts one message per policy tick on `extremcontrol/g1/state`; a
lock-step run opens no session and publishes none."""

from __future__ import annotations

import json
import threading
import time

from server.app.headless import HeadlessCfg, run_headless
from server.app.state_out import STATE_KEY, STATE_VERSION
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint
from server.loop.teleop_loop import LoopCfg


class _Watcher:
    """A zenoh session listening on its own free endpoint, subscribed to the state key; the
    server connects to it (so it is there before the server's first tick)."""

    def __init__(self) -> None:
        self.endpoint = free_tcp_endpoint()
        self.messages: list[bytes] = []
        self._lock = threading.Lock()
        self._session = ZenohCfg(listen=[self.endpoint]).open()
        self._session.declare_subscriber(STATE_KEY, self._on_sample)

    def _on_sample(self, sample) -> None:
        with self._lock:
            self.messages.append(sample.payload.to_bytes())

    def count(self) -> int:
        with self._lock:
            return len(self.messages)

    def close(self) -> None:
        self._session.close()


def test_a_realtime_headless_run_publishes_state_at_the_policy_rate():
    watcher = _Watcher()
    try:
        cfg = HeadlessCfg(loop=LoopCfg(source="synthetic"), duration_s=3.0, settle_s=0.5,
                          zenoh=ZenohCfg(listen=[free_tcp_endpoint()],
                                         connect=[watcher.endpoint]))
        assert cfg.publish_state and cfg.loop.realtime
        report = run_headless(cfg, progress=False)
        deadline = time.monotonic() + 5.0  # the last messages may still be in flight
        while watcher.count() < report["state_messages"] and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        watcher.close()
    ticks = report["ticks"]
    assert ticks >= 100  # 3 s at 50 Hz
    assert report["state_messages"] == ticks  # one put per tick
    messages = [json.loads(m) for m in watcher.messages]
    assert len(messages) >= ticks / 2
    assert all(m["v"] == STATE_VERSION for m in messages)
    assert [m["tick"] for m in messages] == sorted({m["tick"] for m in messages})
    named = [m for m in messages if "joint_names" in m]
    assert named and all(len(m["joint_names"]) == 29 for m in named)
    last = messages[-1]
    assert len(last["q"]) == len(last["q_target"]) == 29 and len(last["link_positions"]) == 6
    assert any(m["safety"] == "running" and m["target_positions"] is not None
               for m in messages)
    # Published at the policy rate: simulated time between consecutive messages is 20 ms.
    steps = {round(b["time_s"] - a["time_s"], 6)
             for a, b in zip(messages, messages[1:], strict=False) if b["tick"] == a["tick"] + 1}
    assert steps == {0.02}


def test_a_lockstep_headless_run_publishes_nothing():
    watcher = _Watcher()
    try:
        cfg = HeadlessCfg(loop=LoopCfg(source="synthetic", realtime=False), duration_s=0.2,
                          zenoh=ZenohCfg(listen=[free_tcp_endpoint()],
                                         connect=[watcher.endpoint]))
        report = run_headless(cfg, progress=False)
        time.sleep(0.2)
    finally:
        watcher.close()
    assert report["ticks"] == 10 and report["state_messages"] is None
    assert watcher.count() == 0
