"""Delay estimation: known fractional lags in noisy smooth signals, phase fits, clear errors."""


import numpy as np
import pytest

from controller import DelayEstimationError, estimate_delay, sine_phase_delay, whole_periods

DT = 0.01
N = 20000


def sum_of_sines(t):
    # Smooth (at least 19 samples per cycle at 100 Hz) yet with enough bandwidth: with noise in
    # both signals the lag's spread scales with 1 / bandwidth^2, and at SNR 10 this set gives
    # about 0.035 samples (measured over 30 seeds), well inside the 0.2 tolerance.
    freqs = np.array([0.9, 2.3, 3.7, 5.3])
    phases = np.array([0.3, 2.0, -1.0, 0.7])
    amps = np.array([1.0, 0.8, 0.6, 0.5])
    return np.sum(amps * np.sin(2 * np.pi * freqs * t[:, None] + phases), axis=1)


def lowpass_noise(rng, lag_samples):
    """Band-limited noise and a copy delayed by a fractional lag (exact spectral shift)."""
    spectrum = np.fft.rfft(rng.normal(size=N))
    freqs = np.fft.rfftfreq(N)  # cycles per sample
    spectrum[freqs > 0.05] = 0.0  # spread about 0.03 samples at SNR 10, as for the sines
    x = np.fft.irfft(spectrum, N)
    y = np.fft.irfft(spectrum * np.exp(-2j * np.pi * freqs * lag_samples), N)
    return x, y


def noisy(rng, s, snr=10.0):
    """Add white noise at a power signal-to-noise ratio of ``snr``."""
    return s + rng.normal(scale=np.std(s) / np.sqrt(snr), size=s.shape)


@pytest.mark.parametrize("lag", [12.3, -7.6, 0.45])
@pytest.mark.parametrize("kind", ["sines", "lowpass"])
def test_recovers_fractional_lag_in_noise(lag, kind):
    rng = np.random.default_rng(42)
    if kind == "sines":
        t = np.arange(N) * DT
        x, y = sum_of_sines(t), sum_of_sines(t - lag * DT)
    else:
        x, y = lowpass_noise(rng, lag)
    # Amplitude and offset of the response must not matter.
    estimate = estimate_delay(noisy(rng, x), 0.3 * noisy(rng, y) + 5.0, DT, max_lag_s=5.0)
    assert abs(estimate / DT - lag) < 0.2


def test_matches_brute_force_pearson_at_integer_lag():
    # Brute force: np.corrcoef over each overlap, independent of the FFT and cumulative sums.
    rng = np.random.default_rng(3)
    x, y = lowpass_noise(rng, 9.0)
    x, y = noisy(rng, x[:600]), noisy(rng, y[:600])
    r = [np.corrcoef(x[: len(x) - k], y[k:])[0, 1] for k in range(0, 20)]
    peak = int(np.argmax(r))
    parabola = 0.5 * (r[peak - 1] - r[peak + 1]) / (r[peak - 1] - 2 * r[peak] + r[peak + 1])
    assert np.isclose(estimate_delay(x, y, 1.0, max_lag_s=40), peak + parabola, atol=1e-9)


@pytest.mark.parametrize(
    "reference, response, match",
    [
        (np.zeros(10), np.zeros(10), "too short"),
        (np.ones(100), np.arange(100.0), "reference signal is flat"),
        (np.r_[np.nan, np.arange(99.0)], np.arange(100.0), "NaN"),
        (np.arange(100.0), np.arange(99.0), "equal length"),
    ],
)
def test_clear_errors(reference, response, match):
    with pytest.raises(DelayEstimationError, match=match):
        estimate_delay(reference, response, DT)


def test_lag_window_errors():
    t = np.arange(2000) * DT
    x = sum_of_sines(t)
    with pytest.raises(DelayEstimationError, match="half the signal"):
        estimate_delay(x, x, DT, max_lag_s=15.0)
    # A slow sine lagging 0.5 s, searched only within 0.2 s, peaks at the window's edge.
    with pytest.raises(DelayEstimationError, match="increase max_lag_s"):
        estimate_delay(np.sin(0.6 * t), np.sin(0.6 * (t - 0.5)), DT, max_lag_s=0.2)


@pytest.mark.parametrize("delay_fraction", [0.1, -0.3, 0.6])
def test_sine_phase_delay(delay_fraction):
    omega = 2.0
    period = 2 * np.pi / omega
    t = np.arange(int(10 * period / DT)) * DT
    delay = delay_fraction * period
    reference = 1.5 * np.sin(omega * t + 0.4) + 0.2
    response = 0.7 * np.sin(omega * (t - delay) + 0.4) - 3.0
    expected = delay if delay_fraction <= 0.5 else delay - period  # wrapped to (-P/2, P/2]
    assert np.isclose(sine_phase_delay(reference, response, DT, omega), expected, atol=1e-9)


def test_sine_phase_delay_errors():
    t = np.arange(200) * DT
    with pytest.raises(DelayEstimationError, match="less than one period"):
        sine_phase_delay(np.sin(0.5 * t), np.sin(0.5 * t), DT, 0.5)
    with pytest.raises(DelayEstimationError, match="no component"):
        sine_phase_delay(np.sin(2 * np.pi * t), t, DT, 2 * np.pi * 3.0)


def test_whole_periods():
    # 100 samples per period; 25 skipped; 975 left hold 9 whole periods.
    assert whole_periods(1000, 0.01, 2 * np.pi, settle_s=0.25) == slice(25, 925)
    with pytest.raises(DelayEstimationError, match="only 9 whole periods"):
        whole_periods(1000, 0.01, 2 * np.pi, settle_s=0.25, min_periods=10)

