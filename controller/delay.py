"""Delay between two sampled signals: cross-correlation lag and single-frequency phase.

The paper measures latency from motion itself: the lag that best aligns an operator trajectory
with the robot's (Sec. VI-D). :func:`estimate_delay` does that for arbitrary signals;
:func:`sine_phase_delay` is the sharper tool when the excitation is a sine of known frequency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.errors import DelayEstimationError

__all__ = [
    "DelayEstimate",
    "estimate_delay",
    "estimate_delay_with_confidence",
    "sine_phase_delay",
    "whole_periods",
]

MIN_SAMPLES = 16
MIN_CONFIDENCE = 0.5  # below it an estimate is "no estimate"
PEAK_MARGIN = 0.2  # correlation a peak must stand above its rival and the lag range's floor
RIPPLE = 0.02  # a local maximum rising less than this above the valley beside it is ripple


def _checked(reference, response, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The two signals as float arrays; raises DelayEstimationError for malformed input."""
    x = np.asarray(reference, dtype=float)
    y = np.asarray(response, dtype=float)
    if x.ndim != 1 or x.shape != y.shape:
        raise DelayEstimationError(
            f"reference and response must be 1-D and of equal length, got {x.shape} and {y.shape}"
        )
    if x.size < MIN_SAMPLES:
        raise DelayEstimationError(
            f"signals are too short ({x.size} samples, need at least {MIN_SAMPLES}): record longer"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise DelayEstimationError("signals contain NaN or infinite values: drop or fill the gaps")
    if not dt > 0.0:
        raise DelayEstimationError(f"dt must be positive, got {dt}")
    return x, y


def _signals(reference, response, dt: float) -> tuple[np.ndarray, np.ndarray]:
    x, y = _checked(reference, response, dt)
    for name, s in (("reference", x), ("response", y)):
        if np.ptp(s) <= 1e-12 * max(1.0, float(np.max(np.abs(s)))):
            raise DelayEstimationError(
                f"{name} signal is flat: a delay needs motion in both signals"
            )
    return x, y


def _lagged_correlation(
    x: np.ndarray, y: np.ndarray, lags: np.ndarray, detrend: bool = False
) -> np.ndarray:
    """Pearson correlation of ``x[n]`` and ``y[n + L]`` over their overlap, for each lag ``L``.

    ``x`` and ``y`` are mean-removed, shape (N,); ``lags`` are integers with ``|L| <= N / 2``.
    With ``detrend`` each overlap also loses its own least-squares line (a partial correlation
    given time), so a drift does not bias the lag as a line fitted over the whole signal
    would. Cross sums come from one FFT and the per-lag sums from cumulative sums, so the cost
    is O(N log N). Lags without a defined correlation (a flat overlap) get ``-inf``.
    """
    n = x.size
    reach = int(np.max(np.abs(lags)))
    nfft = 1 << (n + reach - 1).bit_length()  # no circular wrap-around for lags up to reach
    cross = np.fft.irfft(np.conj(np.fft.rfft(x, nfft)) * np.fft.rfft(y, nfft), nfft)
    sxy = cross[np.mod(lags, nfft)]

    def cumulative(v: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(v)])

    cx, cxx, cy, cyy = cumulative(x), cumulative(x * x), cumulative(y), cumulative(y * y)
    x0, x1 = np.maximum(0, -lags), n - np.maximum(0, lags)  # overlap: x[x0:x1], y[y0:y1]
    y0, y1 = np.maximum(0, lags), n + np.minimum(0, lags)
    count = x1 - x0
    sx, sy = cx[x1] - cx[x0], cy[y1] - cy[y0]
    var_x = cxx[x1] - cxx[x0] - sx * sx / count
    var_y = cyy[y1] - cyy[y0] - sy * sy / count
    cov = sxy - sx * sy / count
    if detrend:
        # Sums against the overlap's own time index k = 0 .. count - 1, centred.
        m = np.arange(n, dtype=float)
        cxm, cym = cumulative(x * m), cumulative(y * m)
        half = 0.5 * (count - 1)
        sxt = cxm[x1] - cxm[x0] - (x0 + half) * sx
        syt = cym[y1] - cym[y0] - (y0 + half) * sy
        stt = count * (count * count - 1.0) / 12.0
        cov = cov - sxt * syt / stt
        var_x = var_x - sxt * sxt / stt
        var_y = var_y - syt * syt / stt
    with np.errstate(divide="ignore", invalid="ignore"):
        r = cov / np.sqrt(var_x * var_y)
    return np.where(np.isfinite(r), r, -np.inf)


def _parabolic_shift(before: float, peak: float, after: float) -> float:
    """Offset [samples] of a parabola's vertex through three equally spaced points, in (-1, 1)."""
    curvature = before - 2.0 * peak + after
    # A neighbour without a correlation (a flat overlap) leaves the integer peak as it is.
    finite = np.isfinite(before) and np.isfinite(after)
    return float(0.5 * (before - after) / curvature) if finite and curvature < 0.0 else 0.0


def estimate_delay(reference, response, dt: float, max_lag_s: float | None = None) -> float:
    """Lag [s] maximising the overlap-normalised cross-correlation; positive when lagging.

    Both signals have their means removed; at each integer lag ``L`` in ``[-K, K]`` the Pearson
    correlation of ``reference[n]`` and ``response[n + L]`` over the overlapping samples is
    computed (so neither the amplitudes nor the shrinking overlap bias the peak). The integer
    peak is refined by fitting a parabola through it and its two neighbours. Cross sums come from
    one FFT and the per-lag means and norms from cumulative sums, so the cost is O(N log N).

    Args:
        reference: The leading signal, shape (N,).
        response: The lagging signal, shape (N,), sampled at the same instants.
        dt: Sample period [s].
        max_lag_s: Largest lag searched, either way [s]; default a quarter of the duration. At
            most half the duration, so every overlap holds at least half the samples.

    Returns:
        The delay of ``response`` behind ``reference`` [s].

    Raises:
        DelayEstimationError: For short, flat or non-finite signals, a lag window that is too
            small or too large, or a peak at the window's edge (the true lag may lie outside).
    """
    x, y = _signals(reference, response, dt)
    n = x.size
    k = n // 4 if max_lag_s is None else int(round(max_lag_s / dt))
    if not 1 <= k <= n // 2:
        raise DelayEstimationError(
            f"max_lag_s = {max_lag_s} s is {k} samples; it must be between 1 sample and half the "
            f"signal ({n // 2} samples = {n // 2 * dt:g} s)"
        )
    lags = np.arange(-k, k + 1)
    r = _lagged_correlation(x - x.mean(), y - y.mean(), lags)

    i = int(np.argmax(r))
    if r[i] <= 0.0:
        raise DelayEstimationError(
            "the signals are not positively correlated at any lag: check that they measure the "
            "same motion, in the same axis and sign"
        )
    if i == 0 or i == 2 * k:
        raise DelayEstimationError(
            f"the correlation peaks at the edge of the lag window ({lags[i] * dt:+g} s): the "
            "delay may lie outside it; increase max_lag_s"
        )
    return float((lags[i] + _parabolic_shift(r[i - 1], r[i], r[i + 1])) * dt)


@dataclass(frozen=True)
class DelayEstimate:
    """A delay with its confidence; ``lag_s`` is None ("no estimate") with a ``reason``.

    Attributes:
        lag_s: Delay of the response behind the reference [s], or None when not trusted.
        confidence: ``peak * sharpness * energy``, in [0, 1]; 0 for a peak at a range edge.
        correlation: Pearson correlation at the best lag, in [-1, 1] (nan when undefined).
        peak_lag_s: The best lag found, trusted or not [s] (None when nothing correlates).
        peak: ``max(correlation, 0) ** 2``, the share of the response's variance that the
            shifted reference explains.
        sharpness: How far the peak stands above its best rival and the range's floor, in [0, 1].
        energy: Share of the reference's variance above the noise floor, in [0, 1].
        reason: Why there is no estimate, a sentence; None when ``lag_s`` is set.
    """

    lag_s: float | None
    confidence: float
    correlation: float
    peak_lag_s: float | None
    peak: float
    sharpness: float
    energy: float
    reason: str | None


def _detrended(s: np.ndarray) -> np.ndarray:
    """``s`` less its least-squares straight line: a steady drift carries no timing."""
    t = np.arange(s.size) - 0.5 * (s.size - 1)
    return s - s.mean() - t * (t @ s) / (t @ t)


def _rival(r: np.ndarray, best: int) -> float:
    """Highest correlation of a peak separated from ``best`` by a valley deeper than RIPPLE.

    Range edges count when the curve still rises into them (a peak beyond the range). Returns
    ``-inf`` when the curve falls away from ``best`` on both sides.
    """
    rival = -np.inf
    for j in range(r.size):
        if j == best:
            continue
        left = r[j - 1] if j > 0 else -np.inf
        right = r[j + 1] if j + 1 < r.size else -np.inf
        if not (r[j] >= left and r[j] >= right and np.isfinite(r[j])):
            continue
        between = r[min(j, best) : max(j, best) + 1]
        if r[j] - np.min(between) >= RIPPLE:
            rival = max(rival, float(r[j]))
    return rival


def estimate_delay_with_confidence(
    reference,
    response,
    dt: float,
    max_lag_s: float,
    *,
    min_lag_s: float = 0.0,
    noise_floor: float = 0.0,
    min_confidence: float = MIN_CONFIDENCE,
) -> DelayEstimate:
    """Delay [s] of ``response`` behind ``reference`` with a confidence; "no estimate" if weak.

    A steady drift only shifts a signal and carries no timing, so the correlation is partial
    given time: the Pearson correlation ``r(L)`` of ``reference[n]`` and ``response[n + L]``,
    each less its least-squares straight line over their overlap, at each integer lag ``L`` with
    ``min_lag_s <= L dt <= max_lag_s``, and the best integer lag refined by a parabola through
    it and its neighbours. The confidence multiplies three terms, each in [0, 1]::

        peak      = max(r1, 0)^2                              (a) peak height, r1 = r(best lag)
        sharpness = clip(min(r1 - r2, r1 - r_min) / 0.2, 0, 1)  (b) uniqueness and depth
        energy    = clip(1 - (noise_floor / sigma)^2, 0, 1)   (c) signal energy
        confidence = peak * sharpness * energy

    ``peak`` is the share of the response's variance that the shifted reference explains.
    ``r2`` is the best rival peak: a local maximum (or a range edge the curve rises into)
    separated from the best one by a valley deeper than 0.02, ``-inf`` when there is none; a
    periodic motion whose period fits in the range gives ``r2 ~ r1`` (ambiguous lag). ``r_min``
    is the lowest correlation in the range: a curve that stays flat over the whole range (a slow
    motion) cannot place its peak. ``sigma`` is the standard deviation of the detrended
    reference, so ``energy`` is the share of its variance above white noise of standard
    deviation ``noise_floor`` (an idle operator's hand is all noise floor).

    The result is "no estimate" (``lag_s`` None, with a reason) when the confidence is below
    ``min_confidence``, when nothing correlates positively, or when the best lag is at an edge
    of the range (the true lag may lie beyond it; the confidence is then 0). The range is
    physical: through a causal, non-predictive stack the response cannot lead its reference, so
    end-to-end latency and control delay search ``0 <= lag <= max_lag_s``; a response that
    leads peaks at the lower edge and is rejected, never reported as a negative delay.

    Args:
        reference: The leading signal, shape (N,).
        response: The lagging signal, shape (N,), sampled at the same instants.
        dt: Sample period [s].
        max_lag_s: Largest lag searched [s], at most half the duration.
        min_lag_s: Smallest lag searched [s], below ``max_lag_s`` by at least two samples.
        noise_floor: Standard deviation of the reference's measurement noise, in the signals'
            unit (metres for positions, radians for joint angles).
        min_confidence: Confidence below which there is no estimate, in [0, 1].

    Raises:
        DelayEstimationError: For malformed input only: shapes, non-finite values, too few
            samples, a non-positive ``dt``, a negative noise floor or an impossible lag range.
    """
    x, y = _checked(reference, response, dt)
    if not (noise_floor >= 0.0 and 0.0 <= min_confidence <= 1.0):
        raise DelayEstimationError(
            f"noise_floor must be >= 0 and min_confidence in [0, 1], got {noise_floor} and "
            f"{min_confidence}"
        )
    n = x.size
    k_lo, k_hi = math.ceil(min_lag_s / dt - 1e-9), math.floor(max_lag_s / dt + 1e-9)
    if not (-(n // 2) <= k_lo and k_lo + 2 <= k_hi <= n // 2):
        raise DelayEstimationError(
            f"lag range [{min_lag_s:g}, {max_lag_s:g}] s is [{k_lo}, {k_hi}] samples; it must "
            f"span at least 2 samples within half the signal ({n // 2} samples = "
            f"{n // 2 * dt:g} s)"
        )
    x, y = _detrended(x), _detrended(y)
    sigma = float(np.std(x))
    energy = float(np.clip(1.0 - (noise_floor / sigma) ** 2, 0.0, 1.0)) if sigma > 0 else 0.0

    def none(reason: str, r1: float = math.nan, lag: float | None = None, peak: float = 0.0,
             sharpness: float = 0.0, confidence: float = 0.0) -> DelayEstimate:
        return DelayEstimate(None, confidence, r1, lag, peak, sharpness, energy, reason)

    if energy <= 0.0:
        return none(f"too little motion: the reference's standard deviation about its trend, "
                    f"{sigma:.3g}, is within the noise floor {noise_floor:g}")
    if not np.std(y) > 0.0:
        return none("the response does not move")
    lags = np.arange(k_lo, k_hi + 1)
    r = _lagged_correlation(x, y, lags, detrend=True)
    i = int(np.argmax(r))
    r1 = float(r[i])
    if not r1 > 0.0:
        return none("the signals are not positively correlated at any lag in "
                    f"[{min_lag_s * 1e3:g}, {max_lag_s * 1e3:g}] ms", r1)
    lag = float((lags[i] + (_parabolic_shift(r[i - 1], r[i], r[i + 1])
                            if 0 < i < r.size - 1 else 0.0)) * dt)
    peak = r1 * r1
    r_min = float(np.min(r[np.isfinite(r)]))
    sharpness = float(np.clip(min(r1 - _rival(r, i), r1 - r_min) / PEAK_MARGIN, 0.0, 1.0))
    confidence = peak * sharpness * energy
    if i == 0 or i == r.size - 1:
        side = "response leads its reference" if i == 0 else "delay is longer than the range"
        return none(f"the correlation peaks at the edge of the lag range ({lag * 1e3:+.0f} ms "
                    f"in [{min_lag_s * 1e3:g}, {max_lag_s * 1e3:g}] ms): the {side}, or the "
                    "signals do not measure the same motion", r1, lag, peak, sharpness)
    if confidence < min_confidence:
        return none(f"no clear correlation peak (confidence {confidence:.2f} < {min_confidence:g}"
                    f": correlation {r1:.2f}, sharpness {sharpness:.2f}, energy {energy:.2f})",
                    r1, lag, peak, sharpness, confidence)
    return DelayEstimate(lag, confidence, r1, lag, peak, sharpness, energy, None)


def _fit_sine(t: np.ndarray, signals: np.ndarray, omega: float) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``a sin(omega t) + b cos(omega t) + c``; returns (amplitudes, phases)."""
    basis = np.stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, signals, rcond=None)
    return np.hypot(coef[0], coef[1]), np.arctan2(coef[1], coef[0])


def sine_phase_delay(reference, response, dt: float, omega: float) -> float:
    """Delay [s] of ``response`` behind ``reference`` at the known frequency ``omega`` [rad/s].

    Each signal is fitted with ``A sin(omega t + phi) + c`` by linear least squares; the delay is
    ``(phi_ref - phi_resp) / omega``, wrapped into ``(-pi / omega, pi / omega]``. Pass whole
    periods (see :func:`whole_periods`) so that other components average out.

    Raises:
        DelayEstimationError: For short, flat or non-finite signals, less than one period, or a
            signal without a component at ``omega``.
    """
    x, y = _signals(reference, response, dt)
    if not omega > 0.0:
        raise DelayEstimationError(f"omega must be positive, got {omega}")
    if x.size * dt * omega < 2.0 * np.pi:
        raise DelayEstimationError(
            f"signals cover less than one period at omega = {omega:g} rad/s: record longer"
        )
    t = np.arange(x.size) * dt
    amplitude, phi = _fit_sine(t, np.stack([x, y], axis=1), omega)
    for name, a, s in (("reference", amplitude[0], x), ("response", amplitude[1], y)):
        if a <= 1e-6 * np.ptp(s):
            raise DelayEstimationError(f"{name} has no component at omega = {omega:g} rad/s")
    difference = phi[0] - phi[1]
    difference = np.pi - np.mod(np.pi - difference, 2.0 * np.pi)  # into (-pi, pi]
    return float(difference / omega)


def whole_periods(
    signal_len: int, dt: float, omega: float, settle_s: float = 0.0, min_periods: int = 5
) -> slice:
    """Slice of the largest whole number of periods at ``omega`` after ``settle_s`` seconds.

    Args:
        signal_len: Number of samples.
        dt: Sample period [s].
        omega: Frequency [rad/s].
        settle_s: Time to skip at the start (transients) [s].
        min_periods: Fewest whole periods accepted.

    Raises:
        DelayEstimationError: If fewer than ``min_periods`` whole periods fit.
    """
    if not (dt > 0.0 and omega > 0.0 and settle_s >= 0.0):
        raise DelayEstimationError("dt and omega must be positive and settle_s non-negative")
    start = math.ceil(settle_s / dt - 1e-9)
    period = 2.0 * np.pi / (omega * dt)  # samples per period, not necessarily an integer
    count = math.floor(max(signal_len - start, 0) / period + 1e-9)
    if count < min_periods:
        raise DelayEstimationError(
            f"only {count} whole periods at omega = {omega:g} rad/s fit after settling "
            f"{settle_s:g} s ({signal_len} samples at dt = {dt:g} s); {min_periods} are needed: "
            "record longer"
        )
    return slice(start, min(start + round(count * period), signal_len))
