"""Model-based torques and inertias that the controllers rely on."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.model import G1ModelCfg
from sim.simulation import G1Sim


@pytest.mark.parametrize("base_mode", ["free", "fixed"])
def test_gravity_torque_matches_mujoco_inverse_dynamics_at_rest(base_mode):
    # Independent computation: MuJoCo's recursive Newton-Euler bias force at zero velocity is the
    # generalised gravity force; the compensation is its actuated rows.
    sim = G1Sim(G1ModelCfg(base_mode=base_mode, floor=False))
    rng = np.random.default_rng(3)
    for _ in range(5):
        sim.set_joint_state(sim.q + rng.normal(scale=0.4, size=29), rng.normal(size=29))
        reference = mujoco.MjData(sim.model)
        reference.qpos[:] = sim.data.qpos
        mujoco.mj_forward(sim.model, reference)
        bias = np.zeros(sim.model.nv)
        mujoco.mj_rne(sim.model, reference, 0, bias)
        np.testing.assert_allclose(sim.gravity_torque(), bias[sim._dof_adr], atol=1e-9)


def test_gravity_compensation_holds_a_limp_fixed_base_robot_still():
    sim = G1Sim(G1ModelCfg(base_mode="fixed", floor=False))
    sim.reset("calibration")
    start = sim.q
    for _ in range(500):
        sim.step(sim.gravity_torque())
    assert np.abs(sim.q - start).max() < 1e-3
    for _ in range(500):
        sim.step(np.zeros(29))
    assert np.abs(sim.q - start).max() > 0.05  # without it the arms drop


def test_joint_inertia_diagonal_includes_armature():
    sim = G1Sim(G1ModelCfg(base_mode="fixed", floor=False))
    no_armature = G1Sim(G1ModelCfg(base_mode="fixed", floor=False, armature=False))
    i = sim.joint_index("left_wrist_yaw_joint")
    difference = sim.joint_inertia_diagonal()[i] - no_armature.joint_inertia_diagonal()[i]
    assert difference == pytest.approx(0.00425, rel=1e-6)
