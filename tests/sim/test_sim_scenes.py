"""Task scenes (sim/scenes.py) and the head camera (sim/head_camera.py) on the real G1 model."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim import scenes
from sim.errors import SimError
from sim.head_camera import (
    HEAD_CAMERA_FOVY_DEG,
    HEAD_CAMERA_PITCH_RAD,
    HEAD_CAMERA_POS_M,
    CameraRenderer,
)
from sim.model import G1ModelCfg, shared_g1_model
from sim.simulation import G1Sim


def _model(scene: str, base_mode: str = "harness") -> mujoco.MjModel:
    return shared_g1_model(G1ModelCfg(base_mode=base_mode, scene=scene))


@pytest.mark.parametrize("scene", ["box", "paddle", "catch", "kick"])
def test_a_scene_keeps_the_robots_layout_and_adds_free_objects(scene):
    plain, model = _model("none"), _model(scene)
    robot = [plain.joint(j).name for j in range(plain.njnt)]
    # The robot's joints keep their qpos addresses: every (29,) array means the same joints.
    for name in robot:
        assert model.joint(name).qposadr[0] == plain.joint(name).qposadr[0]
    objects = scenes.scene_spec(scene).objects
    assert model.nq == plain.nq + 7 * len(objects)
    sim = G1Sim(G1ModelCfg(base_mode="harness", scene=scene))
    state = sim.object_state()
    assert state.shape == (len(objects), scenes.OBJECT_STATE_SIZE)
    for row, body in zip(state, objects, strict=True):  # at rest where the task starts
        start = model.body(body).pos
        if scene == "paddle":  # hanging above the paddle
            start = sim.data.geom_xpos[model.geom("paddle").id] + [0, 0, scenes.PADDLE_DROP_M]
        np.testing.assert_allclose(row[:3], start, atol=1e-9)
        np.testing.assert_allclose(row[7:], 0.0)


def test_unknown_scene_and_bad_throw_speed_are_refused_in_words():
    with pytest.raises(SimError, match="unknown scene 'pong': choose one of none, box"):
        G1ModelCfg(scene="pong")
    with pytest.raises(ValueError, match="outside the allowed 1-12 m/s"):
        scenes.check_throw_speed(40.0)
    with pytest.raises(ValueError, match="outside"):
        scenes.check_throw_speed(float("nan"))


def test_the_box_rests_on_the_table():
    sim = G1Sim(G1ModelCfg(base_mode="fixed", scene="box"))
    for _ in range(500):  # 0.5 s without torques: the arms hang, the box settles
        sim.step(np.zeros(29))
    box = sim.object_state()[0]
    # Resting on the table top: its centre one half height above it, not moving.
    assert box[2] == pytest.approx(scenes.TABLE_TOP_M + scenes.BOX_HALF_M[2], abs=2e-3)
    assert np.linalg.norm(box[7:10]) < 0.01


def test_a_thrown_ball_passes_through_the_aim():
    """The launch velocity is the closed-form ballistic one; MuJoCo's integration of the free
    flight (an independent computation) must carry the ball through the aim point."""
    sim = G1Sim(G1ModelCfg(base_mode="fixed", scene="catch"))
    sim.scene.throw_speed_mps = 6.0
    sim.scene_status(driven=True)
    for _ in range(round(scenes.HOLD_S / sim.timestep) + 1):  # waits, then throws
        sim.step(np.zeros(29))
        if sim.scene_status(driven=True).text == "thrown":
            break
    closest = np.inf
    aim = np.asarray(scenes.CATCH_AIM)
    for _ in range(600):
        sim.step(np.zeros(29))
        closest = min(closest, float(np.linalg.norm(sim.object_state()[0, :3] - aim)))
    assert closest < 0.01


def test_paddle_face_is_level_in_the_calibration_pose():
    model = _model("paddle")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("calibration").id)
    mujoco.mj_kinematics(model, data)
    normal = data.geom_xmat[model.geom("paddle").id].reshape(3, 3)[:, 2]
    assert normal[2] > np.cos(np.radians(0.5))


def test_box_lifts_are_counted_once_each():
    sim = G1Sim(G1ModelCfg(base_mode="fixed", scene="box"))
    rest = sim.object_state()[0]

    def at(height_m: float):
        state = rest.copy()
        state[2] = scenes.BOX_REST[2] + height_m
        sim.scene.set_object_state(sim.data, state)
        return sim.scene_status()

    assert not at(0.0).success
    assert at(scenes.LIFT_M + 0.01).count == 1
    assert at(scenes.LIFT_M + 0.05).count == 1  # still the same lift
    at(0.0)
    lifted = at(scenes.LIFT_M + 0.01)
    assert lifted.count == 2 and lifted.success


def test_paddle_counts_only_bounces_that_reach_the_apex():
    sim = G1Sim(G1ModelCfg(base_mode="fixed", scene="paddle"))
    sim.reset("calibration")
    sim.scene._waiting = False  # released: the test places the ball itself
    paddle = sim.data.geom_xpos[sim.model.geom("paddle").id].copy()

    def ball(height_m: float, vz: float):
        state = np.zeros(13)
        state[:3], state[3], state[9] = paddle + [0, 0, height_m], 1.0, vz
        sim.scene.set_object_state(sim.data, state)
        sim.data.time += 0.02
        return sim.scene_status()

    # Falling, then leaving fast enough for an apex above BOUNCE_APEX_M: one bounce.
    v_apex = np.sqrt(2 * scenes.GRAVITY * scenes.BOUNCE_APEX_M)
    ball(0.05, -2.0)
    assert ball(0.03, v_apex + 0.1).count == 1
    ball(0.05, -2.0)
    assert ball(0.03, v_apex + 0.1).count == 2
    ball(0.05, -2.0)
    weak = ball(0.03, v_apex - 0.5)  # a bounce that stays low ends the streak
    assert weak.count == 0 and weak.best == 2 and not weak.success


def test_head_camera_sits_at_unitrees_d435_mount():
    model = _model("none")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    torso = model.body("torso_link").id
    camera = model.camera("head").id
    rot = data.xmat[torso].reshape(3, 3)
    np.testing.assert_allclose(data.cam_xpos[camera],
                               data.xpos[torso] + rot @ HEAD_CAMERA_POS_M, atol=1e-9)
    pitch = HEAD_CAMERA_PITCH_RAD  # URDF rpy (0, pitch, 0): the optical axis R_y(pitch) x
    looking = -data.cam_xmat[camera].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(looking, rot @ [np.cos(pitch), 0, -np.sin(pitch)], atol=1e-9)
    assert model.cam_fovy[camera] == HEAD_CAMERA_FOVY_DEG


def test_head_camera_sees_the_box_on_the_table():
    pictures = {}
    for scene in ("none", "box"):
        model = _model(scene)
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, model.key("calibration").id)
        try:
            renderer = CameraRenderer(model)
        except SimError as exc:
            pytest.skip(str(exc))
        try:
            pictures[scene] = renderer.render(data.qpos).astype(int)
        finally:
            renderer.close()
    # The box's orange (0.90, 0.45, 0.10, lit) fills the middle of the head's view.
    def orange(p):
        return float(np.mean((p[..., 0] > 180) & (p[..., 1] > 80) & (p[..., 1] < 200)
                             & (p[..., 0] - p[..., 2] > 120)))
    assert pictures["box"].shape == (144, 256, 3)
    assert orange(pictures["box"]) > 0.05 and orange(pictures["none"]) < 0.005


def test_catch_counts_a_throw_a_hand_deflected_and_not_one_the_chest_did():
    sim = G1Sim(G1ModelCfg(base_mode="fixed", scene="catch"))
    sim.reset("calibration")
    sim.scene._waiting = False  # thrown: the test moves the ball itself
    hand = sim.data.xpos[sim.model.body("right_wrist_yaw_link").id].copy()
    chest = sim.data.xpos[sim.model.body("torso_link").id] + [0.15, 0.0, 0.1]

    def ball(position, velocity):
        state = np.zeros(13)
        state[:3], state[3], state[7:10] = position, 1.0, velocity
        sim.scene.set_object_state(sim.data, state)
        sim.data.time += 0.02
        return sim.scene_status()

    # Flying in, then bounced off the chest: a hit, but no hand near its path.
    ball(chest + [0.08, 0, 0], [-4.0, 0, 0])
    assert ball(chest + [0.02, 0, 0], [1.0, 0, 0]).count == 0
    # Flying past the hand between two ticks and turned back by it: touched.
    ball(hand + [0.10, 0, 0.02], [-4.0, 0, 0])
    caught = ball(hand + [-0.02, 0, 0.02], [0.5, 0, -0.2])
    assert caught.count == 1 and caught.success
