"""PD law with velocity feedforward (and its bias and coupling torques), gains from impedance."""

import numpy as np
import pytest

from controller import (
    ParameterError,
    damping_ratio,
    default_eta,
    effective_inertia_from_period,
    gains_from_impedance,
    natural_frequency,
    pd_torque,
    target_velocity,
)

KP = np.array([100.0, 40.0, 200.0])
KD = np.array([10.0, 4.0, 5.0])
LIMIT = np.array([25.0, 88.0, 5.0])


def test_hand_computed_torque():
    # 100 * (0.3 - 0.1) - 10 * 0.2 + 0.5 * 10 * 1.0 = 20 - 2 + 5
    assert np.isclose(pd_torque(0.1, 0.2, 0.3, 1.0, 100.0, 10.0, 0.5, 50.0), 23.0)


def test_zero_torque_on_target():
    q = np.array([0.1, -0.4, 1.2])
    qd = np.array([0.5, -2.0, 0.3])
    # eta = 1: moving exactly with the target needs no correction.
    np.testing.assert_allclose(pd_torque(q, qd, q, qd, KP, KD, 1.0, LIMIT), 0.0)
    # eta = 0: only a joint at rest on the target is left alone, whatever the target velocity.
    np.testing.assert_allclose(pd_torque(q, 0.0 * qd, q, qd, KP, KD, 0.0, LIMIT), 0.0)
    assert np.all(pd_torque(q, qd, q, qd, KP, KD, 0.0, np.inf) * qd < 0)  # damping opposes


def test_eta_zero_is_position_only_pd():
    rng = np.random.default_rng(0)
    q, qd, qt, qdt = rng.normal(size=(4, 3))
    expected = KP * (qt - q) - KD * qd
    np.testing.assert_allclose(pd_torque(q, qd, qt, qdt, KP, KD, 0.0, np.inf), expected)


def test_clipping_per_joint():
    tau = pd_torque(np.zeros(3), np.zeros(3), [10.0, -10.0, 0.001], np.zeros(3), KP, KD, 0.0, LIMIT)
    np.testing.assert_allclose(tau, [25.0, -88.0, 0.2])


def test_batched():
    q = np.zeros((7, 3))
    assert pd_torque(q, q, q + 0.01, q, KP, KD, 0.9, LIMIT).shape == (7, 3)


def test_target_velocity():
    np.testing.assert_allclose(target_velocity([0.3, 0.0], [0.1, 0.2], 0.02), [10.0, -10.0])
    with pytest.raises(ParameterError):
        target_velocity([0.0], [0.0], 0.0)


def test_bias_is_added_before_the_clip():
    # pd = 100 * 0.2 = 20; 20 + 10 = 30 is clipped to 25; 20 - 30 = -10 is not.
    assert np.isclose(pd_torque(0.0, 0.0, 0.2, 0.0, 100.0, 1.0, 0.0, 25.0, bias=10.0), 25.0)
    assert np.isclose(pd_torque(0.0, 0.0, 0.2, 0.0, 100.0, 1.0, 0.0, 25.0, bias=-30.0), -10.0)


def test_coupling_acts_on_the_unclipped_pd_term():
    # Two joints, pd = [100 * 0.5, 40 * 0.1] = [50, 4]: joint 0's PD term alone exceeds its limit
    # of 25, yet the coupling into joint 1 sees all of it: 4 + 0.1 * 50 = 9.
    coupling = np.array([[0.0, 0.2], [0.1, 0.0]])
    tau = pd_torque(np.zeros(2), np.zeros(2), [0.5, 0.1], np.zeros(2), KP[:2], KD[:2], 0.9,
                    LIMIT[:2], coupling=coupling)
    np.testing.assert_allclose(tau, [25.0, 9.0])
    # With a bias too: joint 1 gets 4 + 0.1 * 50 + 2 = 11 (the bias is not coupled).
    tau = pd_torque(np.zeros(2), np.zeros(2), [0.5, 0.1], np.zeros(2), KP[:2], KD[:2], 0.9,
                    LIMIT[:2], bias=[0.0, 2.0], coupling=coupling)
    np.testing.assert_allclose(tau, [25.0, 11.0])


def test_coupling_on_batches_matches_one_robot_at_a_time():
    rng = np.random.default_rng(1)
    q, qd, qt, qdt = rng.normal(size=(4, 5, 3))
    coupling = rng.normal(size=(3, 3))
    batch = pd_torque(q, qd, qt, qdt, KP, KD, 0.9, LIMIT, coupling=coupling)
    single = [pd_torque(*x, KP, KD, 0.9, LIMIT, coupling=coupling)
              for x in zip(q, qd, qt, qdt, strict=True)]
    np.testing.assert_allclose(batch, single)


def test_default_eta():
    names = [
        "left_hip_pitch_joint",
        "left_ankle_pitch_joint",
        "right_ankle_roll_joint",
        "waist_yaw_joint",
        "waist_roll_joint",
        "waist_pitch_joint",
        "left_elbow_joint",
    ]
    np.testing.assert_array_equal(default_eta(names, 0.9), [0.9, 0, 0, 0.9, 0, 0, 0.9])
    with pytest.raises(ParameterError):
        default_eta(names, 1.2)


def test_gains_from_impedance_numbers():
    kp, kd = gains_from_impedance(0.5, 10.0, 1.0)
    assert (kp, kd) == (50.0, 10.0)
    kp, kd = gains_from_impedance(np.array([0.1, 2.0]), 20.0, 0.7)
    np.testing.assert_allclose(kp, [40.0, 800.0])
    np.testing.assert_allclose(kd, [2.8, 56.0])


@pytest.mark.parametrize("m_eff, omega_n, zeta", [(0.05, 10.0, 1.0), (1.7, 6.0, 0.7), (0.3, 25, 2)])
def test_impedance_round_trip(m_eff, omega_n, zeta):
    kp, kd = gains_from_impedance(m_eff, omega_n, zeta)
    assert np.isclose(effective_inertia_from_period(kp, 2 * np.pi / omega_n), m_eff)
    assert np.isclose(natural_frequency(kp, m_eff), omega_n)
    assert np.isclose(damping_ratio(kp, kd, m_eff), zeta)


def test_effective_inertia_from_simulated_oscillation():
    # Undamped joint M q'' = -kp q integrated with leapfrog; period from upward zero crossings.
    m_eff, kp, dt = 0.37, 60.0, 1e-4
    q, v, t, crossings = 0.1, 0.0, 0.0, []
    for _ in range(20000):
        v_half = v - 0.5 * dt * kp * q / m_eff
        q_new = q + dt * v_half
        v = v_half - 0.5 * dt * kp * q_new / m_eff
        if q < 0.0 <= q_new:
            crossings.append(t + dt * (-q) / (q_new - q))
        q, t = q_new, t + dt
    period = np.mean(np.diff(crossings))
    assert np.isclose(effective_inertia_from_period(kp, period), m_eff, rtol=1e-4)


def test_invalid_impedance():
    with pytest.raises(ParameterError):
        gains_from_impedance(0.0, 10.0)
    with pytest.raises(ParameterError):
        gains_from_impedance(1.0, -1.0)
    with pytest.raises(ParameterError):
        effective_inertia_from_period(10.0, 0.0)
