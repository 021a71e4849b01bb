"""PD gains from a target impedance (paper Sec. III-A, Eq. pd_from_impedance).

A joint with effective inertia ``M`` under ``tau = kp (q_t - q) - kd qd`` behaves as
``M q'' + kd q' + kp q = kp q_t``: natural frequency ``omega_n = sqrt(kp / M)`` and damping ratio
``zeta = kd / (2 sqrt(kp M))``. The impedance calibration measures ``M`` from the undamped
oscillation period ``P`` at a known ``kp``: ``omega_n = 2 pi / P``, hence ``M = kp P^2 / (2 pi)^2``.
"""

from __future__ import annotations

import numpy as np

from controller.errors import ParameterError

__all__ = [
    "damping_ratio",
    "effective_inertia_from_period",
    "gains_from_impedance",
    "natural_frequency",
]


def _positive(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not np.all(arr > 0.0):
        raise ParameterError(f"{name} must be positive (and finite), got {value}")
    return arr


def gains_from_impedance(m_eff, omega_n, zeta=1.0) -> tuple[np.ndarray, np.ndarray]:
    """``kp = M omega_n^2`` and ``kd = 2 zeta M omega_n``.

    Args:
        m_eff: Effective inertia per joint [kg m^2], positive, shape (n,) or scalar.
        omega_n: Target natural frequency [rad/s], positive, broadcastable.
        zeta: Target damping ratio, non-negative (1 = critical), broadcastable.

    Returns:
        ``(kp, kd)`` in [N m/rad] and [N m s/rad].
    """
    m_eff = _positive("m_eff", m_eff)
    omega_n = _positive("omega_n", omega_n)
    zeta = np.asarray(zeta, dtype=float)
    if not np.all(zeta >= 0.0):
        raise ParameterError(f"zeta must be non-negative, got {zeta}")
    return m_eff * omega_n**2, 2.0 * zeta * m_eff * omega_n


def effective_inertia_from_period(kp, period_s) -> np.ndarray:
    """``M_eff = kp P^2 / (2 pi)^2`` from the undamped oscillation period ``P`` [s] at ``kp``."""
    return _positive("kp", kp) * _positive("period_s", period_s) ** 2 / (2.0 * np.pi) ** 2


def natural_frequency(kp, m_eff) -> np.ndarray:
    """``omega_n = sqrt(kp / M)`` [rad/s]."""
    return np.sqrt(_positive("kp", kp) / _positive("m_eff", m_eff))


def damping_ratio(kp, kd, m_eff) -> np.ndarray:
    """``zeta = kd / (2 sqrt(kp M))``."""
    return np.asarray(kd, dtype=float) / (2.0 * np.sqrt(_positive("kp", kp) * m_eff))
