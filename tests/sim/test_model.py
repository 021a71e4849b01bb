"""The G1 model as built for simulation: actuators, armature, keyframes, base modes, errors."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim import g1
from sim.errors import ModelNotFoundError, UnknownJointError
from sim.model import BASE_MODES, G1ModelCfg, build_g1_model, load_g1_spec, lowest_foot_point
from sim.simulation import G1Sim


@pytest.fixture(scope="module")
def models():
    return {mode: build_g1_model(G1ModelCfg(base_mode=mode)) for mode in BASE_MODES}


def test_every_joint_has_a_torque_actuator_with_its_motor_limits(models):
    model = models["free"]
    assert model.nu == 29
    # Spot checks against DESIGN.md's motor table, one per motor type.
    expected = {
        "left_elbow_joint": (25.0, 0.003610),
        "right_hip_pitch_joint": (88.0, 0.010178),
        "left_knee_joint": (139.0, 0.025102),
        "right_wrist_yaw_joint": (5.0, 0.00425),
        "waist_pitch_joint": (50.0, 0.00722),
        "left_ankle_roll_joint": (50.0, 0.00722),
    }
    for joint, (effort, armature) in expected.items():
        actuator = model.actuator(joint.removesuffix("_joint"))
        assert model.actuator_trnid[actuator.id, 0] == model.joint(joint).id
        np.testing.assert_allclose(model.actuator_ctrlrange[actuator.id], [-effort, effort])
        assert model.dof_armature[model.joint(joint).dofadr[0]] == pytest.approx(armature)


def test_actuator_order_is_the_joint_order(models):
    model = models["free"]
    hinge_joints = [model.joint(j).name for j in range(model.njnt)
                    if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    actuated = [model.joint(model.actuator_trnid[a, 0]).name for a in range(model.nu)]
    assert actuated == hinge_joints


def test_timestep_is_configurable_and_defaults_to_one_millisecond():
    assert build_g1_model(G1ModelCfg()).opt.timestep == pytest.approx(0.001)
    assert build_g1_model(G1ModelCfg(timestep=0.005)).opt.timestep == pytest.approx(0.005)
    with pytest.raises(ValueError, match="timestep"):
        G1ModelCfg(timestep=0.5)
    with pytest.raises(ValueError, match="base_mode"):
        G1ModelCfg(base_mode="floating")


@pytest.mark.parametrize("keyframe", ["stand", "calibration"])
def test_keyframes_stand_on_the_floor(models, keyframe):
    model = models["free"]
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(keyframe).id)
    mujoco.mj_kinematics(model, data)
    assert lowest_foot_point(model, data) == pytest.approx(0.0, abs=1e-6)
    assert data.body("pelvis").xpos[2] == pytest.approx(0.78, abs=0.02)  # DESIGN.md: ≈ 0.78 m


def test_fixed_base_has_no_free_joint_and_keeps_the_pelvis_in_place(models):
    model = models["fixed"]
    assert model.nq == 29 and model.nv == 29
    sim = G1Sim(G1ModelCfg(base_mode="fixed"))
    start, _ = sim.pelvis_pose()
    for _ in range(200):
        sim.step(np.zeros(29))
    np.testing.assert_allclose(sim.pelvis_pose()[0], start, atol=1e-12)


def test_free_base_falls_without_torque():
    sim = G1Sim(G1ModelCfg(base_mode="free"))
    for _ in range(1500):
        sim.step(np.zeros(29))
    assert sim.pelvis_pose()[0][2] < 0.6


def test_harness_pulls_the_pelvis_to_its_target():
    sim = G1Sim(G1ModelCfg(base_mode="harness"))
    start, quat = sim.pelvis_pose()
    target = start + np.array([0.05, -0.03, 0.04])
    sim.set_harness_target(target, quat)
    for _ in range(500):
        sim.step(np.zeros(29))
    np.testing.assert_allclose(sim.pelvis_pose()[0], target, atol=0.01)


def test_link_poses_are_the_tracked_bodies(models):
    sim = G1Sim(G1ModelCfg(base_mode="free"))
    positions, quats = sim.link_poses()
    assert positions.shape == (6, 3) and quats.shape == (6, 4)
    for i, body in enumerate(g1.TRACKED_BODIES):
        np.testing.assert_allclose(positions[i], sim.data.body(body).xpos)
        np.testing.assert_allclose(quats[i], sim.data.body(body).xquat)
    # Standing: the feet are on the floor, the hands at hip height, left is +y.
    assert positions[4, 2] < 0.06 and positions[5, 2] < 0.06
    assert positions[2, 1] > 0 > positions[3, 1]


def test_pose_vector_refuses_unknown_joints():
    sim = G1Sim(G1ModelCfg(base_mode="fixed", floor=False))
    with pytest.raises(UnknownJointError, match="left_elbow_joint"):
        sim.pose_vector({"left_elbo_joint": 1.0})


def test_missing_model_gives_a_one_line_error_that_says_what_to_set(tmp_path, monkeypatch):
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path / "nowhere"))
    monkeypatch.setenv("MENAGERIE_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("MENAGERIE_BASE_URL", "http://127.0.0.1:9")
    with pytest.raises(ModelNotFoundError) as info:
        load_g1_spec()
    message = str(info.value)
    assert "\n" not in message and "MENAGERIE_ROOT" in message


def test_simulations_of_one_configuration_share_one_compiled_model_and_step_their_own_data():
    from sim.model import actuated_joint_names, build_g1_spec, shared_g1_model

    cfg = G1ModelCfg(base_mode="harness")
    a, b = G1Sim(cfg), G1Sim(G1ModelCfg(base_mode="harness"))
    assert a.model is b.model is shared_g1_model(cfg)  # compiled once, not per simulation
    assert G1Sim(G1ModelCfg(base_mode="harness", timestep=0.002)).model is not a.model
    fresh = build_g1_model(cfg)  # the model a compile of its own gives
    assert fresh is not a.model
    for field in ("nq", "nv", "nu", "nbody", "nmeshvert"):
        assert getattr(a.model, field) == getattr(fresh, field), field
    np.testing.assert_array_equal(a.model.key_qpos, fresh.key_qpos)
    assert a.joint_names == actuated_joint_names(build_g1_spec(cfg))
    # Each steps its own MjData: moving one leaves the other where it stood.
    before = b.q.copy()
    a.data.qpos[a.qpos_address[0]] += 0.3
    for _ in range(5):
        a.step(np.zeros(29))
    np.testing.assert_array_equal(b.q, before)
    assert not np.allclose(a.q, before)
