"""The optical-flow latency estimator validated on videos rendered from the simulated stack
(issue 13, item 2), the paper's appendix experiment in simulation.

The real loop runs the G1 on the reciprocating hand motion; the operator's and the robot's
videos are rendered at 60 fps and the robot's is delayed by a known 50 ms. The expected latency
comes from the injection: the stack's own latency over the same clip, measured without any image
by cross-correlating the operator's published right hand with the robot's right-hand link
trajectory (the paper's motion-capture ground truth), plus the 50 ms injected. The optical-flow
estimate must be within one frame (16.7 ms) of it, and of the link cross-correlation of the
delayed run.
"""

from __future__ import annotations

import pytest

from server.bench.optical_flow_experiment import EstimatorCfg, ValidationCfg, run_validation

FRAME_MS = 1e3 / 60.0


@pytest.mark.slow
def test_rendered_stack_with_an_injected_delay_is_measured_within_one_frame():
    # 1 Hz, so that 2 s of video holds two periods; lags up to 0.4 s leave room for two
    # 0.8 s windows of the operator's signal slid over the robot's, for the uncertainty.
    cfg = ValidationCfg(delays_ms=(50.0,), clip_s=2.0, start_s=4.0, frequency_hz=1.0,
                        estimator=EstimatorCfg(max_lag_s=0.4, window_s=0.8))
    result = run_validation(cfg, progress=False)
    (row,) = result.report["rows"]
    stack_ms = result.report["stack"]["link_cross_correlation_ms"]
    assert stack_ms is not None and 20.0 < stack_ms < 150.0  # the stack does lag, plausibly
    expected = stack_ms + 50.0  # the injection on top of the stack's own latency
    assert row["estimated_ms"] is not None, row["reason"]
    assert abs(row["estimated_ms"] - expected) <= FRAME_MS
    # The same run's link cross-correlation, the robot's hand delayed by the same 50 ms.
    assert row["cross_correlation_ms"] is not None
    assert abs(row["cross_correlation_ms"] - expected) < 1.0
    assert abs(row["estimated_ms"] - row["cross_correlation_ms"]) <= FRAME_MS
    assert row["within_one_frame"] and result.report["all_within_one_frame"]
    assert row["uncertainty_ms"] is not None and row["uncertainty_ms"] < FRAME_MS
    assert len(row["window_estimates_ms"]) == 2
    # The waveforms behind it: one flow sample per pair of the 121 frames, standardised.
    (estimate,) = result.estimates
    assert estimate.operator.size == estimate.robot.size == 120
