"""Delay with confidence: known delays in real-looking motion are recovered, weak ones refused.

Expected values are the injected delays (each response is its reference evaluated at ``t - d``,
exactly) and, for the confidence terms, the formula's inputs computed independently (a cosine's
standard deviation, the correlation of a signal with noise of known power).
"""

import numpy as np
import pytest

from controller.delay import estimate_delay_with_confidence
from controller.errors import DelayEstimationError

DT = 0.002  # s, the grid LatencyTracker correlates on
DURATION_S = 10.0  # the default sliding window
MAX_LAG_S = 0.5
NOISE_FLOOR_M = 0.003
SENSOR_NOISE_M = 0.0005  # per grid sample, in both signals


def smooth_motion(rng):
    """Random smooth hand motion: band-limited noise (random-phase multisine, 0.2-2 Hz, falling
    spectrum), about 4 cm standard deviation, evaluable at any time [s] -> [m]."""
    freqs = rng.uniform(0.2, 2.0, 40)
    phases = rng.uniform(0.0, 2 * np.pi, 40)
    amps = 0.012 / np.sqrt(freqs)
    return lambda t: np.sin(2 * np.pi * freqs * np.asarray(t)[..., None] + phases) @ amps


def step_motion(rng):
    """Reaches: a step of random height every 0.6-1.5 s through a first-order lag (50 ms)."""
    onsets = np.cumsum(rng.uniform(0.6, 1.5, 20)) - 1.0
    heights = rng.normal(0.0, 0.05, 20)
    tau = 0.05

    def motion(t):
        since = np.asarray(t)[..., None] - onsets
        return np.where(since > 0, 1.0 - np.exp(-np.maximum(since, 0.0) / tau), 0.0) @ heights
    return motion


def walking_motion(rng):
    """Walking seen along the sway: a forward drift (0.6 m/s) plus a 1.8 Hz, 4 cm sway."""
    phase = rng.uniform(0.0, 2 * np.pi)
    return lambda t: 0.6 * np.asarray(t) + 0.04 * np.sin(2 * np.pi * 1.8 * np.asarray(t) + phase)


MOTIONS = {"smooth": smooth_motion, "steps": step_motion, "walking": walking_motion}


def pair(motion, delay_s, rng, noise=SENSOR_NOISE_M):
    t = np.arange(0.0, DURATION_S, DT)
    reference = motion(t) + rng.normal(0.0, noise, t.size)
    response = motion(t - delay_s) + rng.normal(0.0, noise, t.size)
    return reference, response


def estimate(reference, response, **kw):
    return estimate_delay_with_confidence(reference, response, DT, MAX_LAG_S,
                                          noise_floor=NOISE_FLOOR_M, **kw)


@pytest.mark.parametrize("kind", list(MOTIONS))
@pytest.mark.parametrize("delay_ms", [25.0, 45.0, 80.0])
def test_known_delay_is_recovered_within_2_ms_with_high_confidence(kind, delay_ms):
    for seed in range(3):
        rng = np.random.default_rng(seed)
        result = estimate(*pair(MOTIONS[kind](rng), delay_ms / 1e3, rng))
        assert result.reason is None and result.lag_s is not None, result
        assert abs(1e3 * result.lag_s - delay_ms) <= 2.0, (seed, result)
        assert result.confidence >= 0.75, (seed, result)


def test_idle_operator_gives_no_estimate():
    # A hand at rest: tracker noise (1 mm) and a slow 2 mm drift, followed exactly by the robot.
    rng = np.random.default_rng(3)
    t = np.arange(0.0, DURATION_S, DT)
    rest = 0.002 * np.sin(2 * np.pi * 0.05 * t) + rng.normal(0.0, 0.001, t.size)
    result = estimate(rest, np.roll(rest, 20))
    assert result.lag_s is None and result.energy == 0.0 and result.confidence == 0.0
    assert "too little motion" in result.reason


def test_reversed_response_gives_no_estimate():
    rng = np.random.default_rng(4)
    reference, response = pair(smooth_motion(rng), 0.045, rng)
    result = estimate(reference, -response)
    assert result.lag_s is None and result.confidence < 0.5, result


def test_unrelated_signals_give_no_estimate():
    for seed in range(5):
        rng = np.random.default_rng(10 + seed)
        reference = pair(smooth_motion(rng), 0.0, rng)[0]
        response = pair(smooth_motion(rng), 0.0, rng)[0]
        result = estimate(reference, response)
        assert result.lag_s is None and result.confidence < 0.5, (seed, result)


@pytest.mark.parametrize("lead_ms", [5.0, 30.0])
def test_response_that_leads_is_never_a_negative_delay(lead_ms):
    # The robot cannot lead a causal target: the peak lies below the range, at its lower edge.
    rng = np.random.default_rng(5)
    result = estimate(*pair(smooth_motion(rng), -lead_ms / 1e3, rng))
    assert result.lag_s is None and "edge of the lag range" in result.reason
    assert result.peak_lag_s is not None and abs(result.peak_lag_s) < 1e-9


def test_delay_beyond_the_range_is_no_estimate():
    rng = np.random.default_rng(6)
    result = estimate(*pair(smooth_motion(rng), 0.6, rng))
    assert result.lag_s is None and "edge of the lag range" in result.reason


def test_periodic_motion_with_two_candidate_lags_is_ambiguous():
    # A 3 Hz shake repeats every 333 ms, so 50 ms and 383 ms align it equally well.
    t = np.arange(0.0, DURATION_S, DT)
    result = estimate(0.05 * np.sin(6 * np.pi * t), 0.05 * np.sin(6 * np.pi * (t - 0.05)))
    assert result.correlation > 0.99 and result.sharpness < 0.1
    assert result.lag_s is None and "no clear correlation peak" in result.reason


def test_energy_term_is_the_share_of_variance_above_the_noise_floor():
    # A cosine over whole periods has standard deviation A / sqrt(2) and no linear trend, so a
    # floor of A / 2 leaves 1 - (A / 2)^2 / (A^2 / 2) = 1 / 2.
    amplitude = 0.04
    t = np.arange(0.0, DURATION_S, DT)  # 5 whole periods at 0.5 Hz
    reference = amplitude * np.cos(np.pi * t)
    result = estimate_delay_with_confidence(reference, amplitude * np.cos(np.pi * (t - 0.05)),
                                            DT, MAX_LAG_S, noise_floor=amplitude / 2,
                                            min_confidence=0.0)
    assert result.energy == pytest.approx(0.5, abs=1e-3)
    assert result.lag_s == pytest.approx(0.05, abs=1e-4)


def test_peak_term_is_the_explained_share_of_the_response_variance():
    # Response = delayed reference + independent noise at power SNR 4: r^2 = 4 / 5.
    rng = np.random.default_rng(7)
    reference, response = pair(smooth_motion(rng), 0.04, rng, noise=0.0)
    response = response + rng.normal(0.0, np.std(response) / 2.0, response.size)
    result = estimate(reference, response)
    assert result.peak == pytest.approx(0.8, abs=0.02)
    assert result.confidence == pytest.approx(result.peak * result.sharpness * result.energy)


def test_malformed_input_raises_a_clear_error():
    x = np.sin(np.arange(1000) * 0.01)
    with pytest.raises(DelayEstimationError, match="equal length"):
        estimate_delay_with_confidence(x, x[:-1], DT, MAX_LAG_S)
    with pytest.raises(DelayEstimationError, match="lag range"):
        estimate_delay_with_confidence(x, x, DT, max_lag_s=5.0)
    with pytest.raises(DelayEstimationError, match="lag range"):
        estimate_delay_with_confidence(x, x, DT, max_lag_s=0.1, min_lag_s=0.1)
    with pytest.raises(DelayEstimationError, match="NaN"):
        estimate_delay_with_confidence(np.where(x > 0.5, np.nan, x), x, DT, MAX_LAG_S)
    with pytest.raises(DelayEstimationError, match="noise_floor"):
        estimate_delay_with_confidence(x, x, DT, MAX_LAG_S, noise_floor=-1.0)
