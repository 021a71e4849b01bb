"""Delay between two sampled signals: cross-correlation lag and single-frequency phase.

The paper measures latency from motion itself: the lag that best aligns an operator trajectory
with the robot's (Sec. VI-D). :func:`estimate_delay` does that for arbitrary signals;
:func:`sine_phase_delay` is the sharper tool when the excitation is a sine of known frequency.
"""

from __future__ import annotations

import math

import numpy as np

from controller.errors import DelayEstimationError

__all__ = ["estimate_delay", "sine_phase_delay", "whole_periods"]

MIN_SAMPLES = 16


def _signals(reference, response, dt: float) -> tuple[np.ndarray, np.ndarray]:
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
    for name, s in (("reference", x), ("response", y)):
        if np.ptp(s) <= 1e-12 * max(1.0, float(np.max(np.abs(s)))):
            raise DelayEstimationError(
                f"{name} signal is flat: a delay needs motion in both signals"
            )
    return x, y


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
    x = x - x.mean()
    y = y - y.mean()

    nfft = 1 << (n + k - 1).bit_length()  # no circular wrap-around for lags up to k
    cross = np.fft.irfft(np.conj(np.fft.rfft(x, nfft)) * np.fft.rfft(y, nfft), nfft)
    lags = np.arange(-k, k + 1)
    sxy = np.concatenate([cross[nfft - k :], cross[: k + 1]])

    def cumulative(v: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(v)])

    cx, cxx, cy, cyy = cumulative(x), cumulative(x * x), cumulative(y), cumulative(y * y)
    x0, x1 = np.maximum(0, -lags), n - np.maximum(0, lags)  # overlap: x[x0:x1], y[y0:y1]
    y0, y1 = np.maximum(0, lags), n + np.minimum(0, lags)
    count = x1 - x0
    sx, sy = cx[x1] - cx[x0], cy[y1] - cy[y0]
    var_x = cxx[x1] - cxx[x0] - sx * sx / count
    var_y = cyy[y1] - cyy[y0] - sy * sy / count
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (sxy - sx * sy / count) / np.sqrt(var_x * var_y)
    r = np.where(np.isfinite(r), r, -np.inf)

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
    before, peak, after = r[i - 1], r[i], r[i + 1]
    curvature = before - 2.0 * peak + after
    # A neighbour without a correlation (a flat overlap) leaves the integer peak as it is.
    finite = np.isfinite(before) and np.isfinite(after)
    shift = 0.5 * (before - after) / curvature if finite and curvature < 0.0 else 0.0
    return float((lags[i] + shift) * dt)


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
