"""LatencyTracker on real-looking streams: known delays recovered, idle and leading refused.

The operator publishes at 120 Hz and the robot ticks at 50 Hz, each sample stamped with its own
time, as in the loop; the robot's right hand is the operator's evaluated at ``t - d`` and its arm
joints follow their targets ``d_c`` later, so the expected values are the injected delays.
"""

import numpy as np
import pytest

from controller.errors import DelayEstimationError
from controller.links import RIGHT_HAND
from server.loop.latency import LatencyTracker

STREAM_HZ = 120.0
TICK_HZ = 50.0
DURATION_S = 12.0  # more than the 10 s window, so the window is full
ARMS = np.zeros(29, bool)
ARMS[15:22] = True  # seven joints stand in for an arm


def smooth_hand(rng):
    """Random smooth 3-D hand motion, band-limited noise (0.2-2 Hz), about 4 cm per axis."""
    freqs = rng.uniform(0.2, 2.0, (3, 30))
    phases = rng.uniform(0.0, 2 * np.pi, (3, 30))
    amps = 0.012 / np.sqrt(freqs)
    return lambda t: np.array([0.3, -0.2, 1.0]) + np.sum(
        amps * np.sin(2 * np.pi * freqs * t + phases), axis=1)


def walking_hand(_rng):
    """A forward walk (0.6 m/s along x) with a 1.8 Hz, 4 cm sideways sway (along y)."""
    return lambda t: np.array([0.6 * t, 0.04 * np.sin(2 * np.pi * 1.8 * t), 1.0])


def idle_hand(rng):
    return lambda t: np.array([0.3, -0.2, 1.0]) + rng.normal(0.0, 0.001, 3)


def joint_targets(t):
    """(7,) arm-joint targets [rad] over time: a few slow sines per joint, 0.1-0.3 rad."""
    j = np.arange(7)[:, None]
    f = np.array([0.37, 0.81, 1.3])
    return np.sum(0.1 * np.sin(2 * np.pi * f * t + j * np.array([0.4, 1.1, 2.3])), axis=1)


def feed(hand, e2e_s, control_s, rng, noise_m=0.0005):
    tracker = LatencyTracker(ARMS, stream_hz=STREAM_HZ, tick_hz=TICK_HZ)
    events = [(k / STREAM_HZ, "operator") for k in range(int(DURATION_S * STREAM_HZ))]
    events += [(k / TICK_HZ, "robot") for k in range(int(DURATION_S * TICK_HZ))]
    for t, kind in sorted(events):
        links = np.zeros((6, 3))
        if kind == "operator":
            links[RIGHT_HAND] = hand(t) + rng.normal(0.0, noise_m, 3)
            tracker.add_operator(t, links)
            continue
        links[RIGHT_HAND] = hand(t - e2e_s) + rng.normal(0.0, noise_m, 3)
        q_t, q = np.zeros(29), np.zeros(29)
        q_t[ARMS], q[ARMS] = joint_targets(t), joint_targets(t - control_s)
        tracker.add_robot(t, links, q_t, q)
    return tracker


@pytest.mark.parametrize("motion", [smooth_hand, walking_hand])
def test_known_delays_are_recovered_within_2_ms(motion):
    tracker = feed(motion(np.random.default_rng(0)), 0.045, 0.030, np.random.default_rng(1))
    estimates = tracker.estimates()
    assert set(estimates) == {"end_to_end", "control_delay"}
    e2e, control = estimates["end_to_end"], estimates["control_delay"]
    assert set(e2e) == {"value_ms", "window_s", "confidence", "reason"}
    assert e2e["reason"] is None and abs(e2e["value_ms"] - 45.0) <= 2.0, e2e
    assert control["reason"] is None and abs(control["value_ms"] - 30.0) <= 2.0, control
    for e in (e2e, control):
        assert e["confidence"] >= 0.75 and e["window_s"] == pytest.approx(10.0, abs=0.03), e
    # The older read-outs agree with it over the same window.
    assert 1e3 * tracker.end_to_end_s(10.0) == pytest.approx(e2e["value_ms"])
    assert 1e3 * tracker.control_delay_s(10.0) == pytest.approx(control["value_ms"])


def test_idle_operator_is_no_estimate_with_its_reason():
    tracker = feed(idle_hand(np.random.default_rng(2)), 0.045, 0.030, np.random.default_rng(3))
    e2e = tracker.estimates()["end_to_end"]
    assert e2e["value_ms"] is None and e2e["confidence"] == 0.0
    assert e2e["reason"].startswith("operator idle: hand moved ")
    with pytest.raises(DelayEstimationError, match="operator idle"):
        tracker.end_to_end_s(10.0)


def test_robot_that_leads_its_operator_is_never_a_negative_latency():
    tracker = feed(smooth_hand(np.random.default_rng(4)), -0.020, -0.010,
                   np.random.default_rng(5))
    for key, estimate in tracker.estimates().items():
        assert estimate["value_ms"] is None, (key, estimate)
        assert estimate["reason"], key
    with pytest.raises(DelayEstimationError, match="edge of the lag range"):
        tracker.end_to_end_s(10.0)


def test_empty_tracker_says_why():
    estimates = LatencyTracker(ARMS).estimates()
    for estimate in estimates.values():
        assert estimate == {"value_ms": None, "window_s": 0.0, "confidence": 0.0,
                            "reason": estimate["reason"]}
        assert "not enough" in estimate["reason"]


def test_a_nan_in_the_history_is_no_estimate_not_an_exception():
    # A policy that returned one NaN target, an operator sample with NaN: the estimates (run on
    # the loop thread) say so and the loop goes on.
    tracker = LatencyTracker(np.ones(29, bool))
    for k in range(600):
        t = k / 50.0
        hand = np.zeros((6, 3))
        hand[RIGHT_HAND] = [np.sin(t), 0.0, 0.0]
        q_t = np.full(29, np.sin(t + 0.05))
        if k == 300:
            q_t[3] = np.nan
        tracker.add_robot(t, hand, q_t, np.full(29, np.sin(t)))
        tracker.add_operator(t, np.full((6, 3), np.nan) if k == 200 else hand)
    estimates = tracker.estimates(10.0)
    assert estimates["end_to_end"]["value_ms"] is None and estimates["end_to_end"]["reason"]
    control = estimates["control_delay"]
    assert control["value_ms"] is None or np.isfinite(control["value_ms"])
