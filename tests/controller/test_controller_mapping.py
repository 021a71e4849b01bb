"""The Cartesian mapping: exact at calibration, invariant where it must be, and known motions.

Expected values come from the synthetic robot and body numbers in conftest (e.g. the scale is
0.78 / pelvis height, the robot arm length 0.38 m), not from the calibration object.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import (
    LEFT_HAND,
    PELVIS,
    RIGHT_HAND,
    TORSO,
    CartesianMapping,
    Pose,
    ShapeError,
    calibrate,
    map_reference,
    quat_from_axis_angle,
    quat_mul,
    torso_quat_from_headset,
    yaw_of,
)

SETTINGS = settings(max_examples=15, deadline=None)

bodies = st.builds(
    lambda ph, ratio, sw, reach, fs: dict(
        pelvis_height=ph,
        shoulder_height=ph * ratio,
        shoulder_half_width=sw,
        reach=reach,
        foot_half_spread=fs,
    ),
    st.floats(0.85, 1.1),
    st.floats(1.38, 1.55),
    st.floats(0.15, 0.23),
    st.floats(0.5, 0.75),
    st.floats(0.08, 0.16),
)
places = st.tuples(st.floats(-4, 4), st.floats(-4, 4), st.floats(-np.pi, np.pi))
seeds = st.integers(0, 2**32 - 1)


def same_quats(a, b, atol=1e-9):
    np.testing.assert_allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=atol)


def human_at_calibration(h, body, x=0.0, y=0.0, yaw=0.0):
    return h.place(body.positions(), h.MOUNTS, (x, y), yaw)


def later_frames(h, body, seed, n=4):
    """Arbitrary body-frame poses around the calibration pose (steps, turns, reaches)."""
    rng = np.random.default_rng(seed)
    positions = body.positions() + rng.normal(scale=0.15, size=(n, 6, 3))
    turns = h.random_unit_quats(rng, 6 * n).reshape(n, 6, 4)
    quats = np.array(
        [[h.hamilton(t, m) for t, m in zip(frame, h.MOUNTS, strict=True)] for frame in turns]
    )
    return positions, quats


@pytest.mark.parametrize("torso_pitch", [0.0, 0.15])
@pytest.mark.parametrize(
    "body_kw",
    [
        dict(),
        dict(pelvis_height=0.85, shoulder_height=1.22, reach=0.52, shoulder_half_width=0.16),
        dict(pelvis_height=1.08, shoulder_height=1.62, reach=0.74, foot_half_spread=0.15),
    ],
)
@pytest.mark.parametrize("where", [(0.0, 0.0, 0.0), (3.2, -1.5, 2.4), (-2.0, 4.0, -1.9)])
def test_calibration_pose_maps_to_robot_calibration_pose(h, torso_pitch, body_kw, where):
    robot = h.make_robot(torso_pitch)
    p, q = human_at_calibration(h, h.Body(**body_kw), *where)
    mapping = CartesianMapping(calibrate(p, q, robot))
    out_p, out_q = mapping(p, q)
    np.testing.assert_allclose(out_p, robot.positions, atol=1e-12)
    same_quats(out_q, robot.quats, atol=1e-12)


@SETTINGS
@given(bodies, places, seeds, st.sampled_from([0.0, 0.15]))
def test_fast_path_matches_literal_equations(h, body_kw, where, seed, torso_pitch):
    body = h.Body(**body_kw)
    cal = calibrate(*human_at_calibration(h, body, *where), h.make_robot(torso_pitch))
    local_p, local_q = later_frames(h, body, seed)
    p, q = h.place(local_p.reshape(-1, 3), local_q.reshape(-1, 4), where[:2], where[2])
    p, q = p.reshape(-1, 6, 3), q.reshape(-1, 6, 4)
    fast_p, fast_q = CartesianMapping(cal)(p, q)
    ref_p, ref_q = map_reference(cal, p, q)
    np.testing.assert_allclose(fast_p, ref_p, atol=1e-12)
    np.testing.assert_allclose(fast_q, ref_q, atol=1e-12)


@SETTINGS
@given(bodies, places, seeds, st.floats(0.8, 1.25), st.tuples(st.floats(-3, 3), st.floats(-3, 3)))
def test_uniform_scaling_about_a_floor_point_changes_nothing(
    h, body_kw, where, seed, factor, centre_xy
):
    body, robot = h.Body(**body_kw), h.make_robot(0.15)
    cal_p, cal_q = human_at_calibration(h, body, *where)
    local_p, local_q = later_frames(h, body, seed)
    p, q = h.place(local_p.reshape(-1, 3), local_q.reshape(-1, 4), where[:2], where[2])
    centre = np.array([*centre_xy, 0.0])

    def scaled(x):
        return centre + factor * (x - centre)

    base = CartesianMapping(calibrate(cal_p, cal_q, robot))(
        p.reshape(-1, 6, 3), q.reshape(-1, 6, 4)
    )
    # The scaled operator may leave the plausible range of the pose check; the math must not care.
    bigger = CartesianMapping(calibrate(scaled(cal_p), cal_q, robot, check_pose=False))(
        scaled(p).reshape(-1, 6, 3), q.reshape(-1, 6, 4)
    )
    np.testing.assert_allclose(bigger[0], base[0], atol=1e-9)
    np.testing.assert_allclose(bigger[1], base[1], atol=1e-12)


@SETTINGS
@given(
    bodies, places, seeds, st.floats(-np.pi, np.pi), st.tuples(st.floats(-5, 5), st.floats(-5, 5))
)
def test_yaw_and_horizontal_shift_of_everything_changes_nothing(
    h, body_kw, where, seed, yaw, shift
):
    body, robot = h.Body(**body_kw), h.make_robot(0.15)
    cal_p, cal_q = human_at_calibration(h, body, *where)
    local_p, local_q = later_frames(h, body, seed)
    p, q = h.place(local_p.reshape(-1, 3), local_q.reshape(-1, 4), where[:2], where[2])
    base = CartesianMapping(calibrate(cal_p, cal_q, robot))(
        p.reshape(-1, 6, 3), q.reshape(-1, 6, 4)
    )
    # The whole capture (calibration included) turned about the vertical and moved.
    moved_cal = h.place(cal_p, cal_q, shift, yaw)
    moved_p, moved_q = h.place(p, q, shift, yaw)
    moved = CartesianMapping(calibrate(*moved_cal, robot))(
        moved_p.reshape(-1, 6, 3), moved_q.reshape(-1, 6, 4)
    )
    np.testing.assert_allclose(moved[0], base[0], atol=1e-9)
    same_quats(moved[1], base[1], atol=1e-12)


def test_batch_equals_per_frame(h):
    body = h.Body()
    mapping = CartesianMapping(
        calibrate(*human_at_calibration(h, body, 1.0, 2.0, 0.7), h.make_robot(0.15))
    )
    local_p, local_q = later_frames(h, body, seed=5, n=12)
    p, q = h.place(local_p.reshape(-1, 3), local_q.reshape(-1, 4), (1.0, 2.0), 0.7)
    p, q = p.reshape(3, 4, 6, 3), q.reshape(3, 4, 6, 4)
    batch_p, batch_q = mapping(p, q)
    assert batch_p.shape == (3, 4, 6, 3) and batch_q.shape == (3, 4, 6, 4)
    for i in range(3):
        for j in range(4):
            one_p, one_q = mapping(p[i, j], q[i, j])
            np.testing.assert_allclose(batch_p[i, j], one_p, atol=1e-14)
            np.testing.assert_allclose(batch_q[i, j], one_q, atol=1e-14)
    pose = mapping.map_pose(Pose(p, q))
    np.testing.assert_array_equal(pose.position, batch_p)


class TestKnownMotions:
    """Robot torso level at calibration, so the arm frame is the calibration frame's axes."""

    @pytest.fixture(autouse=True)
    def setup(self, h):
        self.h = h
        self.body = h.Body(pelvis_height=0.95, reach=0.62)
        self.yaw, self.xy = 2.1, (1.5, -0.7)
        self.robot = h.make_robot(0.0)
        p, q = human_at_calibration(h, self.body, *self.xy, self.yaw)
        self.mapping = CartesianMapping(calibrate(p, q, self.robot))
        self.local_p = self.body.positions()
        self.local_q = h.MOUNTS

    def map_local(self, local_p, local_q):
        return self.mapping(*self.h.place(local_p, local_q, self.xy, self.yaw))

    def test_pelvis_step_forward_scales_by_pelvis_height_ratio(self):
        moved = self.local_p.copy()
        moved[PELVIS, 0] += 0.1  # forward in the operator's own facing direction
        out_p, out_q = self.map_local(moved, self.local_q)
        s = 0.78 / 0.95
        np.testing.assert_allclose(
            out_p[PELVIS], self.robot.positions[PELVIS] + [s * 0.1, 0, 0], atol=1e-12
        )
        # The torso rides on the pelvis; the pelvis did not turn, so it moves the same.
        np.testing.assert_allclose(
            out_p[TORSO], self.robot.positions[TORSO] + [s * 0.1, 0, 0], atol=1e-12
        )

    def test_crouch_scales_height(self):
        moved = self.local_p.copy()
        moved[PELVIS, 2] -= 0.2
        out_p, _ = self.map_local(moved, self.local_q)
        np.testing.assert_allclose(out_p[PELVIS], [0, 0, 0.78 - 0.78 / 0.95 * 0.2], atol=1e-12)

    @pytest.mark.parametrize("hand", [LEFT_HAND, RIGHT_HAND])
    @pytest.mark.parametrize("direction", [[1, 0, 0], [0, 0, 1], [0, 1, 0]])
    def test_hand_motion_scales_by_arm_length_ratio(self, hand, direction):
        moved = self.local_p.copy()
        moved[hand] += 0.1 * np.asarray(direction)
        out_p, _ = self.map_local(moved, self.local_q)
        ratio = 0.38 / 0.62  # robot hand 0.38 m ahead of its pelvis; human reach 0.62 m
        expected = self.robot.positions.copy()
        expected[hand] += ratio * 0.1 * np.asarray(direction)
        np.testing.assert_allclose(out_p, expected, atol=1e-12)

    def test_turning_in_place_turns_the_robot(self):
        quarter = self.h.axis_angle([0, 0, 1], np.pi / 2)
        turned_p = self.local_p @ self.h.yaw_matrix(np.pi / 2).T
        turned_q = np.array([self.h.hamilton(quarter, m) for m in self.local_q])
        out_p, out_q = self.map_local(turned_p, turned_q)
        robot_yaw = yaw_of(self.robot.quats[PELVIS])
        assert np.isclose(yaw_of(out_q[PELVIS]), robot_yaw + np.pi / 2)
        # Hands turn rigidly about the robot pelvis's vertical axis.
        rel = self.robot.positions[[LEFT_HAND, RIGHT_HAND]] - self.robot.positions[PELVIS]
        np.testing.assert_allclose(
            out_p[[LEFT_HAND, RIGHT_HAND]] - out_p[PELVIS],
            rel @ self.h.yaw_matrix(np.pi / 2).T,
            atol=1e-12,
        )

    def test_link_rotation_passes_through_offsets(self):
        # Turning the human left hand by R in the calibration frame turns the robot hand by R
        # (applied on the world side, since q^r = q' off).
        turn = self.h.axis_angle([1.0, 0.5, -0.2], 0.8)
        quats = self.local_q.copy()
        quats[LEFT_HAND] = self.h.hamilton(turn, quats[LEFT_HAND])
        _, out_q = self.map_local(self.local_p, quats)
        same_quats(out_q[LEFT_HAND], self.h.hamilton(turn, self.robot.quats[LEFT_HAND]))
        same_quats(out_q[[PELVIS, TORSO]], self.robot.quats[[PELVIS, TORSO]])


def test_wrong_shapes_raise(h):
    mapping = CartesianMapping(calibrate(*human_at_calibration(h, h.Body()), h.make_robot()))
    with pytest.raises(ShapeError):
        mapping(np.zeros((5, 3)), np.zeros((5, 4)))
    with pytest.raises(ShapeError):
        mapping(np.zeros((2, 6, 3)), np.zeros((3, 6, 4)))


class TestHeadsetTorso:
    def test_headset_straight_above_gives_pelvis_orientation(self, h):
        pelvis_q = h.random_unit_quats(np.random.default_rng(2), 4)
        pelvis_p = np.array([[0.5, 1.0, 0.9]] * 4)
        # "Above" in the pelvis's own frame: along its z axis.
        up = np.array([_rotate(qp, [0, 0, 0.6]) for qp in pelvis_q])
        torso = torso_quat_from_headset(pelvis_p, pelvis_q, pelvis_p + up)
        same_quats(torso, pelvis_q, atol=1e-12)
        level = h.axis_angle([0, 0, 1], 0.8)
        same_quats(torso_quat_from_headset([0, 0, 1.0], level, [0, 0, 1.7]), level, atol=1e-12)

    @pytest.mark.parametrize("lean", [0.1, 0.4, -0.3])
    def test_leaning_forward_tilts_about_pelvis_y(self, h, lean):
        pelvis_q = h.axis_angle([0, 0, 1], 1.0)
        headset = _rotate(pelvis_q, [0.7 * np.sin(lean), 0.0, 0.7 * np.cos(lean)])
        torso = torso_quat_from_headset(
            [1.0, 2.0, 0.95], pelvis_q, np.add([1.0, 2.0, 0.95], headset)
        )
        same_quats(torso, quat_mul(pelvis_q, quat_from_axis_angle([0, 1, 0], lean)), atol=1e-12)


def _rotate(q, v):
    """Rotate v by q as q (0, v) q*, with the conftest-independent matrix-free formula."""
    q = np.asarray(q, float)
    w, u = q[0], q[1:]
    v = np.asarray(v, float)
    return v * (w * w - u @ u) + 2 * u * (u @ v) + 2 * w * np.cross(u, v)
