"""Stream-rate target velocities, the J⁺ solve, the constant-velocity predictor and the hold
theory with a sampled q̇_t, each against an analytic expectation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.errors import ParameterError, ShapeError
from controller.prediction import predict_links, prediction_lead
from controller.quaternion import quat_angle_between, quat_from_rotvec, quat_mul
from controller.target_rate import joint_rates, link_rates, polynomial_rate
from controller.theory import delay_exact, zoh_delay

STREAM_HZ, POLICY_HZ = 120.0, 50.0


def test_polynomial_rate_is_exact_for_a_quadratic_on_uneven_times():
    t = np.array([0.0, 0.007, 0.019])
    values = 0.3 + 2.0 * t - 5.0 * t**2  # d/dt = 2 - 10 t
    assert polynomial_rate(t, values) == pytest.approx(2.0 - 10.0 * t[-1], abs=1e-10)
    # Degree 1 through two samples is the plain difference.
    assert polynomial_rate(t[:2], values[:2], degree=1) == pytest.approx(
        (values[1] - values[0]) / t[1])


def test_polynomial_rate_refuses_bad_input():
    with pytest.raises(ShapeError):
        polynomial_rate([0.0], [1.0])
    with pytest.raises(ParameterError):
        polynomial_rate([0.0, 0.0, 1.0], [1.0, 2.0, 3.0])


def test_stream_rate_velocity_beats_the_backward_difference_of_held_targets_on_a_sine():
    """q(t) = A sin(ω t) streamed at 120 Hz and sampled by a 50 Hz policy tick.

    Backward difference (the loop's default): (q(t_k) − q(t_{k−1})) / T at the newest samples of
    consecutive ticks; its error against q̇(t_k) is at least the lag's, ≈ A ω² T / 2 in
    amplitude. Stream rate: a quadratic through the last three stream samples, whose error is
    the three-point formula's A ω³ Δ² / 3 at most (Δ = 1 / 120 s), to leading order.
    """
    amplitude, omega = 0.2, math.pi
    period, spacing = 1.0 / POLICY_HZ, 1.0 / STREAM_HZ
    ticks = np.arange(10, 500) * period
    newest = np.floor(ticks * STREAM_HZ + 1e-9) / STREAM_HZ  # the newest sample at each tick
    exact = amplitude * omega * np.cos(omega * newest)
    q = amplitude * np.sin(omega * newest)
    backward = np.diff(q) / period
    stream = np.array([polynomial_rate(t - np.array([2, 1, 0]) * spacing,
                                       amplitude * np.sin(omega * (t - np.array([2, 1, 0])
                                                                   * spacing)))
                       for t in newest])
    bound = amplitude * omega**3 * spacing**2 / 3.0
    assert np.max(np.abs(stream - exact)) <= 1.01 * bound
    lag_error = amplitude * omega**2 * period / 2.0
    backward_rms = np.sqrt(np.mean((backward - exact[1:]) ** 2))
    assert backward_rms >= 0.5 * lag_error / math.sqrt(2.0)
    assert np.sqrt(np.mean((stream - exact) ** 2)) < 0.01 * backward_rms


def test_link_rates_recover_constant_linear_and_angular_velocity():
    v = np.array([[0.3, -0.1, 0.2], [0.0, 0.5, 0.0]])
    w = np.array([[0.0, 0.0, 1.5], [0.4, -0.2, 0.9]])
    q0 = quat_from_rotvec(np.array([[0.1, 0.2, 0.3], [-0.5, 0.0, 0.2]]))
    t = np.array([-2, -1, 0]) / STREAM_HZ
    positions = np.stack([np.array([[0, 0, 1.0], [1, 0, 0]]) + v * s for s in t])
    quats = np.stack([quat_mul(quat_from_rotvec(w * s), q0) for s in t])
    linear, angular = link_rates(t, positions, quats)
    np.testing.assert_allclose(linear, v, atol=1e-9)
    np.testing.assert_allclose(angular, w, atol=1e-9)


def test_joint_rates_invert_a_full_rank_jacobian_and_weights_drop_a_task():
    rng = np.random.default_rng(3)
    jac = rng.normal(size=(2, 6, 8))  # 12 rows, 8 unknowns: full column rank
    qd = rng.normal(size=8)
    twist = np.einsum("kij,j->ki", jac, qd)
    np.testing.assert_allclose(joint_rates(jac, twist[:, :3], twist[:, 3:], np.ones((2, 2)),
                                           damping=0.0), qd, atol=1e-9)
    # A task with zero weight says nothing: a wrong twist there changes nothing.
    jac1 = rng.normal(size=(2, 6, 6))
    qd1 = rng.normal(size=6)
    twist1 = np.einsum("kij,j->ki", jac1, qd1)
    twist1[1] += 10.0
    np.testing.assert_allclose(joint_rates(jac1, twist1[:, :3], twist1[:, 3:],
                                           np.array([[1.0, 1.0], [0.0, 0.0]]), damping=0.0),
                               qd1, atol=1e-8)


def test_predictor_recovers_a_constant_velocity_target_exactly():
    """Samples of a link moving at constant v and ω, up to t0: the fitted velocities and the
    predictor give the pose at t0 + h itself."""
    v, w = np.array([[0.4, 0.1, -0.3]]), np.array([[0.2, -1.0, 0.5]])
    p0, q0 = np.array([[0.3, -0.2, 1.1]]), quat_from_rotvec(np.array([[0.3, 0.0, -0.4]]))
    t = np.arange(-3, 1) / STREAM_HZ
    positions = np.stack([p0 + v * s for s in t])
    quats = np.stack([quat_mul(quat_from_rotvec(w * s), q0) for s in t])
    for h in (0.0, 0.02, 0.06):
        p, q = predict_links(positions[-1], quats[-1], *link_rates(t, positions, quats), h)
        np.testing.assert_allclose(p, p0 + v * h, atol=1e-9)
        assert quat_angle_between(q, quat_mul(quat_from_rotvec(w * h), q0))[0] < 1e-8


def test_predictor_leads_a_sine_by_atan_omega_h_over_omega():
    """x + h ẋ of A sin(ω t) is A √(1 + (ω h)²) sin(ω t + atan(ω h)): measured by projecting
    the predicted series on sin and cos."""
    omega, h = 2.0 * math.pi * 0.8, 0.04
    t = np.arange(0, 5.0, 1.0 / STREAM_HZ)  # four whole periods
    x, xd = np.sin(omega * t), omega * np.cos(omega * t)
    predicted = np.array([predict_links(np.array([[a, 0, 0]]), np.array([[1.0, 0, 0, 0]]),
                                        np.array([[b, 0, 0]]), np.zeros((1, 3)), h)[0][0, 0]
                          for a, b in zip(x, xd, strict=True)])
    s, c = (2 / len(t)) * predicted @ np.sin(omega * t), (2 / len(t)) * predicted @ np.cos(
        omega * t)
    assert math.atan2(c, s) / omega == pytest.approx(float(prediction_lead(omega, h)), rel=1e-3)
    assert math.hypot(s, c) == pytest.approx(math.sqrt(1 + (omega * h) ** 2), rel=1e-3)
    assert float(prediction_lead(omega, h)) < h  # atan(x) < x


def test_predictor_refuses_a_negative_horizon():
    with pytest.raises(ParameterError):
        predict_links(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.zeros((1, 3)),
                      np.zeros((1, 3)), -0.01)


@pytest.mark.parametrize("hz", [50.0, 100.0, 200.0])
def test_sampled_velocity_hold_is_h_s_plus_half_a_period(hz):
    """With q̇_t sampled rather than differenced, both paths are held alike: Z H(jω), whose
    delay is H's own plus exactly T / 2 (controller/theory.py); less than the backward
    difference's for η > 0."""
    omega, period = math.pi, 1.0 / hz
    sampled = float(zoh_delay(omega, 10.0, 0.9, period, velocity="sampled"))
    assert sampled == pytest.approx(float(delay_exact(omega, 10.0, 0.9)) + period / 2, abs=1e-12)
    assert sampled < float(zoh_delay(omega, 10.0, 0.9, period))
    with pytest.raises(ParameterError):
        zoh_delay(omega, 10.0, 0.9, period, velocity="forward")
