"""Whole-body impedance calibration (issue 3, paper Sec. III-A) on models with known answers.

Expected values are computed independently of MuJoCo: the single hinge's inertia about its axis
from the parallel-axis theorem, and the two-hinge arm's coupled mode from its analytic mass
matrix and the known PD gains (the eigenvalues of the linearised closed loop).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.impedance import (
    ImpedanceCalibrationCfg,
    calibrate_impedance,
    distal_to_proximal,
    kp_factors,
)
from sim.oscillation import dominant_mode
from sim.pd_rollout import PDRollout, pd_servo_spec

OMEGA_N = 10.0

SINGLE_HINGE = """
<mujoco model="single_hinge">
  <option timestep="0.001"/>
  <worldbody>
    <body name="link" pos="0 0 1">
      <joint name="hinge" type="hinge" axis="0 1 0" armature="0.02"/>
      <inertial pos="0.2 0 0" mass="2.0" diaginertia="0.01 0.03 0.03"/>
    </body>
  </worldbody>
  <actuator><motor name="hinge" joint="hinge" ctrlrange="-50 50"/></actuator>
  <keyframe><key name="pose" qpos="0.4"/></keyframe>
</mujoco>
"""

# A planar two-link arm about parallel y axes (gravity acts on it and is compensated).
M1, C1, L1, I1, A1 = 1.0, 0.15, 0.30, 0.010, 0.010  # kg, m, m, kg m^2 (about y), armature
M2, C2, I2, A2 = 0.5, 0.12, 0.005, 0.005
ELBOW_BEND = 1.0  # rad
ELBOW_KP, ELBOW_KD = 0.15, 0.14  # the neighbour's known PD: N m/rad, N m s/rad
TWO_HINGE = f"""
<mujoco model="two_hinge">
  <option timestep="0.001"/>
  <worldbody>
    <body name="upper" pos="0 0 1">
      <joint name="shoulder" type="hinge" axis="0 1 0" armature="{A1}"/>
      <inertial pos="{C1} 0 0" mass="{M1}" diaginertia="0.002 {I1} {I1}"/>
      <body name="lower" pos="{L1} 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" armature="{A2}"/>
        <inertial pos="{C2} 0 0" mass="{M2}" diaginertia="0.001 {I2} {I2}"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" ctrlrange="-50 50"/>
    <motor name="elbow" joint="elbow" ctrlrange="-50 50"/>
  </actuator>
  <keyframe><key name="pose" qpos="0.3 {ELBOW_BEND}"/></keyframe>
</mujoco>
"""


@pytest.fixture(scope="module")
def fixed_g1_rollout():
    with PDRollout.g1() as rollout:
        yield rollout


def pd_rollout(xml: str) -> PDRollout:
    return PDRollout(pd_servo_spec(mujoco.MjSpec.from_string(xml)).compile(), keyframe="pose")


def two_link_mass_matrix() -> np.ndarray:
    """The planar double pendulum's joint-space inertia, armature on the diagonal."""
    cos = np.cos(ELBOW_BEND)
    m11 = I1 + M1 * C1**2 + I2 + M2 * (L1**2 + C2**2 + 2 * L1 * C2 * cos) + A1
    m12 = I2 + M2 * (C2**2 + L1 * C2 * cos)
    m22 = I2 + M2 * C2**2 + A2
    return np.array([[m11, m12], [m12, m22]])


def coupled_mode_inertia(shoulder_kp: float) -> float:
    """kp / omega_d^2 of the shoulder's oscillation with kd = 0 and the elbow under its PD.

    The linearised closed loop M q'' + C q' + K q = 0 (gravity compensated, so no gravity
    stiffness; at rest there are no velocity-product terms) with K = diag(kp, ELBOW_KP) and
    C = diag(0, ELBOW_KD) has one lightly damped pole pair s = -sigma +- j omega_d here (the
    elbow's own mode is overdamped). Its period 2 pi / omega_d is what the calibration times,
    so the inertia it reports is kp / omega_d^2.
    """
    mass = two_link_mass_matrix()
    stiffness, damping = np.diag([shoulder_kp, ELBOW_KP]), np.diag([0.0, ELBOW_KD])
    system = np.block([[np.zeros((2, 2)), np.eye(2)],
                       [-np.linalg.solve(mass, stiffness), -np.linalg.solve(mass, damping)]])
    poles = np.linalg.eigvals(system)
    oscillating = poles[(poles.imag > 1e-9) & (-poles.real < 0.5 * np.abs(poles))]
    assert len(oscillating) == 1, poles  # the design keeps the mode unambiguous
    return shoulder_kp / oscillating[0].imag ** 2


def test_single_hinge_recovers_its_inertia_about_the_axis():
    # Parallel-axis theorem: I_yy + m d^2 + armature.
    expected = 0.03 + 2.0 * 0.2**2 + 0.02
    with pd_rollout(SINGLE_HINGE) as rollout:
        result = calibrate_impedance(ImpedanceCalibrationCfg(omega_n=OMEGA_N, seed=1),
                                     rollout=rollout)
    assert result.converged
    assert result.m_eff[0] == pytest.approx(expected, rel=0.05)
    assert result.kp[0] == pytest.approx(result.m_eff[0] * OMEGA_N**2)
    assert result.kd[0] == pytest.approx(2.0 * result.m_eff[0] * OMEGA_N)


def test_two_hinge_recovers_the_coupled_mode_not_the_diagonal():
    mass = two_link_mass_matrix()
    with pd_rollout(TWO_HINGE) as rollout:
        # Cross-check of the analytic mass matrix against MuJoCo's diagonal.
        np.testing.assert_allclose(rollout.mass_matrix_diagonal(), np.diag(mass), rtol=1e-9)
        cfg = ImpedanceCalibrationCfg(omega_n=OMEGA_N, joints=("shoulder",), seed=2)
        initial = (np.array([5.0, ELBOW_KP]), np.array([1.0, ELBOW_KD]))
        result = calibrate_impedance(cfg, rollout=rollout, initial_gains=initial)
    assert result.converged
    shoulder = result.joint("shoulder")
    elbow = result.joint("elbow")
    assert (result.kp[elbow], result.kd[elbow]) == (ELBOW_KP, ELBOW_KD)  # not calibrated
    # Every rollout's inertia against the analytic mode at its own kp^(e), then the mean.
    expected = np.array([coupled_mode_inertia(k) for k in result.samples_kp[shoulder]])
    np.testing.assert_allclose(result.samples_m_eff[shoulder], expected, rtol=0.03)
    m_eff = result.m_eff[shoulder]
    assert m_eff == pytest.approx(expected.mean(), rel=0.03)
    # At the fixed point the gains come from the mean, and the mode at that kp agrees too.
    assert result.kp[shoulder] == pytest.approx(m_eff * OMEGA_N**2)
    assert coupled_mode_inertia(result.kp[shoulder]) == pytest.approx(m_eff, rel=0.03)
    # Reading the mass-matrix diagonal instead fails the same check.
    assert abs(mass[0, 0] / expected.mean() - 1.0) > 0.03


def test_calibration_order_is_distal_to_proximal(fixed_g1_rollout):
    model = fixed_g1_rollout.model
    order = distal_to_proximal(model, fixed_g1_rollout.joint_names)
    assert sorted(order) == sorted(fixed_g1_rollout.joint_names)
    position = {name: k for k, name in enumerate(order)}
    for name in order:
        body = model.jnt_bodyid[model.joint(name).id]
        # Every joint further out on the same chain comes first.
        for other in order:
            other_body = model.jnt_bodyid[model.joint(other).id]
            ancestor = other_body
            while ancestor > 0 and ancestor != body:
                ancestor = model.body_parentid[ancestor]
            if other != name and ancestor == body:
                assert position[other] < position[name], (other, name)
    arm = [position[f"left_{j}_joint"] for j in ("wrist_yaw", "wrist_pitch", "wrist_roll",
                                                 "elbow", "shoulder_yaw", "shoulder_roll",
                                                 "shoulder_pitch")]
    assert arm == sorted(arm)
    assert order[-1] == "waist_yaw_joint"


def test_kp_factors_are_stratified_uniform_draws():
    factors = kp_factors(seed=0, joint_index=3, environments=8)
    assert np.all((factors >= 0.5) & (factors <= 1.5))
    # One draw per interval [0.5 + k/8, 0.5 + (k+1)/8).
    np.testing.assert_array_equal(np.floor((np.sort(factors) - 0.5) * 8), np.arange(8))
    assert not np.array_equal(factors, kp_factors(seed=1, joint_index=3, environments=8))


def test_mode_fit_finds_a_damped_oscillation_under_a_decaying_neighbour():
    # A damped cosine plus a critically damped (double real pole) term of similar size; zero
    # crossings of the sum are shifted, the pole fit is not.
    dt = 0.01
    t = np.arange(150) * dt
    omega_d, sigma = 7.3, 2.1
    x = 0.05 * np.exp(-sigma * t) * np.cos(omega_d * t + 0.3) + 0.04 * (1 + 10 * t) * np.exp(
        -10 * t)
    mode = dominant_mode(x, dt)
    assert mode.omega_d == pytest.approx(omega_d, rel=1e-6)
    assert mode.decay_rate == pytest.approx(sigma, rel=1e-5)
    assert mode.amplitude == pytest.approx(0.05, rel=1e-5)
