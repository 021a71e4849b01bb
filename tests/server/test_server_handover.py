"""The handover to a fallback policy when a student's inputs are unlike its training
(`LoopCfg.fallback_policy`, server/loop/teleop_loop.py).

A real lock-step loop with the shipped student, and a synthetic operator doing what no
training motion does (`ReferenceWobble` limbs: one arm raised, one lowered, both swung out and
rolled fast, both feet kicking). The expected moment comes from the student's own read-out
(`input_range.first_unlike_tick`), not from the loop's handover code.
"""

from __future__ import annotations

import numpy as np
import pytest

from console.format import latency_tracking_markdown
from policies.training.reference_wobble import LimbDraw, ReferenceWobble, WobbleDraw
from server.errors import ServerError
from server.io.ingest import FrameStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator

pytestmark = pytest.mark.slow

LIMBS = LimbDraw(lower_rad=(-0.9, 1.0), lower_amp_rad=(0.3, 0.5), out_rad=(0.6, 0.6),
                 out_amp_rad=(0.5, 0.5), roll_rad=(1.5, -1.5), frequency_hz=(0.6, 0.6),
                 lift_m=(0.9, 0.9), lift_hz=(0.4, 0.3))


def _loop(fallback: str | None) -> TeleopLoop:
    operator = ReferenceWobble(SyntheticOperator(motion=MotionCfg(motion="calibration")),
                               WobbleDraw(limbs=LIMBS))
    cfg = LoopCfg(realtime=False, policy="student", fallback_policy=fallback)
    return TeleopLoop(cfg, FrameStore(stale_after_s=cfg.safety.stale_after_s),
                      stream=SyntheticStream(operator, source="synthetic", rate_hz=120.0))


def test_the_fallback_takes_over_when_the_student_is_first_unlike_training():
    loop = _loop("loco-ik")
    student = loop.policy
    assert loop.status()["handover"] is None
    while loop.handover is None and loop.ticks < 600:
        loop.tick()
    # The fallback's first targets get no feedforward velocity: the jump from the student's
    # targets to its own is not a motion of the operator.
    assert loop.handover is not None and not np.any(loop._qd_target)
    loop.tick()
    assert np.any(loop._qd_target)  # from the next tick on, the fallback's own
    while loop.ticks < 600:  # 12 s: calibrated at 2 s, the limbs fade in from 3 s
        loop.tick()
    flagged = student.input_range.first_unlike_tick
    assert flagged is not None
    handover = loop.handover
    assert handover is not None and (handover["from"], handover["to"]) == ("student", "loco-ik")
    # The tick after the read-out first flagged (it flags as the student acts).
    assert handover["at_s"] == pytest.approx((flagged + 1) * loop.cfg.policy_period_s,
                                             abs=1.5 * loop.cfg.policy_period_s)
    assert "unlike training" in handover["reason"]
    status = loop.status()
    assert status["policy"] == "loco-ik" and status["handover"] == handover
    assert status["policy_inputs"] is None  # loco-ik has no training data to compare with
    # The same simulation went on: the robot stood through the 7 s after the handover.
    assert loop.pelvis_height_min_m > 0.6 and 12.0 - handover["at_s"] > 5.0
    assert "student → loco-ik" in latency_tracking_markdown(status)


def test_without_a_fallback_the_student_keeps_running_and_a_wrong_base_is_refused():
    loop = _loop(None)
    student = loop.policy
    for _ in range(400):
        loop.tick()
    assert student.input_range.first_unlike_tick is not None  # flagged all the same
    assert loop.policy is student and loop.handover is None
    assert "handover" not in latency_tracking_markdown(loop.status())
    with pytest.raises(ServerError, match="fallback policy ik needs the harness base"):
        _loop("ik")
