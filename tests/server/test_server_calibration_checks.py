"""Calibrate through the real loop judges the last half second of frames: it refuses a moving
operator and a stream whose body is untracked, accepts one holding the pose, and the status shows
the same checks live before the button is pressed."""

from __future__ import annotations

import json

import pytest

from server.errors import CommandRejected
from server.io.ingest import FrameStore
from server.loop import commands as cmd
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator


class UntrackedHand:
    """The synthetic stream with the right hand's tracker occluded in every frame."""

    def __init__(self, inner):
        self.inner, self.source = inner, inner.source

    def payloads_until(self, t_s):
        out = []
        for capture_ns, payload in self.inner.payloads_until(t_s):
            message = json.loads(payload)
            for body in message["bodies"]:
                if body["name"] == "right_hand":
                    body["tracked"] = False
            out.append((capture_ns, json.dumps(message).encode()))
        return out


def loop_for(stream) -> TeleopLoop:
    return TeleopLoop(LoopCfg(realtime=False, auto_calibrate_after_s=None), FrameStore(),
                      stream=stream)


def calibrate(loop):
    future = loop.submit(cmd.Calibrate())
    loop.tick()
    return future.result(timeout=1.0)


def operator(motion: str, calibration_s: float) -> SyntheticStream:
    return SyntheticStream(SyntheticOperator(motion=MotionCfg(motion=motion,
                                                              calibration_s=calibration_s)))


def test_an_operator_holding_the_pose_calibrates_and_the_check_said_so_first():
    loop = loop_for(operator("reach", calibration_s=30.0))
    loop.run_lockstep(0.2)
    assert not loop.status()["calibration_check"]["ready"]  # 0.2 s of frames: too short
    assert "hold the pose still" in loop.status()["calibration_check"]["problems"][0]
    loop.run_lockstep(0.6)
    assert loop.status()["calibration_check"] == {"ready": True, "problems": []}
    assert calibrate(loop)["scale"] > 0 and loop.calibration is not None


def test_a_moving_operator_is_refused_with_what_moved():
    loop = loop_for(operator("reach", calibration_s=0.0))  # reaching from the start
    loop.run_lockstep(1.5)
    check = loop.status()["calibration_check"]
    assert not check["ready"] and "hold still" in check["problems"][0]
    with pytest.raises(CommandRejected, match=r"hold still: in the last 0.5 s the .*hand"):
        calibrate(loop)
    assert loop.calibration is None  # nothing changed


def test_an_untracked_body_is_refused_and_the_refusal_says_why():
    loop = loop_for(UntrackedHand(operator("reach", calibration_s=30.0)))
    loop.run_lockstep(0.8)
    assert loop.store.health()["synthetic"].rejected.get("missing_body", 0) > 0
    with pytest.raises(CommandRejected, match=r"no frames from source 'synthetic' \(its frames "
                                              r"are being rejected: missing_body"):
        calibrate(loop)
    assert loop.calibration is None
