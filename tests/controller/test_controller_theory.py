"""Closed-loop theory against direct simulation of the joint ODE (RK4, no scipy).

The simulated joint is M q'' = kp (q_t - q) - kd q' + eta kd q_t' with kp = M w^2 and
kd = 2 zeta M w written out here; the delay is read from a least-squares fit of the response's
sine at the excitation frequency over whole periods after the transient.
"""

import numpy as np
import pytest

from controller import (
    ParameterError,
    amplitude_ratio,
    closed_loop_response,
    delay_approx,
    delay_exact,
    eta_upper_bound,
    hold_delay,
    phase,
    zoh_delay,
    zoh_response,
)

# (omega_n, eta, zeta) cases, simulated side by side as arrays.
CASES = np.array([[10.0, 0.0, 1.0], [10.0, 0.9, 1.0], [6.0, 0.5, 1.0], [20.0, 0.7, 0.7]])
OMEGA = np.pi  # period 2 s: a whole number of 20 ms policy periods
M = 0.4


def fitted_delay(t, y, omega):
    basis = np.stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)], axis=1)
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return -np.arctan2(b, a) / omega  # y ~ sin(omega t + phi), delay = -phi / omega


def simulate(target, target_velocity, duration, h=1e-3):
    """RK4 on (q, q') for all CASES; target functions take (t, step index)."""
    w, eta, zeta = CASES.T
    kp, kd = M * w**2, 2 * zeta * M * w
    n = int(round(duration / h))
    q, v = np.zeros(len(CASES)), np.zeros(len(CASES))
    out = np.empty((n, len(CASES)))
    for i in range(n):
        t = i * h

        def accel(tt, qq, vv, i=i):
            return (kp * (target(tt, i) - qq) - kd * vv + eta * kd * target_velocity(tt, i)) / M

        k1q, k1v = v, accel(t, q, v)
        k2q, k2v = v + 0.5 * h * k1v, accel(t + 0.5 * h, q + 0.5 * h * k1q, v + 0.5 * h * k1v)
        k3q, k3v = v + 0.5 * h * k2v, accel(t + 0.5 * h, q + 0.5 * h * k2q, v + 0.5 * h * k2v)
        k4q, k4v = v + h * k3v, accel(t + h, q + h * k3q, v + h * k3v)
        q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        out[i] = q
    t = (np.arange(n) + 1) * h
    return t, out


def fit_after_settling(t, out, settle_s=2.0):
    keep = t > settle_s + 1e-9
    return np.array([fitted_delay(t[keep], out[keep, j], OMEGA) for j in range(len(CASES))])


def test_paper_numbers():
    assert np.isclose(delay_exact(3.14, 10.0, 0.0), 0.194, atol=5e-4)
    assert np.isclose(delay_exact(3.14, 10.0, 0.9), 0.030, atol=5e-4)
    assert np.isclose(delay_approx(10.0, 0.9), 0.02)
    assert np.isclose(delay_approx(10.0, 0.9, zeta=0.5), 0.01)
    assert np.isclose(eta_upper_bound(10.0, 0.02), 0.95)
    assert np.isclose(eta_upper_bound(10.0, 0.005), 0.9875)


@pytest.mark.parametrize("zeta", [0.3, 0.5, 1.0, 2.0, 3.0])
def test_the_eta_bound_is_where_the_held_torques_reach_kd_qd(zeta):
    # The paper's Sec. III-C condition, evaluated with the gains themselves rather than the
    # closed form: kp qd dt / 2 + eta kd qd <= kd qd with kp = M w², kd = 2 zeta M w.
    m, omega_n, dt, qd = 0.7, 10.0, 0.02, 1.0
    kp, kd = m * omega_n**2, 2 * zeta * m * omega_n
    bound = float(eta_upper_bound(omega_n, dt, zeta))
    assert np.isclose(kp * qd * dt / 2 + bound * kd * qd, kd * qd)
    assert kp * qd * dt / 2 + (bound + 1e-3) * kd * qd > kd * qd
    if zeta == 0.5:
        assert np.isclose(bound, 0.90)  # the case: 0.95 was allowed before


def test_unit_dc_gain_and_magnitudes():
    for eta in (0.0, 0.5, 1.0):
        assert np.isclose(closed_loop_response(0.0, 10.0, eta), 1.0)
        assert np.isclose(zoh_response(0.0, 10.0, eta, 0.02), 1.0)
    # At omega = omega_n, zeta = 1, eta = 0: |w^2 / (2 j w^2)| = 1/2.
    assert np.isclose(amplitude_ratio(10.0, 10.0, 0.0), 0.5)


def test_continuous_delay_matches_simulation():
    w, eta, zeta = CASES.T
    t, out = simulate(
        lambda tt, i: np.sin(OMEGA * tt), lambda tt, i: OMEGA * np.cos(OMEGA * tt), duration=8.0
    )
    np.testing.assert_allclose(
        fit_after_settling(t, out), delay_exact(OMEGA, w, eta, zeta), atol=2e-5
    )


def test_held_targets_match_zoh_prediction():
    period = 0.02
    w, eta, zeta = CASES.T
    steps = int(round(period / 1e-3))

    def held(tt, i):
        k = i // steps  # the policy tick whose target is being held
        return np.sin(OMEGA * k * period)

    def held_velocity(tt, i):
        k = i // steps
        return (np.sin(OMEGA * k * period) - np.sin(OMEGA * (k - 1) * period)) / period

    t, out = simulate(held, held_velocity, duration=8.0)
    measured = fit_after_settling(t, out)
    predicted = zoh_delay(OMEGA, w, eta, period, zeta)
    np.testing.assert_allclose(measured, predicted, atol=1e-4)
    # The hold is what the test sees: the continuous theory is off by about T/2.
    assert np.all(measured - delay_exact(OMEGA, w, eta, zeta) > 0.008)


def test_small_frequency_limit_is_the_approximation():
    for w, eta, zeta in CASES:
        assert np.isclose(
            delay_exact(1e-4, w, eta, zeta), delay_approx(w, eta, zeta), rtol=1e-5, atol=1e-9
        )


def test_phase_is_continuous_and_matches_paper_form_below_omega_n():
    w, eta = 10.0, 0.6
    omega = np.linspace(0.1, 30.0, 400)
    ratio = omega / w
    paper = np.arctan(2 * eta * ratio) - np.arctan(2 * ratio / (1 - ratio**2))
    ours = phase(omega, w, eta)
    below = omega < w
    np.testing.assert_allclose(ours[below], paper[below], atol=1e-12)
    # Above omega_n the paper's arctan wraps by pi; ours does not jump.
    np.testing.assert_allclose(ours[~below], paper[~below] - np.pi, atol=1e-12)
    assert np.max(np.abs(np.diff(ours))) < 0.05


def test_hold_delay():
    # eta = 0: only the hold acts, exactly T/2 at every frequency.
    np.testing.assert_allclose(hold_delay(np.array([0.5, 3.0, 20.0]), 10.0, 0.0, 0.02), 0.01)
    # Low frequency: about T/2 whatever eta; velocity-dominated: towards T.
    assert np.isclose(hold_delay(0.01, 10.0, 0.9, 0.02), 0.01, atol=1e-5)
    assert 0.012 < hold_delay(100.0, 2.0, 1.0, 0.02) <= 0.02


def test_invalid_parameters():
    with pytest.raises(ParameterError):
        delay_exact(0.0, 10.0, 0.5)
    with pytest.raises(ParameterError):
        closed_loop_response(1.0, -1.0, 0.5)
    with pytest.raises(ParameterError):
        eta_upper_bound(10.0, 0.0)
