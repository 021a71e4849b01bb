"""Calibration: derived constants, refusal of bad poses with actionable messages, persistence."""

import json

import numpy as np
import pytest

from controller import (
    LEFT_FOOT,
    LEFT_HAND,
    PELVIS,
    RIGHT_FOOT,
    RIGHT_HAND,
    CalibrationError,
    CartesianMapping,
    MappingCalibration,
    RobotCalibrationPose,
    calibrate,
    calibration_frame,
    check_calibration_pose,
)


def sample(h, body=None, x=1.2, y=-0.4, yaw=0.9, edit=None):
    """A human calibration sample, optionally edited in the body frame before placing it."""
    p = (body or h.Body()).positions()
    if edit is not None:
        edit(p)
    return h.place(p, h.MOUNTS, (x, y), yaw)


def problems_of(p, q):
    return "\n".join(check_calibration_pose(p, q))


class TestDerivedConstants:
    def test_robot_constants(self, h):
        robot = h.make_robot()
        # Read off make_robot's numbers: level pelvis and torso.
        assert robot.pelvis_height == 0.78
        np.testing.assert_allclose(robot.pelvis_to_torso, [-0.004, 0.0, 0.044], atol=1e-15)
        np.testing.assert_allclose(robot.arm_lengths, [0.38, 0.38])
        np.testing.assert_allclose(robot.shoulders, [[0, 0.13, 0.32], [0, -0.13, 0.32]], atol=1e-15)
        np.testing.assert_allclose(robot.foot_positions[:, 1], [0.118, -0.118])

    def test_robot_constants_with_pitched_torso(self, h):
        robot = h.make_robot(torso_pitch=0.2)
        # Hand offset (0.38, +-0.13, 0.32) seen from a frame pitched by 0.2 rad about y.
        c, s = np.cos(0.2), np.sin(0.2)
        np.testing.assert_allclose(robot.arm_lengths, [c * 0.38 - s * 0.32] * 2, atol=1e-12)
        np.testing.assert_allclose(robot.shoulders[:, 2], [s * 0.38 + c * 0.32] * 2, atol=1e-12)

    def test_human_constants(self, h):
        body = h.Body(pelvis_height=0.9, shoulder_height=1.35, shoulder_half_width=0.2, reach=0.6)
        p, q = sample(h, body, x=-2.0, y=3.0, yaw=-2.5)
        cal = calibrate(p, q, h.make_robot())
        np.testing.assert_allclose(cal.origin, [-2.0, 3.0, 0.0], atol=1e-12)
        assert np.isclose(cal.heading, -2.5)
        assert np.isclose(cal.human_pelvis_height, 0.9)
        assert np.isclose(cal.scale, 0.78 / 0.9)
        np.testing.assert_allclose(cal.human_arm_lengths, [0.6, 0.6], atol=1e-12)
        np.testing.assert_allclose(
            cal.human_shoulders, [[0, 0.2, 0.45], [0, -0.2, 0.45]], atol=1e-12
        )
        # delta = robot foot - s * human foot (in the calibration frame).
        human_feet = body.positions()[[LEFT_FOOT, RIGHT_FOOT]]
        expected = h.make_robot().positions[[LEFT_FOOT, RIGHT_FOOT]] - 0.78 / 0.9 * human_feet
        np.testing.assert_allclose(cal.foot_deltas, expected, atol=1e-12)

    def test_heading_comes_from_the_arms_not_the_pelvis_tracker(self, h):
        p, q = sample(h, yaw=1.3)
        origin, heading = calibration_frame(p)
        assert np.isclose(heading, 1.3)
        # A pelvis tracker mounted any which way (q[PELVIS] is arbitrary) does not matter, and
        # turning only the pelvis tracker changes nothing either.
        q2 = q.copy()
        q2[PELVIS] = h.axis_angle([0, 0, 1], 0.4)
        assert np.isclose(calibration_frame(p)[1], calibrate(p, q2, h.make_robot()).heading)


class TestRefusals:
    def test_good_poses_pass(self, h):
        for body in (
            h.Body(),
            h.Body(pelvis_height=0.85, shoulder_height=1.2, reach=0.5),
            h.Body(pelvis_height=1.1, shoulder_height=1.65, reach=0.75),
        ):
            assert check_calibration_pose(*sample(h, body)) == []

    def test_arms_down(self, h):
        def arms_down(p):
            p[[LEFT_HAND, RIGHT_HAND], 0] = 0.05
            p[[LEFT_HAND, RIGHT_HAND], 2] = 0.75

        p, q = sample(h, edit=arms_down)
        with pytest.raises(CalibrationError) as info:
            calibrate(p, q, h.make_robot())
        message = str(info.value)
        assert "left hand is" in message and "below shoulder height" in message
        assert "raise both arms straight forward to shoulder height" in message
        assert "hands are not in front of the body" in message
        assert len(info.value.problems) >= 3

    def test_arms_half_raised(self, h):
        def half(p):
            p[[LEFT_HAND, RIGHT_HAND], 2] -= 0.3

        # Expected shoulder height 1.45 * 0.95 = 1.3775 m; hands at 1.40 - 0.30 = 1.10 m.
        message = problems_of(*sample(h, edit=half))
        assert "left hand is 0.28 m below shoulder height (about 1.38 m" in message
        assert "right hand is 0.28 m below shoulder height" in message
        assert "not in front" not in message

    def test_absent_pelvis(self, h):
        def absent(p):
            p[PELVIS] = 0.0  # an unassigned rigid body often streams as the origin

        with pytest.raises(CalibrationError) as info:
            calibrate(*sample(h, x=0.0, y=0.0, edit=absent), h.make_robot())
        message = str(info.value)
        assert "pelvis height 0.00 m is implausible (expected 0.6-1.3 m)" in message
        assert "is the pelvis tracker assigned to the right body" in message

    def test_pelvis_and_foot_swapped(self, h):
        def swap(p):
            p[[PELVIS, LEFT_FOOT]] = p[[LEFT_FOOT, PELVIS]]

        with pytest.raises(CalibrationError) as info:
            calibrate(*sample(h, edit=swap), h.make_robot())
        message = str(info.value)
        assert "pelvis height 0.08 m is implausible" in message
        assert "left foot is 0.95 m above the floor" in message

    def test_non_finite(self, h):
        p, q = sample(h)
        p[LEFT_HAND, 1] = np.nan
        q[RIGHT_FOOT, 0] = np.inf
        with pytest.raises(CalibrationError, match="NaN or infinite") as info:
            calibrate(p, q, h.make_robot(), check_pose=False)
        assert "left_hand position" in str(info.value)
        assert "right_foot orientation" in str(info.value)

    def test_non_unit_quaternion(self, h):
        p, q = sample(h)
        q[LEFT_HAND] *= 0.5
        assert "left_hand quaternion has norm 0.500" in problems_of(p, q)

    def test_swapped_hands_and_feet(self, h):
        p, q = sample(h)
        p[[LEFT_HAND, RIGHT_HAND]] = p[[RIGHT_HAND, LEFT_HAND]]
        p[[LEFT_FOOT, RIGHT_FOOT]] = p[[RIGHT_FOOT, LEFT_FOOT]]
        message = problems_of(p, q)
        assert "are the hand trackers swapped?" in message
        assert "are the foot trackers swapped?" in message

    def test_feet_not_under_hips(self, h):
        def lunge(p):
            p[LEFT_FOOT, 0] = 0.6

        assert "feet are not under the hips (left foot +0.60 m forward" in problems_of(
            *sample(h, edit=lunge)
        )

    def test_unequal_arms(self, h):
        def short_right(p):
            p[RIGHT_HAND, 0] = 0.62 * 0.65

        assert "the two arm lengths differ by 35%" in problems_of(*sample(h, edit=short_right))

    def test_check_pose_false_accepts_sloppy_pose(self, h):
        def sloppy(p):
            p[[LEFT_HAND, RIGHT_HAND], 2] -= 0.4

        p, q = sample(h, edit=sloppy)
        with pytest.raises(CalibrationError):
            calibrate(p, q, h.make_robot())
        assert calibrate(p, q, h.make_robot(), check_pose=False).human_arm_lengths[0] > 0

    def test_wrong_shape(self, h):
        with pytest.raises(CalibrationError, match=r"shape \(6, 3\)"):
            calibrate(np.zeros((5, 3)), np.zeros((6, 4)), h.make_robot())

    def test_robot_pose_off_origin(self, h):
        robot = h.make_robot()
        positions = robot.positions + [0.1, 0.0, 0.0]
        with pytest.raises(CalibrationError, match="must stand at the origin"):
            RobotCalibrationPose(positions, robot.quats)


class TestPersistence:
    def test_json_round_trip_maps_identically(self, h):
        p, q = sample(h)
        cal = calibrate(p, q, h.make_robot(0.15))
        loaded = MappingCalibration.from_dict(json.loads(json.dumps(cal.to_dict())))
        frames = p + np.random.default_rng(1).normal(scale=0.1, size=(10, 6, 3))
        quats = np.broadcast_to(q, (10, 6, 4))
        a = CartesianMapping(cal)(frames, quats)
        b = CartesianMapping(loaded)(frames, quats)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        assert cal.to_dict()["version"] == 1

    @pytest.fixture
    def data(self, h):
        return calibrate(*sample(h), h.make_robot()).to_dict()

    def test_missing_key(self, data):
        del data["foot_deltas"]
        with pytest.raises(CalibrationError, match="missing key 'foot_deltas'"):
            MappingCalibration.from_dict(data)

    def test_wrong_shape(self, data):
        data["offsets"] = data["offsets"][:5]
        with pytest.raises(
            CalibrationError, match=r"'offsets' has shape \(5, 4\), expected \(6, 4\)"
        ):
            MappingCalibration.from_dict(data)

    def test_non_finite_and_non_numeric(self, data):
        data["scale"] = float("nan")
        data["origin"] = ["a", "b", "c"]
        with pytest.raises(CalibrationError) as info:
            MappingCalibration.from_dict(data)
        assert "'scale' contains NaN" in str(info.value)
        assert "'origin' is not numeric" in str(info.value)

    def test_unknown_key_version_and_robot(self, data):
        with pytest.raises(CalibrationError, match="unknown key 'extra'"):
            MappingCalibration.from_dict({**data, "extra": 1})
        with pytest.raises(CalibrationError, match="version 2 is not supported"):
            MappingCalibration.from_dict({**data, "version": 2})
        with pytest.raises(CalibrationError, match="'robot'"):
            MappingCalibration.from_dict({**data, "robot": {"positions": []}})

    def test_inconsistent_scale(self, data):
        data["scale"] = data["scale"] * 1.01
        with pytest.raises(CalibrationError, match="'scale' must equal"):
            MappingCalibration.from_dict(data)
