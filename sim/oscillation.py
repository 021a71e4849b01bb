"""The dominant damped oscillation in a sampled free response (matrix-pencil fit).

The impedance calibration needs the period of a joint's free oscillation while its neighbours
yield under their own PD. That oscillation is a damped mode of the coupled system, often strongly
damped (the neighbours' damping drains it) and overlaid with the neighbours' own decaying modes,
so zero crossings of the raw signal are biased by a few percent. A free response of a linear
system is a sum of damped exponentials ``x[k] = sum_i b_i z_i^k``; the matrix-pencil method
recovers the poles ``z_i`` from the samples alone (Hua & Sarkar, 1990), and the oscillation is
the complex pole pair that carries the most signal energy. Its damped frequency ``omega_d`` gives
the period ``2 pi / omega_d``, exactly what zero crossings would give for a lone damped mode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.errors import SimError

MIN_SAMPLES = 12
# Columns of the Hankel matrix. More than the model order is enough for noise-free simulation
# data, and OpenBLAS runs LAPACK on wider matrices multi-threaded, which is 20-50x slower on a
# busy 2-core machine than doing it on one thread.
MAX_PENCIL = 30


@dataclass(frozen=True)
class DampedMode:
    """One damped oscillation ``a e^{-decay t} cos(omega_d t + phase)``.

    Attributes:
        omega_d: Damped angular frequency in [rad/s].
        decay_rate: Exponential decay rate in [1/s] (negative if it grows).
        amplitude: Initial amplitude ``a`` in the signal's unit.
    """

    omega_d: float
    decay_rate: float
    amplitude: float

    @property
    def period_s(self) -> float:
        """Time between two crossings in the same direction, [s]."""
        return 2.0 * np.pi / self.omega_d

    @property
    def damping_ratio(self) -> float:
        """``decay_rate / |s|`` of the pole ``s = -decay_rate + j omega_d``."""
        return self.decay_rate / float(np.hypot(self.decay_rate, self.omega_d))


def signal_poles(x: np.ndarray, dt: float, max_order: int = 24,
                 rtol: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time poles and complex amplitudes of ``x[k] ~ sum_i b_i exp(s_i k dt)``.

    Args:
        x: (N,) samples of a free response (a few hundred at most keeps LAPACK fast).
        dt: Sample period in [s].
        max_order: Most exponentials fitted.
        rtol: Singular values below ``rtol`` times the largest are treated as noise.

    Returns:
        ``s`` (r,) complex poles in [1/s] and ``b`` (r,) complex amplitudes.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < MIN_SAMPLES or not np.all(np.isfinite(x)):
        raise SimError(f"a mode fit needs at least {MIN_SAMPLES} finite samples, got {x.shape}")
    pencil = min(x.size // 3, max(MAX_PENCIL, max_order + 2))
    hankel = np.lib.stride_tricks.sliding_window_view(x, pencil + 1)
    _, singular, vt = np.linalg.svd(hankel, full_matrices=False)
    if singular[0] == 0.0:
        raise SimError("the signal is identically zero: nothing oscillated")
    order = min(max_order, int(np.count_nonzero(singular > rtol * singular[0])))
    basis = vt[:order].T
    z = np.linalg.eigvals(np.linalg.pinv(basis[:-1]) @ basis[1:]).astype(complex)
    vandermonde = z[None, :] ** np.arange(x.size)[:, None]
    b, *_ = np.linalg.lstsq(vandermonde, x.astype(complex), rcond=None)
    return np.log(z) / dt, b


def dominant_mode(x: np.ndarray, dt: float, max_damping_ratio: float = 0.85,
                  **kwargs) -> DampedMode:
    """The oscillating pole pair with the most energy in the observed window.

    A component ``b e^{s t}`` contributes ``|b|^2 (1 - e^{-2 sigma T}) / (2 sigma)`` over the
    window ``T``. Real poles (offsets, overdamped neighbours) are skipped, and so are pairs
    damped beyond `max_damping_ratio`: a critically damped neighbour has a double real pole,
    which the fit may split into a pair with a tiny imaginary part.

    Args:
        x: (N,) samples of a free response, e.g. a joint's deviation from its target.
        dt: Sample period in [s]; frequencies must stay below pi / dt.
        max_damping_ratio: Most damping ratio of a pole pair that counts as an oscillation.
        **kwargs: Passed to `signal_poles`.

    Raises:
        SimError: If no oscillating component is found.
    """
    s, b = signal_poles(x, dt, **kwargs)
    window = len(x) * dt
    sigma = -s.real
    oscillating = ((s.imag > 2.0 * np.pi / (4.0 * window))  # a quarter period in view
                   & (sigma < max_damping_ratio * np.abs(s)))
    if not np.any(oscillating):
        raise SimError("no oscillation found in the signal (overdamped, or the window is "
                       "shorter than a quarter period)")
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        energy = np.where(np.abs(sigma) * window > 1e-9,
                          -np.expm1(-2.0 * sigma * window) / (2.0 * sigma), window)
    energy = np.abs(b) ** 2 * np.nan_to_num(energy, nan=0.0, posinf=0.0)
    candidates = np.flatnonzero(oscillating)
    best = candidates[np.argmax(energy[candidates])]
    # A real signal has conjugate pairs; the amplitude of the cosine is twice |b|.
    return DampedMode(omega_d=float(s[best].imag), decay_rate=float(sigma[best]),
                      amplitude=float(2.0 * np.abs(b[best])))
