"""Task scenes through the real loop: a scripted operator bounces the paddle's ball, the tick
records carry the objects, and scene commands switch and reset (lock-step, deterministic)."""

from __future__ import annotations

import numpy as np
import pytest

from server.app.headless import OperatorCfg
from server.errors import CommandRejected
from server.io.ingest import FrameStore
from server.loop import commands as cmd
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.source_registry import make_stream
from server.operators.synthetic_operator import MotionCfg
from sim import scenes


def _loop(scene: str, motion: MotionCfg) -> TeleopLoop:
    stream = make_stream("synthetic", OperatorCfg(motion=motion))
    cfg = LoopCfg(policy="ik", scene=scene, realtime=False, source=stream.source)
    return TeleopLoop(cfg, FrameStore(), stream=stream)


def _bounces(motion: MotionCfg, seconds: float) -> tuple[int, list]:
    loop = _loop("paddle", motion)
    records = []
    loop.listeners.append(records.append)
    loop.run_lockstep(seconds)
    return loop.scene_status.best, records


@pytest.mark.slow
def test_a_scripted_operator_bounces_the_ball_and_a_still_one_does_not():
    """The operator's right hand beats at 2 Hz, 7 cm (the `reciprocate` motion): through the
    mapping, the IK policy and the feedforward PD the paddle hits the ball up past
    BOUNCE_APEX_M. The same run with the operator holding still (the control): the dropped ball
    bounces lower than that (restitution 0.9 from PADDLE_DROP_M: 0.81 × 0.20 m), so nothing
    counts; what counts is the hand's work."""
    hitting, records = _bounces(MotionCfg(motion="reciprocate", frequency_hz=2.0,
                                          amplitude_m=0.07), 5.2)
    still, _ = _bounces(MotionCfg(motion="calibration"), 5.2)
    assert hitting >= 1
    assert still == 0
    # The record carries the ball: it hung still above the paddle until the operator drove
    # the robot, then fell and came back up.
    balls = np.array([r.objects[0] for r in records])
    assert balls.shape == (260, scenes.OBJECT_STATE_SIZE)
    assert np.all(balls[:50, 7:10] == 0.0)
    assert (balls[:, 9] > 1.0).any()  # moving up fast after a hit [m/s]
    assert records[-1].scene.best == hitting


def test_scene_commands_switch_reset_and_refuse():
    loop = _loop("none", MotionCfg(motion="calibration"))
    loop.run_lockstep(0.1)
    assert loop.snapshot.status["scene"]["objects"] == []

    future = loop.submit(cmd.SetScene("box"))
    while not future.done():  # prepared on a worker, installed at the top of a tick
        loop.tick()
    assert future.result()["objects"] == ["box"]
    loop.tick()
    status = loop.snapshot.status["scene"]
    assert status["scene"] == "box" and status["objects"] == ["box"]
    box = loop.sim.object_state()[0]
    np.testing.assert_allclose(box[:3], scenes.BOX_REST, atol=2e-3)

    # Knock the box off, reset: it is back on the table and the robot is where it was.
    moved = box.copy()
    moved[:3] = [1.5, 0.5, 0.2]
    loop.sim.scene.set_object_state(loop.sim.data, moved)
    q = loop.sim.q
    reset = loop.submit(cmd.ResetScene())
    loop.tick()
    assert reset.result()["scene"] == "box"
    np.testing.assert_allclose(loop.sim.object_state()[0, :3], scenes.BOX_REST, atol=2e-3)
    np.testing.assert_allclose(loop.sim.q, q, atol=0.05)

    for bad, message in ((cmd.SetScene("pong"), "unknown scene 'pong'"),
                         (cmd.ResetScene(throw_speed_mps=50.0), "outside the allowed")):
        refused = loop.submit(bad)
        loop.tick()
        with pytest.raises(CommandRejected, match=message):
            refused.result()
    assert loop.scene_name == "box" and loop.throw_speed_mps == scenes.THROW_SPEED_MPS
