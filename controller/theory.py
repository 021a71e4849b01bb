"""Closed-loop tracking theory of the feedforward PD law (paper Sec. III-B and III-C).

Continuous time. With ``M q'' = kp (q_t - q) - kd q' + eta kd q_t'`` and the gains of
:func:`controller.gains.gains_from_impedance` (``kp = M omega_n^2``, ``kd = 2 zeta M omega_n``)::

    q'' + 2 zeta omega_n q' + omega_n^2 q = omega_n^2 q_t + 2 zeta eta omega_n q_t'

so the transfer function from the target to the joint is::

    H(s) = (omega_n^2 + 2 zeta eta omega_n s) / (s^2 + 2 zeta omega_n s + omega_n^2).

A sine target ``A sin(omega t)`` gives ``A |H(j omega)| sin(omega t + phi)``, ``phi = arg H``,
i.e. a delay ``-phi / omega``. Expanding ``phi`` to first order in ``omega``:
``phi ~ 2 zeta eta omega / omega_n - 2 zeta omega / omega_n``, so the low-frequency delay is
``2 zeta (1 - eta) / omega_n`` (the paper's ``2 (1 - eta) / omega_n`` at ``zeta = 1``).

Discrete targets. The policy samples the target at ``t_k = k T`` and holds it (zero-order hold),
and the feedforward velocity is the backward difference ``(q_k - q_{k-1}) / T``, also held. A
sampled complex exponential ``e^{j omega k T}`` held over each period has, at frequency ``omega``,
the component ``Z(omega) e^{j omega t}`` with ``Z = (1 - e^{-j omega T}) / (j omega T)`` (a delay
of T/2 and a sinc gain); the backward difference multiplies the samples by
``D = (1 - e^{-j omega T}) / T = j omega Z``. Hence the fundamental of the response is::

    H_zoh(omega) = Z (omega_n^2 + 2 zeta eta omega_n D) / (s^2 + 2 zeta omega_n s + omega_n^2),

the position path delayed by T/2 and the velocity path by T. (The hold also creates aliases at
``omega + 2 pi m / T``; they are not part of the fundamental.) Valid for ``omega < pi / T``.

With q̇_t sampled from the operator's stream at the sample itself (``velocity="sampled"``,
`controller.target_rate`) instead of differenced, ``D = j omega``: both paths are held alike and
the response is ``Z H(j omega)``, H's own delay plus exactly T / 2.
"""

from __future__ import annotations

import numpy as np

from controller.errors import ParameterError

__all__ = [
    "amplitude_ratio",
    "closed_loop_response",
    "delay_approx",
    "delay_exact",
    "eta_upper_bound",
    "hold_delay",
    "phase",
    "zoh_delay",
    "zoh_response",
]


def _check(omega_n, zeta) -> None:
    if not np.all(np.asarray(omega_n) > 0.0):
        raise ParameterError(f"omega_n must be positive, got {omega_n}")
    if not np.all(np.asarray(zeta) > 0.0):
        raise ParameterError(f"zeta must be positive, got {zeta}")


def _parts(omega, omega_n, eta, zeta):
    omega = np.asarray(omega, dtype=float)
    _check(omega_n, zeta)
    s = 1j * omega
    numerator = omega_n**2 + 2.0 * zeta * eta * omega_n * s
    denominator = s * s + 2.0 * zeta * omega_n * s + omega_n**2
    return omega, numerator, denominator


def closed_loop_response(omega, omega_n, eta, zeta=1.0) -> np.ndarray:
    """``H(j omega)``, complex, broadcast over the arguments.

    Args:
        omega: Target frequency [rad/s].
        omega_n: Natural frequency [rad/s], positive.
        eta: Feedforward ratio in [0, 1].
        zeta: Damping ratio, positive.
    """
    _, numerator, denominator = _parts(omega, omega_n, eta, zeta)
    return numerator / denominator


def phase(omega, omega_n, eta, zeta=1.0) -> np.ndarray:
    """Phase of ``H(j omega)`` [rad], continuous in omega for omega >= 0.

    Computed as ``arg(numerator) - arg(denominator)`` with atan2: the numerator lies in the right
    half-plane and the denominator in the upper half-plane, so the result never wraps. The
    paper's form with ``arctan(2 (omega/omega_n) / (1 - (omega/omega_n)^2))`` jumps by pi when
    omega crosses omega_n.
    """
    _, numerator, denominator = _parts(omega, omega_n, eta, zeta)
    return np.angle(numerator) - np.angle(denominator)


def amplitude_ratio(omega, omega_n, eta, zeta=1.0) -> np.ndarray:
    """``|H(j omega)|``, the joint amplitude over the target amplitude."""
    return np.abs(closed_loop_response(omega, omega_n, eta, zeta))


def delay_exact(omega, omega_n, eta, zeta=1.0) -> np.ndarray:
    """Tracking delay ``-phase / omega`` [s] of a sine target at ``omega`` [rad/s] > 0."""
    omega = np.asarray(omega, dtype=float)
    if not np.all(omega > 0.0):
        raise ParameterError("omega must be positive for a delay (use delay_approx at 0)")
    return -phase(omega, omega_n, eta, zeta) / omega


def delay_approx(omega_n, eta, zeta=1.0) -> np.ndarray:
    """Low-frequency delay ``2 zeta (1 - eta) / omega_n`` [s] (paper Eq. response latency)."""
    _check(omega_n, zeta)
    return 2.0 * zeta * (1.0 - np.asarray(eta, dtype=float)) / omega_n


def eta_upper_bound(omega_n, policy_period_s, zeta=1.0) -> np.ndarray:
    """Largest feedforward ratio without overshoot within a held period:
    ``1 - omega_n dt / (4 zeta)``.

    From the paper's Sec. III-C: under zero-order hold the target lags by ``qd_t dt / 2`` on
    average, adding ``kp qd_t dt / 2`` to the feedforward ``eta kd qd_t``; requiring the sum to
    stay below ``kd qd_t`` with ``kp / kd = omega_n / (2 zeta)`` (kp = M omega_n², kd = 2 zeta M
    omega_n) gives the bound; the paper states it at zeta = 1, ``1 - omega_n dt / 4``.
    """
    if not np.all(np.asarray(policy_period_s) > 0.0):
        raise ParameterError(f"policy_period_s must be positive, got {policy_period_s}")
    _check(omega_n, zeta)
    zeta = np.asarray(zeta, dtype=float)
    return 1.0 - np.asarray(omega_n, dtype=float) * policy_period_s / (4.0 * zeta)


def _hold_factor(omega: np.ndarray, period_s) -> np.ndarray:
    if not np.all(np.asarray(period_s) > 0.0):
        raise ParameterError(f"period_s must be positive, got {period_s}")
    x = omega * period_s
    # (1 - e^{-jx}) / (jx) = e^{-jx/2} sinc(x / 2); the sinc form is exact at omega = 0.
    return np.exp(-0.5j * x) * np.sinc(x / (2.0 * np.pi))


def _velocity_factor(omega: np.ndarray, z: np.ndarray, velocity: str) -> np.ndarray:
    """D / (j omega): the held q̇_t's samples relative to the exact derivative's."""
    if velocity == "backward":
        return z
    if velocity == "sampled":
        return np.ones_like(z)
    raise ParameterError(f"velocity must be 'backward' or 'sampled', got {velocity!r}")


def zoh_response(omega, omega_n, eta, period_s, zeta=1.0, velocity: str = "backward"
                 ) -> np.ndarray:
    """Fundamental response to a sine target sampled every ``period_s`` [s] and held.

    ``Z (omega_n^2 + 2 zeta eta omega_n D) / (s^2 + 2 zeta omega_n s + omega_n^2)``, with the
    hold ``Z = (1 - e^{-j omega T}) / (j omega T)`` and the backward difference
    ``D = (1 - e^{-j omega T}) / T = j omega Z`` (see the module docstring), complex;
    ``velocity="sampled"``: ``D = j omega``, the target's velocity at each sample.
    """
    omega, _, denominator = _parts(omega, omega_n, eta, zeta)
    z = _hold_factor(omega, period_s)
    d = 1j * omega * _velocity_factor(omega, z, velocity)
    return z * (omega_n**2 + 2.0 * zeta * eta * omega_n * d) / denominator


def zoh_delay(omega, omega_n, eta, period_s, zeta=1.0, velocity: str = "backward"
              ) -> np.ndarray:
    """Delay [s] of the held scheme at ``0 < omega < pi / period_s``, q̇_t the backward
    difference (``velocity="backward"``) or sampled from the stream (``"sampled"``).

    The hold's phase ``-omega T / 2`` is added in closed form so the result does not wrap.
    """
    omega, _, denominator = _parts(omega, omega_n, eta, zeta)
    if not np.all(omega > 0.0):
        raise ParameterError("omega must be positive for a delay")
    z = _hold_factor(omega, period_s)
    d = 1j * omega * _velocity_factor(omega, z, velocity)
    numerator = omega_n**2 + 2.0 * zeta * eta * omega_n * d
    angle = -0.5 * omega * period_s + np.angle(numerator) - np.angle(denominator)
    return -angle / omega


def hold_delay(omega, omega_n, eta, period_s, zeta=1.0) -> np.ndarray:
    """Extra delay [s] of the held, backward-difference scheme over ``H(s)``.

    ``zoh_delay - delay_exact``. It is exactly ``T / 2`` (the hold) for ``eta = 0``, and close to
    ``T / 2`` at low frequency for any eta: the backward difference delays the velocity path by
    another ``T / 2``, but a delay on that path changes the phase only at second order in omega.
    It tends to ``T`` where the velocity path dominates, ``omega >> omega_n / (2 zeta eta)``.
    """
    return zoh_delay(omega, omega_n, eta, period_s, zeta) - delay_exact(omega, omega_n, eta, zeta)
