"""`loco-ik` in free base: the holosoma net on legs and waist, arm IK on the mapped hands.

The parts, one at a time: the arm IK, the network's gains and masks, the gait command, the foot
forces. Walking and reaching with the synthetic operator through the server's loop at the product's
settings are tested in tests/server/test_server_loco_ik.py.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

pytest.importorskip("holosoma_inference")

from policies.arm_ik import ArmIK  # noqa: E402
from policies.base import PolicyInput, RobotState  # noqa: E402
from policies.loco_ik import LocoIKPolicy  # noqa: E402
from server.io.ingest import FrameStore  # noqa: E402
from server.loop.teleop_loop import LoopCfg, TeleopLoop  # noqa: E402
from sim import G1ModelCfg, G1Sim, build_g1_model, g1  # noqa: E402


@pytest.fixture(scope="module")
def ik_model():
    return build_g1_model(G1ModelCfg(base_mode="free", floor=False))


def test_arm_ik_reaches_poses_of_the_arm_itself(ik_model):
    # Targets from forward kinematics of a known arm configuration (an independent MjData).
    ik = ArmIK(ik_model)
    data = mujoco.MjData(ik_model)
    mujoco.mj_resetDataKeyframe(ik_model, data, ik_model.key("calibration").id)
    rng = np.random.default_rng(3)
    ids = [ik_model.joint(n).qposadr[0] for n in ik.joint_names]
    data.qpos[ids] = ik.q + rng.uniform(-0.4, 0.4, 14)
    mujoco.mj_kinematics(ik_model, data)
    torso = ik_model.body("torso_link").id
    hands = [ik_model.body(b).id for b in g1.TRACKED_BODIES[2:4]]
    rot = data.xmat[torso].reshape(3, 3)
    positions = (data.xpos[hands] - data.xpos[torso]) @ rot  # rows: R^T (p - p_torso)
    quats = np.zeros((2, 4))
    for k, body in enumerate(hands):
        rel = rot.T @ data.xmat[body].reshape(3, 3)
        mujoco.mju_mat2Quat(quats[k], rel.ravel())
    for _ in range(50):  # one second of policy ticks
        ik.solve(positions, quats)
    got_p, got_q = ik.hand_poses()
    np.testing.assert_allclose(got_p, positions, atol=1e-3)
    assert np.all(np.abs(np.sum(got_q * quats, axis=1)) > np.cos(0.01 / 2))


def test_it_carries_the_networks_gains_and_masks():
    sim = G1Sim(G1ModelCfg(timestep=0.005))
    policy = LocoIKPolicy(sim.joint_names)
    arms = np.array([g1.joint_group(n) == "arms" for n in sim.joint_names])
    assert policy.name == "loco-ik" and policy.base_mode == "free"
    np.testing.assert_array_equal(policy.gain_mask, ~arms)
    np.testing.assert_allclose(policy.gains[0][~arms], policy.net.kp[~arms[policy._perm]])
    np.testing.assert_array_equal(policy.feedforward_mask, arms)  # eta on the arms only
    policy.reset(RobotState.from_sim(sim), sim.q)
    p, q = sim.link_poses()
    state = RobotState.from_sim(sim)
    out = policy.act(policy.observe(PolicyInput(state=state, target_positions=p, target_quats=q,
                                                policy_period_s=0.02)))
    np.testing.assert_array_equal(out.gravity_compensation, arms)


def test_a_still_operator_freezes_the_gait_and_a_walking_one_is_followed_in_heading_frame():
    sim = G1Sim(G1ModelCfg(timestep=0.005))
    policy = LocoIKPolicy(sim.joint_names)
    state = RobotState.from_sim(sim)
    policy.reset(state, sim.q)
    p, q = sim.link_poses()
    for _ in range(3):
        obs = policy.observe(PolicyInput(state=state, target_positions=p, target_quats=q,
                                         policy_period_s=0.02))
    np.testing.assert_array_equal(obs.command, 0.0)
    np.testing.assert_allclose(policy.net.phase, np.pi)  # frozen: standing
    # The robot faces +y (yaw 90 deg); the targets walk along world +y at 0.3 m/s: forward.
    turned = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    state = RobotState.from_sim(sim)
    state = type(state)(**{**state.__dict__, "pelvis_quat": turned,
                           "pelvis_position": p[0].copy()})
    q = np.tile(turned, (6, 1))
    policy.reset(state, sim.q)
    for k in range(100):
        moved = p + np.array([0.0, 0.3 * 0.02 * k, 0.0])
        obs = policy.observe(PolicyInput(state=state, target_positions=moved, target_quats=q,
                                         policy_period_s=0.02))
        state = type(state)(**{**state.__dict__, "pelvis_position": moved[0].copy()})
    assert obs.command[0] == pytest.approx(0.3, abs=0.02)
    assert abs(obs.command[1]) < 0.02 and abs(obs.command[2]) < 0.02


def test_the_loop_reads_the_feet_carrying_the_robots_weight_while_it_stands():
    # No operator: loco-ik balances on standing targets. At rest the floor carries m g, with m
    # the model's total mass (read from the model, not from the contacts).
    loop = TeleopLoop(LoopCfg(realtime=False, policy="loco-ik", timestep=0.005), FrameStore())
    records = []
    loop.listeners.append(records.append)
    loop.run_lockstep(2.0)
    weight = loop.sim.model.body_subtreemass[loop.sim.tracked_body_ids[0]] * 9.81
    forces = np.array([r.foot_forces for r in records[-25:]])  # the last 0.5 s
    assert np.sum(forces, axis=1).mean() == pytest.approx(weight, rel=0.05)
    assert np.all(forces > 0.2 * weight)  # on both feet
    state = RobotState.from_sim(loop.sim)
    np.testing.assert_array_equal(state.q, loop.sim.q)
    np.testing.assert_array_equal(state.link_positions, loop.sim.link_poses()[0])
    np.testing.assert_array_equal(state.foot_forces, loop.sim.foot_contact_forces())
