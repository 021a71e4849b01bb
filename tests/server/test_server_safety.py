"""Bad input never crashes the loop and is counted; a stream that stops puts the robot in hold."""

from __future__ import annotations

import json

import numpy as np
import pytest

from server.errors import CommandRejected
from server.io.ingest import FrameStore
from server.loop import commands as cmd
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator


class StoppingStream:
    """The synthetic stream, cut off at `stop_s` (an operator whose streamer dies)."""

    def __init__(self, stop_s: float, garbage_every: int = 0):
        self.inner = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="reach")))
        self.source = self.inner.source
        self.stop_s = stop_s
        self.garbage_every = garbage_every
        self.sent = 0

    def payloads_until(self, t_s: float):
        out = self.inner.payloads_until(min(t_s, self.stop_s))
        mixed = []
        for capture_ns, payload in out:
            self.sent += 1
            if self.garbage_every and self.sent % self.garbage_every == 0:
                message = json.loads(payload)
                # Structurally valid but wrong frames, and plain garbage.
                bad = [b"\x00\xffnot json", json.dumps({**message, "version": 99}).encode()]
                message["bodies"][0]["quat_xyzw"] = [0.0, 0.0, 0.0, 0.5]
                bad.append(json.dumps(message).encode())
                message["bodies"][0]["quat_xyzw"] = [0.0, 0.0, 0.0, 1.0]
                message["bodies"][0]["position"] = [float("nan")] * 3
                bad.append(json.dumps(message, allow_nan=True).encode())
                mixed.extend((capture_ns, b) for b in bad)
            mixed.append((capture_ns, payload))
        return mixed


def make_loop(stream) -> TeleopLoop:
    return TeleopLoop(LoopCfg(realtime=False), FrameStore(), stream=stream)


@pytest.mark.slow
def test_garbage_among_good_frames_is_counted_by_cause_and_the_robot_keeps_tracking():
    loop = make_loop(StoppingStream(stop_s=1e9, garbage_every=7))
    loop.run_lockstep(6.0)
    rejected = loop.store.rejected()
    assert rejected["malformed"] > 0 and rejected["unknown_version"] > 0
    assert rejected["non_unit_quaternion"] > 0 and rejected["non_finite"] > 0
    assert loop.snapshot.safety == "running"
    errors = loop.tracking_means(recent=True)
    assert errors is not None and errors["E_l_pos"] < 0.05


@pytest.mark.slow
def test_a_stream_that_stops_puts_the_robot_in_safe_hold_until_the_operator_resumes():
    loop = make_loop(StoppingStream(stop_s=5.0))
    loop.run_lockstep(5.1)
    assert loop.snapshot.safety == "running"
    loop.run_lockstep(0.5)  # stale after 0.25 s: targets frozen
    assert loop.snapshot.safety == "hold"
    frozen = loop.snapshot.q_target.copy()
    loop.run_lockstep(0.3)
    np.testing.assert_array_equal(loop.snapshot.q_target, frozen)
    loop.run_lockstep(3.0)  # after hold_s, blending to the damped default pose
    assert loop.snapshot.safety == "damped"
    np.testing.assert_allclose(loop.snapshot.q_target, loop.default_pose, atol=1e-9)
    future = loop.submit(cmd.Resume())
    loop.tick()
    with pytest.raises(CommandRejected, match="stale"):
        future.result(timeout=1)
    assert loop.snapshot.safety == "damped"  # nothing changed


class RaisingListener:
    def __init__(self):
        self.calls = 0

    def __call__(self, record):
        self.calls += 1
        raise OSError("disk full")


@pytest.mark.slow
def test_a_failing_policy_or_listener_is_counted_and_the_loop_keeps_running():
    loop = make_loop(StoppingStream(stop_s=1e9))
    listener = RaisingListener()
    loop.listeners.append(listener)
    loop.run_lockstep(3.0)
    act = loop.policy.act
    failures = {"left": 5}

    def failing_act(observation):
        if failures["left"]:
            failures["left"] -= 1
            raise RuntimeError("solver diverged")
        return act(observation)

    loop.policy.act = failing_act
    loop.run_lockstep(2.0)
    status = loop.status()
    assert status["policy_errors"] == 5 and "solver diverged" in status["last_policy_error"]
    assert "disk full" in status["last_listener_error"]
    assert status["listener_errors"] == listener.calls == loop.ticks
    assert loop.snapshot.safety == "running"
    assert loop.tracking_means(recent=True)["E_l_pos"] < 0.05  # it recovered and tracks again
