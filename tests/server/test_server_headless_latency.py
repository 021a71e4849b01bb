"""End-to-end latency of the whole stack, lock-step (deterministic), against its theory.

Theory for this stack (derived in the README, "Latency"): the hand follows its joint targets
with the delay of the closed loop H(s) of the paper's Sec. III evaluated exactly at the motion's
frequency, with targets held at the policy rate and q̇_t the backward difference of consecutive
targets (`controller.theory.zoh_delay`, which includes H(s)'s own -φ/ω: 194 ms at η = 0, 30 ms
at η = 0.9), plus the age of the newest operator sample when a tick uses it (half the stream
period on average). The IK policy's joint targets follow the mapped links with no lag of their
own, and the loop's coupling compensation makes the arm's joints respond as independent H(s).
"""

from __future__ import annotations

import math

import pytest

from controller.theory import zoh_delay
from server.app.headless import HeadlessCfg, OperatorCfg, run_headless
from server.loop.teleop_loop import LoopCfg
from server.operators.synthetic_operator import MotionCfg

OMEGA_N = 10.0
FREQUENCY_HZ = 0.5  # ω = 3.14 rad/s, the paper's test frequency
STREAM_HZ = 120.0
POLICY_PERIOD_S = 0.02


def stack_theory_ms(eta: float) -> float:
    omega = 2 * math.pi * FREQUENCY_HZ
    return 1e3 * (zoh_delay(omega, OMEGA_N, eta, POLICY_PERIOD_S) + 0.5 / STREAM_HZ)


@pytest.fixture(scope="module")
def reports():
    out = {}
    for eta in (0.0, 0.9):
        cfg = HeadlessCfg(
            loop=LoopCfg(realtime=False, eta=eta, omega_n=OMEGA_N),
            duration_s=20.0,
            operator=OperatorCfg(motion=MotionCfg(motion="reciprocate",
                                                  frequency_hz=FREQUENCY_HZ),
                                 rate_hz=STREAM_HZ))
        out[eta] = run_headless(cfg, progress=False)
    return out


@pytest.mark.slow
def test_feedforward_cuts_end_to_end_latency_by_at_least_120_ms(reports):
    assert reports[0.0]["e2e_latency_ms"] - reports[0.9]["e2e_latency_ms"] >= 120.0


@pytest.mark.slow
@pytest.mark.parametrize("eta", [0.0, 0.9])
def test_end_to_end_latency_matches_the_stacks_discrete_time_theory(reports, eta):
    measured = reports[eta]["e2e_latency_ms"]
    expected = stack_theory_ms(eta)  # ≈ 208 ms at η = 0, ≈ 47 ms at η = 0.9
    assert abs(measured - expected) <= max(8.0, 0.05 * expected), (measured, expected)


@pytest.mark.slow
def test_report_has_every_promised_field(reports):
    report = reports[0.9]
    for key in ("e2e_latency_ms", "control_delay_ms", "tracking", "stage_latency_ms", "rtf",
                "deadline_misses", "ticks", "rejected", "policy", "base_mode",
                "pelvis_height_min_m"):
        assert key in report, key
    assert set(report["stage_latency_ms"]) == {"ingest_wait", "mapping", "observation",
                                               "policy", "pd_apply"}
    for stats in report["stage_latency_ms"].values():
        assert stats["p50"] <= stats["p99"] <= stats["max"]
    assert set(report["tracking"]) == {"E_pos", "E_l_pos", "E_l_rot"}
    assert report["policy"] == "ik" and report["base_mode"] == "harness"
    assert report["ticks"] == round(20.0 / POLICY_PERIOD_S)
    assert sum(report["rejected"].values()) == 0
    # Lock-step: the control delay is the held closed loop's (the joints carry the motion).
    expected = 1e3 * zoh_delay(math.pi, OMEGA_N, 0.9, POLICY_PERIOD_S)
    assert abs(report["control_delay_ms"] - expected) <= max(8.0, 0.1 * expected)
