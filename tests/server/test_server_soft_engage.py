"""Soft engage in the real loop: Resume after a safe hold, with and without it, and the gate.

The scenario is `extremcontrol bench engage`'s (server/bench/engage_bench.py): a reaching operator
whose stream stops for 2 s and comes back with the arms ~0.45 m from where the robot's hands are.
"""

from __future__ import annotations

import pytest

from server.bench.engage_bench import GappedStream, engage_run
from server.errors import CommandRejected
from server.io.ingest import FrameStore
from server.loop import commands as cmd
from server.loop.safety import SafetyCfg
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator


@pytest.mark.slow
def test_soft_engage_starts_at_the_robot_and_tames_the_jump():
    hard, soft = engage_run(0.0), engage_run(2.0)
    print("one-tick engage:", hard, "\nsoft engage:", soft)
    assert hard["hand_gap_m"] > 0.3  # the scenario does put the operator far away
    # One-tick engage: the first targets are the operator's mapped hands, the full gap away,
    # and the jump drives some joint to its effort limit.
    assert hard["first_target_offset_m"] == pytest.approx(hard["hand_gap_m"], abs=0.02)
    assert hard["peak_torque_fraction"] > 0.9
    # Soft engage: the first targets are the robot's own links (s(0) = 0), and the same gap is
    # covered at a fraction of the joint speed and torque.
    assert soft["first_target_offset_m"] < 0.01
    assert soft["peak_joint_speed"] < 0.25 * hard["peak_joint_speed"]
    assert soft["peak_torque_fraction"] < 0.5
    assert soft["peak_hand_speed"] < 0.3 * hard["peak_hand_speed"]
    assert soft["still_running"] and hard["still_running"]


@pytest.mark.slow
def test_resume_waits_for_the_operator_near_the_robot_unless_confirmed():
    stream = GappedStream(SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="reach"))),
                          3.0, 5.0)
    loop = TeleopLoop(LoopCfg(realtime=False, safety=SafetyCfg(hold_s=0.3, blend_s=1.0)),
                      FrameStore(), stream=stream)
    loop.run_lockstep(5.05)
    assert loop.snapshot.safety == "damped"
    future = loop.submit(cmd.Resume())
    loop.tick()
    with pytest.raises(CommandRejected, match=r"operator's (left|right) hand maps 0\.\d\d m from "
                                              r"the robot's .* confirm"):
        future.result(timeout=1.0)
    assert loop.snapshot.safety == "damped"  # nothing changed
    future = loop.submit(cmd.Resume(confirm=True))
    loop.tick()
    assert future.result(timeout=1.0) == {"safety": "running"}
    loop.tick()
    assert 0.0 < loop.status()["engage"]["progress"] < 0.1
