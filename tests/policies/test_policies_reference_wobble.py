"""The reference wobble of training (policies/training/reference_wobble.py).

Expected values come from elsewhere than the wobble's own code: the operator's facing from
where its hands are (arms straight forward in `turn`), the angle from the draw's formula, the
rest from the operator played as it is.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.quaternion import quat_apply, quat_conjugate, quat_mul, quat_to_axis_angle
from policies.training.config import RandomisationCfg
from policies.training.motions import MotionSource
from policies.training.reference_wobble import (
    LimbDraw,
    ReferenceWobble,
    WobbleDraw,
    draw_wobble,
)
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator


def _turn(wobbled: np.ndarray, plain: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis and signed angle of the world-frame rotation taking `plain` to `wobbled`."""
    axis, angle = quat_to_axis_angle(quat_mul(wobbled, quat_conjugate(plain)))
    return np.asarray(axis), float(angle)


def test_the_pelvis_rolls_about_the_facing_and_a_foot_pitches_about_the_left_axis():
    operator = SyntheticOperator(motion=MotionCfg(motion="turn", yaw_rate=0.5, start_yaw=0.4))
    draw = WobbleDraw(roll_rad=(0.1, 0.0, 0.0, 0.0), pitch_rad=(0.0, 0.0, 0.3, 0.0),
                      frequency_hz=(0.7, 1.0, 1.3, 1.0),
                      phase_rad=((0.2, 0.0), (0.0, 0.0), (0.0, 0.5), (0.0, 0.0)))
    wobbled = ReferenceWobble(operator, draw)
    calm = operator.motion.calibration_s + operator.motion.blend_s
    for t in (0.5, calm - 0.01):  # calibration and blend: the operator's own poses
        for got, want in zip(wobbled.tracker_poses(t), operator.tracker_poses(t), strict=True):
            np.testing.assert_allclose(got, want, atol=1e-12)
    for t in (calm + 2.0, calm + 5.3):  # faded in, the operator turned by then
        (p, q), (p0, q0) = wobbled.tracker_poses(t), operator.tracker_poses(t)
        np.testing.assert_array_equal(p, p0)
        np.testing.assert_allclose(q[[1, 2, 3, 5, 6]], q0[[1, 2, 3, 5, 6]], atol=1e-12)
        forward = 0.5 * (p0[2] + p0[3]) - p0[0]  # the hands are ahead of the pelvis
        forward = np.array([forward[0], forward[1], 0.0]) / math.hypot(*forward[:2])
        left = np.cross([0.0, 0.0, 1.0], forward)
        axis, angle = _turn(q[0], q0[0])
        expected = 0.1 * math.sin(2 * math.pi * 0.7 * t + 0.2)
        assert abs(np.dot(axis, forward)) == pytest.approx(1.0, abs=1e-6)
        assert angle * np.dot(axis, forward) == pytest.approx(expected, abs=1e-6)
        axis, angle = _turn(q[4], q0[4])
        expected = 0.3 * math.sin(2 * math.pi * 1.3 * t + 0.5)
        assert angle * np.dot(axis, left) == pytest.approx(expected, abs=1e-6)


def test_a_bend_pitches_the_torso_forward_and_the_pelvis_a_third_as_far():
    operator = SyntheticOperator(motion=MotionCfg(motion="turn", yaw_rate=0.5, start_yaw=-1.0))
    wobbled = ReferenceWobble(operator, WobbleDraw(bend_rad=0.6, bend_hz=0.25))
    t = operator.motion.calibration_s + operator.motion.blend_s + 3.1
    (_, q), (p0, q0) = wobbled.tracker_poses(t), operator.tracker_poses(t)
    forward = 0.5 * (p0[2] + p0[3]) - p0[0]
    forward = np.array([forward[0], forward[1], 0.0]) / math.hypot(*forward[:2])
    bend = 0.6 * 0.5 * (1.0 - math.cos(2 * math.pi * 0.25 * t))
    for row, expected in ((1, bend), (0, bend / 3.0)):
        axis, angle = _turn(q[row], q0[row])
        assert angle * np.dot(axis, np.cross([0.0, 0.0, 1.0], forward)) == pytest.approx(
            expected, abs=1e-6)
        # Forward: the link's own forward axis (the heading's, before the mounting) tips down.
        segment = quat_mul(q[row], quat_conjugate(operator.body.mounts[row]))
        assert quat_apply(segment, np.array([1.0, 0.0, 0.0]))[2] < -0.9 * math.sin(expected)
    with pytest.raises(ValueError, match="bend_rad"):
        WobbleDraw(bend_rad=1.5)


def test_training_wobbles_synthetic_episodes_and_bad_settings_are_refused():
    rng = np.random.default_rng(0)
    source = MotionSource("walk", "synthetic")
    assert isinstance(source.operator(rng, wobble=1.0), ReferenceWobble)
    assert isinstance(source.operator(rng, wobble=0.0), SyntheticOperator)
    assert isinstance(source.operator(None, wobble=1.0), SyntheticOperator)  # evaluation
    draws = [draw_wobble(rng, 1.5) for _ in range(200)]
    feet_pitch = np.array([d.pitch_rad[2:] for d in draws])
    trunk = np.array([d.roll_rad[:2] + d.pitch_rad[:2] for d in draws])
    assert feet_pitch.max() <= 0.75 and feet_pitch.max() > 0.6 and trunk.max() <= 0.18
    with pytest.raises(ValueError, match="0.8 rad"):
        WobbleDraw(roll_rad=(1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="4 links"):
        WobbleDraw(roll_rad=(0.0,))
    with pytest.raises(ValueError, match="reference_wobble"):
        RandomisationCfg(reference_wobble=2.0)


def test_a_twist_turns_a_foot_about_the_vertical_and_the_pelvis_takes_its_share_of_a_bend():
    operator = SyntheticOperator(motion=MotionCfg(motion="turn", yaw_rate=0.5, start_yaw=0.9))
    draw = WobbleDraw(yaw_rad=(0.0, 0.0, 0.0, 0.4), frequency_hz=(1.0, 1.0, 1.0, 0.8),
                      yaw_phase_rad=(0.0, 0.0, 0.0, 0.3), bend_rad=0.6, bend_hz=0.25,
                      pelvis_bend_share=0.6)
    wobbled = ReferenceWobble(operator, draw)
    t = operator.motion.calibration_s + operator.motion.blend_s + 2.7
    (_, q), (p0, q0) = wobbled.tracker_poses(t), operator.tracker_poses(t)
    axis, angle = _turn(q[5], q0[5])
    assert abs(axis[2]) == pytest.approx(1.0, abs=1e-6)  # about the vertical, nothing else
    assert angle * axis[2] == pytest.approx(0.4 * math.sin(2 * math.pi * 0.8 * t + 0.3),
                                            abs=1e-6)
    forward = 0.5 * (p0[2] + p0[3]) - p0[0]
    left = np.cross([0.0, 0.0, 1.0], np.array([forward[0], forward[1], 0.0]))
    bend = 0.6 * 0.5 * (1.0 - math.cos(2 * math.pi * 0.25 * t))
    axis, angle = _turn(q[0], q0[0])
    assert angle * np.dot(axis, left / np.linalg.norm(left)) == pytest.approx(0.6 * bend,
                                                                               abs=1e-6)
    # Drawn: within the documented bounds, and without a twist the same draw as before it.
    draws = [draw_wobble(np.random.default_rng(k), 1.5, twist=1.0) for k in range(200)]
    yaw = np.array([d.yaw_rad for d in draws])
    assert (yaw <= [0.1, 0.2, 0.35, 0.35]).all() and yaw[:, 2:].max() > 0.3
    share = np.array([d.pelvis_bend_share for d in draws])
    assert share.min() >= 1 / 3 and share.max() <= 1 / 3 + 0.25 and share.max() > 0.5
    plain, twisted = draw_wobble(np.random.default_rng(3), 1.5), draws[3]
    assert twisted.pitch_rad == plain.pitch_rad and twisted.bend_rad == plain.bend_rad
    assert twisted.roll_rad[1] >= plain.roll_rad[1] and plain.yaw_rad == (0.0,) * 4
    with pytest.raises(ValueError, match="pelvis_bend_share"):
        WobbleDraw(pelvis_bend_share=1.5)
    with pytest.raises(ValueError, match="reference_twist"):
        RandomisationCfg(reference_twist=2.5)
    # A twist alone still wobbles (the knobs are independent); all three at 0 do not.
    rng = np.random.default_rng(1)
    source = MotionSource("walk", "synthetic")
    assert isinstance(source.operator(rng, wobble=0.0, twist=1.0), ReferenceWobble)
    assert isinstance(source.operator(rng, wobble=0.0, twist=0.0, swing=0.0), SyntheticOperator)


def test_a_swing_turns_the_whole_operator_about_the_vertical_through_its_pelvis():
    operator = SyntheticOperator(motion=MotionCfg(motion="walk"))
    draw = WobbleDraw(swing_rad=1.1, swing_hz=0.2, swing_phase_rad=0.4)
    wobbled = ReferenceWobble(operator, draw)
    t = operator.motion.calibration_s + operator.motion.blend_s + 4.2
    (p, q), (p0, q0) = wobbled.tracker_poses(t), operator.tracker_poses(t)
    expected = 1.1 * math.sin(2 * math.pi * 0.2 * t + 0.4)
    np.testing.assert_allclose(p[0], p0[0], atol=1e-12)  # the pivot stays
    for row in range(len(p)):
        axis, angle = _turn(q[row], q0[row])
        assert angle * axis[2] == pytest.approx(expected, abs=1e-6)
        before, after = (p0[row] - p0[0])[:2], (p[row] - p0[0])[:2]
        assert np.linalg.norm(after) == pytest.approx(np.linalg.norm(before), abs=1e-9)
        if np.linalg.norm(before) > 0.05:  # planar angle between, from the positions alone
            turned = math.atan2(before[0] * after[1] - before[1] * after[0], before @ after)
            assert turned == pytest.approx(expected, abs=1e-6)
        assert p[row, 2] == pytest.approx(p0[row, 2], abs=1e-12)
    calm = operator.motion.calibration_s - 0.5
    for got, want in zip(wobbled.tracker_poses(calm), operator.tracker_poses(calm), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)
    draws = [draw_wobble(np.random.default_rng(k), 1.5, 1.5, swing=1.2) for k in range(100)]
    amplitudes = np.array([d.swing_rad for d in draws])
    assert amplitudes.max() <= 1.2 and amplitudes.max() > 1.0
    assert draws[5].yaw_rad == draw_wobble(np.random.default_rng(5), 1.5, 1.5).yaw_rad
    with pytest.raises(ValueError, match="swing_rad"):
        WobbleDraw(swing_rad=2.0)
    with pytest.raises(ValueError, match="reference_swing"):
        RandomisationCfg(reference_swing=2.0)


def test_a_facing_turns_a_walk_into_a_walk_backwards_at_the_documented_rate():
    operator = SyntheticOperator(motion=MotionCfg(motion="walk"))
    facing = -math.pi
    wobbled = ReferenceWobble(operator, WobbleDraw(facing_rad=facing))
    start = operator.motion.calibration_s + operator.motion.blend_s
    turn_s = 1.25 * math.pi  # FACING_TURN_S_PER_RAD |facing|, longer than the 1 s fade

    def walking_along_facing(poses, t: float) -> float:
        """Pelvis velocity (central difference) along the pelvis tracker's x axis [m/s]."""
        (ahead, _), (behind, _), (_, q) = poses(t + 0.05), poses(t - 0.05), poses(t)
        forward = quat_apply(q[0], [1.0, 0.0, 0.0])
        return float(forward[:2] @ ((ahead[0] - behind[0]) / 0.1)[:2])

    later = start + turn_s + 3.0
    assert walking_along_facing(operator.tracker_poses, later) > 0.2  # the walk: forwards
    assert walking_along_facing(wobbled.tracker_poses, later) < -0.2  # faced: backwards
    np.testing.assert_allclose(wobbled.tracker_poses(later)[0][0],
                               operator.tracker_poses(later)[0][0], atol=1e-12)  # same path
    # Halfway through the turn-in: the minimum-jerk profile 10u³ - 15u⁴ + 6u⁵ of the angle.
    for u in (0.25, 0.5, 0.8):
        t = start + u * turn_s
        expected = facing * (10 * u**3 - 15 * u**4 + 6 * u**5)
        (_, q), (_, q0) = wobbled.tracker_poses(t), operator.tracker_poses(t)
        axis, angle = _turn(q[2], q0[2])
        assert angle * axis[2] == pytest.approx(expected, abs=1e-6)
    # Drawn uniform within ±facing; without one, the draw and the generator are unchanged.
    draws = [draw_wobble(np.random.default_rng(k), 1.5, 1.5, 1.2, facing=3.0) for k in range(200)]
    angles = np.array([d.facing_rad for d in draws])
    assert np.abs(angles).max() <= 3.0 and angles.min() < -2.5 and angles.max() > 2.5
    plain_rng, faced_rng = np.random.default_rng(9), np.random.default_rng(9)
    plain = draw_wobble(plain_rng, 1.5, 1.5, 1.2)
    assert draw_wobble(faced_rng, 1.5, 1.5, 1.2, facing=0.0) == plain
    assert plain_rng.random() == faced_rng.random() and plain.facing_rad == 0.0
    assert draws[9].swing_rad == plain.swing_rad and draws[9].yaw_rad == plain.yaw_rad
    with pytest.raises(ValueError, match="facing_rad"):
        WobbleDraw(facing_rad=4.0)
    with pytest.raises(ValueError, match="facing"):
        draw_wobble(np.random.default_rng(0), facing=-1.0)
    with pytest.raises(ValueError, match="reference_facing"):
        RandomisationCfg(reference_facing=3.5)
    # A facing alone is a wobble of its own.
    source = MotionSource("walk", "synthetic")
    assert isinstance(source.operator(np.random.default_rng(1), wobble=0.0, facing=1.0),
                      ReferenceWobble)


def test_limbs_lower_an_arm_about_its_shoulder_roll_its_hand_and_kick_a_foot():
    """Expected values from the geometry of a straight arm, not from the wobble's code: a
    `calibration` operator holds both arms straight forward at shoulder height, so an arm
    lowered by θ puts the hand L sin θ below the shoulder and L cos θ ahead of it; the hand's
    orientation turns by θ (and its roll) about the heading's left axis; a kick at its peak
    lifts the foot by its height and moves it half as far forwards."""
    operator = SyntheticOperator(motion=MotionCfg(motion="calibration", start_yaw=0.7))
    body = operator.body
    limbs = LimbDraw(lower_rad=(0.8, 0.0), out_rad=(0.0, 0.0), roll_rad=(0.0, 0.5),
                     phase_rad=((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, math.pi / 2)),
                     frequency_hz=(0.3, 0.25), lift_m=(0.0, 0.6), lift_hz=(0.25, 0.25),
                     lift_phase_rad=(0.0, 0.0))
    moved = ReferenceWobble(operator, WobbleDraw(limbs=limbs))
    calm = operator.motion.calibration_s + operator.motion.blend_s
    for t in (0.5, calm - 0.01):  # calibration and blend: the operator's own poses
        for got, want in zip(moved.tracker_poses(t), operator.tracker_poses(t), strict=True):
            np.testing.assert_allclose(got, want, atol=1e-12)
    t = 9.0  # faded in; the right hand's roll sin(0.9·2π·0.25·t + π/2), the kick at its peak
    (p, q), (p0, q0) = moved.tracker_poses(t), operator.tracker_poses(t)
    forward = np.array([math.cos(0.7), math.sin(0.7), 0.0])
    left = np.array([-math.sin(0.7), math.cos(0.7), 0.0])
    left_shoulder_z = p0[2, 2]  # the arm is level at calibration
    lowered = p[2] - p0[2]
    assert p[2, 2] == pytest.approx(left_shoulder_z - body.arm_length_m * math.sin(0.8),
                                    abs=1e-9)
    assert np.dot(lowered, forward) == pytest.approx(
        -body.arm_length_m * (1.0 - math.cos(0.8)), abs=1e-9)
    assert np.dot(lowered, left) == pytest.approx(0.0, abs=1e-9)
    axis, angle = _turn(q[2], q0[2])
    assert abs(angle) == pytest.approx(0.8, abs=1e-9)
    np.testing.assert_allclose(axis * np.sign(angle), left, atol=1e-9)  # down: + about left
    # The right arm stays where it was; its hand rolls about the forearm (the heading's
    # forward axis) by 0.5 sin(0.9 ω t + π/2).
    np.testing.assert_allclose(p[3], p0[3], atol=1e-12)
    roll = 0.5 * math.sin(0.9 * 2.0 * math.pi * 0.25 * t + math.pi / 2)
    axis, angle = _turn(q[3], q0[3])
    assert abs(angle) == pytest.approx(abs(roll), abs=1e-9)
    np.testing.assert_allclose(axis * np.sign(angle) * np.sign(roll), forward, atol=1e-9)
    # The right foot's kick: max(0, sin(2π 0.25 t))^4 = 1 at t = 9 s.
    np.testing.assert_allclose(p[5] - p0[5], 0.6 * (0.5 * forward + [0.0, 0.0, 1.0]),
                               atol=1e-9)
    np.testing.assert_allclose(p[4], p0[4], atol=1e-12)  # no kick drawn on the left
    np.testing.assert_allclose(p[[0, 1]], p0[[0, 1]], atol=1e-12)  # trunk: its own
    # Turned out by 0.5 rad about the vertical (and lowered by 0.4): the straight left arm
    # ends at the shoulder + L (cos 0.4 (cos 0.5 forward + sin 0.5 left) - sin 0.4 up).
    out = ReferenceWobble(operator, WobbleDraw(limbs=LimbDraw(lower_rad=(0.4, 0.0),
                                                               out_rad=(0.5, 0.0))))
    (p, _), (p0, _) = out.tracker_poses(t), operator.tracker_poses(t)
    shoulder = p0[2] - body.arm_length_m * forward
    want = shoulder + body.arm_length_m * (
        math.cos(0.4) * (math.cos(0.5) * forward + math.sin(0.5) * left)
        - math.sin(0.4) * np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(p[2], want, atol=1e-9)


def test_limb_draws_stay_in_bounds_and_a_draw_without_limbs_is_unchanged():
    draws = [draw_wobble(np.random.default_rng(k), 1.5, 1.5, 1.2, 3.0, limbs=1.0).limbs
             for k in range(200)]
    lowest = min(d.lower_rad[k] - d.lower_amp_rad[k] for d in draws for k in range(2))
    highest = max(d.lower_rad[k] + d.lower_amp_rad[k] for d in draws for k in range(2))
    assert -1.2 <= lowest < -0.3 and 1.1 < highest <= 1.5  # from raised to hanging
    assert max(max(d.lift_m) for d in draws) > 0.7
    assert sum(max(d.lift_m) == 0.0 for d in draws) > 30  # half of the feet do not kick
    plain_rng, limbs_rng = np.random.default_rng(5), np.random.default_rng(5)
    plain = draw_wobble(plain_rng, 1.5, 1.5, 1.2, 3.0)
    assert draw_wobble(limbs_rng, 1.5, 1.5, 1.2, 3.0, limbs=0.0) == plain
    assert plain.limbs is None and plain_rng.random() == limbs_rng.random()
    with pytest.raises(ValueError, match="limbs"):
        draw_wobble(np.random.default_rng(0), limbs=1.5)
    with pytest.raises(ValueError, match="lowering"):
        LimbDraw(lower_rad=(1.4, 0.0), lower_amp_rad=(0.3, 0.0))
    with pytest.raises(ValueError, match="lift_m"):
        LimbDraw(lift_m=(1.5, 0.0))
    with pytest.raises(ValueError, match="reference_limbs"):
        RandomisationCfg(reference_limbs=2.0)
    source = MotionSource("walk", "synthetic")
    operator = source.operator(np.random.default_rng(1), wobble=0.0, limbs=0.5)
    assert isinstance(operator, ReferenceWobble) and operator.draw.limbs is not None
