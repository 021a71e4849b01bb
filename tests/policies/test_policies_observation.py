"""The observation layout v1 (paper Sec. IV-A and appendix), term by term, on hand-built poses.

Expected values are written out by hand from the definitions in docs/observation.md (rotations
by 90 degrees about z permute axes: Rz(90)^T (x, y, z) = (y, -x, z)), never computed with the
code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from policies.base import RobotState
from policies.contact import contact_force_share, contact_probability
from policies.errors import ObservationError
from policies.observation import (
    ObservationInputs,
    ObservationLayout,
    observation_terms,
    student_layout,
    student_velocity_layout,
    teacher_layout,
)

C45 = math.cos(math.pi / 4)
YAW90 = np.array([C45, 0.0, 0.0, C45])
IDENTITY6 = [1, 0, 0, 0, 1, 0]
DT = 0.02
N = 29


def yaw_quat(angle):
    return np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])


def mul(a, b):  # Hamilton product, written out so the test does not lean on controller's
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def targets():
    """Frames t-1 and t. Pelvis turned 90 deg (x forward -> world +y), links placed around it."""
    p = np.zeros((2, 6, 3))
    q = np.tile([1.0, 0, 0, 0], (2, 6, 1))
    # t-1: pelvis at (1, 2, 0.8), facing +y.
    p[0, 0] = [1.0, 2.0, 0.8]
    q[0, :] = YAW90
    # t: pelvis moved by (0, 0.1, -0.05), still facing +y.
    p[1, 0] = [1.0, 2.1, 0.75]
    q[1, :] = YAW90
    pelvis = p[1, 0]
    p[1, 1] = pelvis + [0, 0, 0.2]  # torso above, pitched 0.3 rad about its own y
    q[1, 1] = mul(YAW90, [math.cos(0.15), 0, math.sin(0.15), 0])
    p[1, 2] = pelvis + [-0.2, 0.4, 0.3]  # left hand: in the pelvis frame (0.4, 0.2, 0.3)
    q[1, 2] = YAW90
    p[1, 3] = pelvis + [0.2, 0.4, 0.3]  # right hand: (0.4, -0.2, 0.3)
    q[1, 3] = YAW90
    # Left foot on the ground, still; right foot 0.2 m up, moving 0.3 m/s along world x.
    p[:, 4] = [[0.9, 2.05, 0.05], [0.9, 2.05, 0.05]]
    p[:, 5] = [[1.1, 2.05, 0.2], [1.1 + 0.3 * DT, 2.05, 0.2]]
    q[:, 4:] = YAW90
    # The right hand turns 0.1 rad about z between the frames: 5 rad/s.
    q[0, 3] = yaw_quat(math.pi / 2 - 0.1)
    return p, q


def robot(pelvis_quat=(1.0, 0, 0, 0), **kw):
    """The robot at (5, 5, 0.7), facing +x; left hand 5 cm short of its target in x."""
    pelvis = np.array([5.0, 5.0, 0.7])
    positions = np.zeros((6, 3))
    quats = np.tile([1.0, 0, 0, 0], (6, 1))
    positions[0] = pelvis
    positions[1] = pelvis + [0, 0, 0.2]
    positions[2] = pelvis + [0.35, 0.2, 0.3]
    positions[3] = pelvis + [0.4, -0.2, 0.3]
    positions[4] = pelvis + [-0.1, 0.1, -0.65]
    positions[5] = pelvis + [0.1, -0.1, -0.5]
    quats[0] = pelvis_quat
    base = dict(time_s=0.0, q=np.full(N, 0.1), qd=np.full(N, -0.2), pelvis_position=pelvis,
                pelvis_quat=np.asarray(pelvis_quat, float),
                pelvis_linear_velocity=np.array([0.5, 0.0, 0.0]),
                pelvis_angular_velocity=np.array([0.1, 0.2, 0.3]), link_positions=positions,
                link_quats=quats, foot_forces=np.array([150.0, 50.0]))
    base.update(kw)
    return RobotState(**base)


def inputs(state=None, **kw):
    p, q = targets()
    return ObservationInputs(target_positions=p, target_quats=q, frame_period_s=DT,
                             state=state or robot(), last_action=np.arange(N) / 10.0,
                             retargeted_q=np.full(N, 0.3), retargeted_qd=np.full(N, 0.5),
                             target_force_share=np.array([0.7, 0.3]), mass_kg=20.0, **kw)


@pytest.fixture(scope="module")
def terms():
    return observation_terms(inputs(), teacher_layout(1))


def test_future_pelvis_translation_is_in_the_heading_frame_of_t_minus_1(terms):
    # World delta (0, 0.1, -0.05); the t-1 heading is 90 deg.
    np.testing.assert_allclose(terms["ref_pelvis_translation"].ravel(), [0.1, 0.0, -0.05],
                               atol=1e-12)


def test_future_pelvis_rotation_is_r_t_transposed_times_r_t_minus_1():
    p, q = targets()
    q[1, 0] = yaw_quat(math.pi / 2 + 0.1)  # the pelvis turned 0.1 rad since t-1
    layout = student_layout()
    obs = ObservationInputs(target_positions=p, target_quats=q, frame_period_s=DT,
                            state=robot(), last_action=np.zeros(N))
    got = observation_terms(obs, layout)["ref_pelvis_rotation"].ravel()
    # R_t^T R_{t-1} = Rz(-0.1): first column (cos, -sin, 0), second (sin, cos, 0).
    c, s = math.cos(0.1), math.sin(0.1)
    np.testing.assert_allclose(got, [c, -s, 0, s, c, 0], atol=1e-12)


def test_link_poses_are_in_the_target_pelvis_frame(terms):
    poses = terms["ref_link_poses"].reshape(5, 9)  # torso, hands, feet
    c, s = math.cos(0.3), math.sin(0.3)
    np.testing.assert_allclose(poses[0], [0, 0, 0.2, c, 0, -s, 0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(poses[1], [0.4, 0.2, 0.3, *IDENTITY6], atol=1e-12)
    np.testing.assert_allclose(poses[2], [0.4, -0.2, 0.3, *IDENTITY6], atol=1e-12)
    # Left foot at world offset (-0.1, -0.05, -0.7) from the pelvis.
    np.testing.assert_allclose(poses[3, :3], [-0.05, 0.1, -0.7], atol=1e-12)


def test_foot_contact_probability_is_the_appendix_formula_clamped(terms):
    # Left: z 0.05, still -> 1 - min(1, -0.75 - 1) = 2.75, clamped to 1.
    # Right: z 0.2, 0.3 m/s -> 1 - min(1, 0 + 0.5) = 0.5.
    np.testing.assert_allclose(terms["ref_foot_contact_probability"].ravel(), [1.0, 0.5])
    assert contact_probability(0.3, 0.5) == 0.0  # 1 - min(1, 0.5 + 1.5)
    assert contact_probability(0.5, 0.0) == pytest.approx(0.5)  # 1 - min(1, 1.5 - 1)
    assert contact_probability(0.05, 0.0) == 1.0


def test_link_velocities_are_finite_differences_in_the_heading_frame(terms):
    vel = terms["ref_link_velocities"].reshape(6, 6)
    # Right foot: world (0.3, 0, 0) m/s -> heading frame (90 deg) (0, -0.3, 0).
    np.testing.assert_allclose(vel[5, :3], [0, -0.3, 0], atol=1e-9)
    # Right hand: 0.1 rad about z in 0.02 s.
    np.testing.assert_allclose(vel[3, 3:], [0, 0, 5.0], atol=1e-9)
    # Pelvis: (0, 0.1, -0.05) / 0.02 in the world -> (5, 0, -2.5).
    np.testing.assert_allclose(vel[0, :3], [5.0, 0, -2.5], atol=1e-9)


def test_o_diff_is_the_robot_pose_inverse_times_the_target_pose_in_pelvis_frames(terms):
    diff = terms["diff_link_poses"].reshape(5, 9)
    # Left hand: robot (0.35, 0.2, 0.3), target (0.4, 0.2, 0.3), both unrotated.
    np.testing.assert_allclose(diff[1], [0.05, 0, 0, *IDENTITY6], atol=1e-12)
    np.testing.assert_allclose(diff[2], [0, 0, 0, *IDENTITY6], atol=1e-12)
    # Torso: robot upright, target pitched 0.3.
    c, s = math.cos(0.3), math.sin(0.3)
    np.testing.assert_allclose(diff[0], [0, 0, 0, c, 0, -s, 0, 1, 0], atol=1e-12)


def test_o_diff_does_not_depend_on_where_the_robot_stands():
    state = robot()
    # The same robot turned 1 rad about z and moved to (-3, 1, 0.7): only U' enters o_diff.
    c, s = math.cos(1.0), math.sin(1.0)
    offsets = state.link_positions - state.link_positions[0]
    turned_offsets = offsets @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])  # rows R @ v
    pelvis = np.array([-3.0, 1.0, 0.7])
    moved = robot(pelvis_quat=yaw_quat(1.0), pelvis_position=pelvis,
                  link_positions=pelvis + turned_offsets, link_quats=np.tile(yaw_quat(1.0), (6, 1)))
    layout = student_layout()
    a = observation_terms(inputs(state), layout)["diff_link_poses"]
    b = observation_terms(inputs(moved), layout)["diff_link_poses"]
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_proprio_terms(terms):
    np.testing.assert_allclose(terms["last_action"], np.arange(N) / 10.0)
    np.testing.assert_allclose(terms["joint_pos"], 0.1)
    np.testing.assert_allclose(terms["joint_vel"], -0.2)
    np.testing.assert_allclose(terms["pelvis_angular_velocity"], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(terms["pelvis_rotation"], IDENTITY6, atol=1e-12)
    np.testing.assert_allclose(terms["pelvis_linear_velocity"], [0.5, 0, 0], atol=1e-12)


def test_pelvis_rotation_drops_the_heading_and_keeps_roll_and_pitch():
    # Rz(0.7) Rx(0.1): the heading goes, Rx(0.1) stays: columns (1, 0, 0), (0, cos, sin).
    quat = mul(yaw_quat(0.7), [math.cos(0.05), math.sin(0.05), 0, 0])
    state = robot(pelvis_quat=quat, pelvis_linear_velocity=np.array([0.0, 0.5, 0.0]))
    got = observation_terms(inputs(state), student_layout())
    c, s = math.cos(0.1), math.sin(0.1)
    np.testing.assert_allclose(got["pelvis_rotation"], [1, 0, 0, 0, c, s], atol=1e-12)


def test_privileged_terms(terms):
    np.testing.assert_allclose(terms["ref_joint_config"], [0.3] * N + [0.5] * N)
    np.testing.assert_allclose(terms["residual_joint_config"], [0.2] * N + [0.7] * N)
    residual = terms["residual_link_poses"].reshape(6, 9)
    # Pelvis: target (1, 2.1, 0.75) facing +y, robot (5, 5, 0.7) facing +x.
    np.testing.assert_allclose(residual[0], [-4.0, -2.9, 0.05, 0, 1, 0, -1, 0, 0], atol=1e-12)
    g = 20.0 * 9.81
    np.testing.assert_allclose(terms["foot_contact_force"], [0.7, 0.3, 150 / g, 50 / g])


def test_contact_force_share_uses_a_quadratic_window_that_vanishes_at_its_ends():
    # Half-width 2: weights 1 - (j/2)^2 = (0, .75, 1, .75, 0), normalised (0, .3, .4, .3, 0).
    prob = np.array([[1, 1], [1, 1], [1, 0], [1, 0], [1, 0]], float)
    share = contact_force_share(prob, half_width=2)
    # Frame 2: totals around it (2, 2, 1, 1, 1) -> E = .3*2 + .4*1 + .3*1 = 1.3.
    np.testing.assert_allclose(share[2], [1 / 1.3, 0.0])
    # Frame 0: edge-padded totals (2, 2, 2, 2, 1) -> E = 2.
    np.testing.assert_allclose(share[0], [0.5, 0.5])
    np.testing.assert_allclose(contact_force_share(np.zeros((4, 2))), 0.0)


def test_layout_sizes_and_deployability():
    student = student_layout()
    # o_ref(1) 3 + 6 + 45 + 2, o_diff 45, o_proprio 29 * 3 + 6 + 3.
    assert student.size == 197
    assert student.deployable and student.version == 1
    teacher = teacher_layout(32)
    assert teacher.size == 56 * 32 + 36 * 32 + 58 + 45 + 99 + 58 + 54 + 4
    assert not teacher.deployable
    slices = student.slices()
    assert slices["ref_pelvis_translation"] == slice(0, 3)
    assert slices["pelvis_angular_velocity"].stop == 197


def test_the_velocity_student_layout_adds_the_last_frames_link_velocities():
    layout = student_velocity_layout()
    # The student's 197 plus 6 links x (linear, angular) velocity: 36.
    assert layout.size == 197 + 36 and layout.deployable
    assert set(layout.term_names) - set(student_layout().term_names) == {"ref_link_velocities"}
    vec = layout.pack(observation_terms(inputs(), layout))
    vel = vec[layout.slices()["ref_link_velocities"]].reshape(6, 6)
    # The same finite differences as above (right foot, right hand, pelvis), worked by hand.
    np.testing.assert_allclose(vel[5, :3], [0, -0.3, 0], atol=1e-6)
    np.testing.assert_allclose(vel[3, 3:], [0, 0, 5.0], atol=1e-5)
    np.testing.assert_allclose(vel[0, :3], [5.0, 0, -2.5], atol=1e-5)
    # Every other term is where the 197-float layout has it, with the same values.
    old = student_layout()
    old_vec = old.pack(observation_terms(inputs(), old))
    for name, where in old.slices().items():
        np.testing.assert_array_equal(vec[layout.slices()[name]], old_vec[where])


def test_pack_puts_terms_in_layout_order(terms):
    layout = student_layout()
    vec = layout.pack(observation_terms(inputs(), layout))
    assert vec.dtype == np.float32 and vec.shape == (197,)
    np.testing.assert_allclose(vec[layout.slices()["last_action"]], np.arange(N) / 10.0,
                               rtol=1e-6)


def test_unknown_versions_and_missing_inputs_are_refused():
    with pytest.raises(ObservationError, match="version 2"):
        ObservationLayout(name="x", version=2, horizon=1, term_names=("joint_pos",))
    bare = ObservationInputs(target_positions=targets()[0], target_quats=targets()[1],
                             frame_period_s=DT, state=robot(), last_action=np.zeros(N))
    with pytest.raises(ObservationError, match="retargeted_q"):
        observation_terms(bare, teacher_layout(1))
    with pytest.raises(ObservationError, match=r"\(33, 6, 3\)"):
        observation_terms(bare, teacher_layout(32))
