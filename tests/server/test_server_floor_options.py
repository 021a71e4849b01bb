"""Below the floor: each latency option lowers the end-to-end delay the loop's LatencyTracker
measures, compared with the default in the same lock-step run set-up (deterministic).

The q̇_t options are compared with the backward difference (the default before them); the
faster policy and the prediction horizon with today's default (q̇_t "stream", 50 Hz). Expected
drops from the theory of the held loop (controller/theory.py, the reciprocating hand at 1 Hz,
η = 0.9, ω_n = 10): q̇_t sampled at the newest operator sample instead of differenced saves 5.6 ms
at 50 Hz (zoh_delay "backward" 59.4 ms against "sampled" 53.8 ms); the policy at 100 and 200 Hz
with a sampled q̇_t saves 5.0 and 7.5 ms (48.8 and 46.3 ms); a constant-velocity horizon h leads
by atan(ω h) / ω, 19.9 ms at h = 20 ms. Each test asserts at least half of its theoretical drop.
(1 Hz rather than the paper's 0.5 Hz: three periods in a 3.5 s window keep the runs short.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.prediction import prediction_lead
from controller.theory import zoh_delay
from server.cli.generate import UsageError
from server.cli.serve_command import serve_configs
from server.io.ingest import FrameStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator

FREQUENCY_HZ = 1.0
OMEGA = 2.0 * math.pi * FREQUENCY_HZ
DURATION_S = 6.5
WINDOW_S = 3.5  # from 3 s on: the operator holds the calibration pose 2 s and blends in 1 s


def end_to_end_ms(**fields) -> float:
    """The tracker's end-to-end estimate over the last WINDOW_S of a lock-step run (the
    operator holds the calibration pose 2 s and blends into the motion over 1 s)."""
    cfg = LoopCfg(realtime=False, **fields)
    operator = SyntheticOperator(motion=MotionCfg(motion="reciprocate",
                                                  frequency_hz=FREQUENCY_HZ))
    loop = TeleopLoop(cfg, FrameStore(), stream=SyntheticStream(operator, rate_hz=120.0))
    loop.run_lockstep(DURATION_S)
    return 1e3 * loop.latency.end_to_end_s(window_s=WINDOW_S)


@pytest.fixture(scope="module")
def default_ms() -> float:
    return end_to_end_ms()


@pytest.fixture(scope="module")
def backward_ms() -> float:
    return end_to_end_ms(target_velocity="backward")


def hold_ms(hz: float, velocity: str = "backward") -> float:
    return 1e3 * float(zoh_delay(OMEGA, 10.0, 0.9, 1.0 / hz, velocity=velocity))


@pytest.mark.slow
def test_stream_rate_velocity_lowers_the_end_to_end_delay(backward_ms):
    expected = hold_ms(50.0) - hold_ms(50.0, "sampled")  # 5.6 ms
    assert backward_ms - end_to_end_ms(target_velocity="stream") >= 0.5 * expected


@pytest.mark.slow
def test_jacobian_velocity_lowers_the_end_to_end_delay(backward_ms):
    expected = hold_ms(50.0) - hold_ms(50.0, "sampled")
    assert backward_ms - end_to_end_ms(target_velocity="jacobian") >= 0.5 * expected


@pytest.mark.slow
@pytest.mark.parametrize("hz", [100.0, 200.0])
def test_a_faster_policy_lowers_the_end_to_end_delay(default_ms, hz):
    expected = hold_ms(50.0, "sampled") - hold_ms(hz, "sampled")  # 5.0 and 7.5 ms
    assert default_ms - end_to_end_ms(policy_hz=hz) >= 0.5 * expected


@pytest.mark.slow
def test_a_prediction_horizon_lowers_the_end_to_end_delay_by_its_lead(default_ms):
    expected = 1e3 * float(prediction_lead(OMEGA, 0.02))  # 19.9 ms
    assert default_ms - end_to_end_ms(predict_s=0.02) >= 0.5 * expected


def test_the_default_q_t_velocity_is_the_quadratic_through_the_last_three_targets():
    """The default loop (`target_velocity="stream"`) feeds forward, at every teleoperated tick,
    the derivative at the newest sample's capture time of the quadratic through the last three
    joint targets on their samples' capture times (Lagrange's formula, written out here)."""
    assert LoopCfg().target_velocity == "stream"
    operator = SyntheticOperator(motion=MotionCfg(
        motion="reciprocate", calibration_s=0.6, blend_s=0.3, frequency_hz=1.0))
    loop = TeleopLoop(LoopCfg(realtime=False, auto_calibrate_after_s=0.4, engage_s=0.0),
                      FrameStore(), stream=SyntheticStream(operator))
    ticks: list = []
    loop.listeners.append(lambda r: ticks.append(
        (None if r.frame is None else r.frame.capture_ns * 1e-9, r.action.copy(),
         r.target_velocity.copy(), r.safety)))
    for _ in range(60):  # 1.2 s: calibrated at 0.4 s, moving from 0.9 s on
        loop.tick()
    checked = 0
    for k in range(len(ticks) - 15, len(ticks)):
        (t0, q0, _, s0), (t1, q1, _, s1), (t2, q2, qd, s2) = ticks[k - 2:k + 1]
        assert s0 == s1 == s2 == "running" and None not in (t0, t1, t2)
        expected = (q0 * (t2 - t1) / ((t0 - t1) * (t0 - t2))
                    + q1 * (t2 - t0) / ((t1 - t0) * (t1 - t2))
                    + q2 * (2 * t2 - t0 - t1) / ((t2 - t0) * (t2 - t1)))
        np.testing.assert_allclose(qd, expected, rtol=1e-6, atol=1e-9)
        checked += 1
    assert checked == 15 and np.max(np.abs(ticks[-1][2])) > 0.1  # the arm moves


def test_the_options_are_flags_and_bad_values_are_refused():
    cfg = serve_configs(["--headless", "--fast", "--target-velocity", "stream",
                         "--predict-s", "0.03", "--policy-hz", "200"])
    assert cfg.loop.target_velocity == "stream"
    assert cfg.loop.predict_s == pytest.approx(0.03)
    assert cfg.loop.policy_hz == 200.0
    default = serve_configs(["--headless"])
    assert default.loop.predict_s == 0.0
    with pytest.raises(UsageError):
        serve_configs(["--headless", "--target-velocity", "forward"])
    with pytest.raises((UsageError, ValueError), match="predict_s"):
        serve_configs(["--headless", "--predict-s", "-0.005"])
    with pytest.raises(ValueError, match="target_velocity"):
        LoopCfg(target_velocity="forward")  # type: ignore[arg-type]
