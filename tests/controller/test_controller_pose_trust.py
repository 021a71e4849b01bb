"""A calibration that can be trusted: a heading that an off-centre pelvis tracker does not turn,
hands that must be level, an operator who must hold still (controller/pose_check.py)."""

from __future__ import annotations

import numpy as np
import pytest

from controller import PELVIS, RIGHT_HAND, CalibrationError, calibrate, calibration_frame
from controller.pose_check import MAX_STILL_DEVIATION, check_calibration_pose, check_stillness

BODIES = dict(short=dict(pelvis_height=0.85, shoulder_height=1.2, reach=0.5),
              medium=dict(),
              tall=dict(pelvis_height=1.1, shoulder_height=1.65, reach=0.75))


def sample(h, body, yaw, edit=None, mounts=None):
    p = body.positions()
    if edit is not None:
        edit(p)
    return h.place(p, h.MOUNTS if mounts is None else mounts, (0.7, -1.1), yaw)


@pytest.mark.parametrize("size", BODIES)
@pytest.mark.parametrize("offset_m", [-0.05, 0.03, 0.08])
def test_an_off_centre_pelvis_tracker_does_not_turn_the_heading(h, size, offset_m):
    # The true heading is the yaw the body was placed with (by construction, independent of the
    # code under test). The pelvis → hands direction would be off by atan(offset / reach), ~3.8
    # degrees for 3 cm; the issue allows 0.5 degrees per 3 cm.
    body = h.Body(**BODIES[size])
    yaw = 2.2

    def off_centre(p):
        p[PELVIS, 1] += offset_m

    p, q = sample(h, body, yaw, off_centre)
    heading = calibration_frame(p)[1]
    allowed = np.radians(0.5) * abs(offset_m) / 0.03
    assert abs(np.angle(np.exp(1j * (heading - yaw)))) <= allowed
    pelvis_to_hands = p[[2, 3]].mean(axis=0) - p[PELVIS]
    old = np.arctan2(pelvis_to_hands[1], pelvis_to_hands[0])
    assert abs(np.angle(np.exp(1j * (old - yaw)))) > 2 * allowed  # the old way did turn it
    # Trackers mounted any other way (other orientations) change nothing: positions only.
    other = h.random_unit_quats(np.random.default_rng(11), 6)
    assert calibrate(*sample(h, body, yaw, off_centre, other), h.make_robot()).heading == \
        pytest.approx(heading)


@pytest.mark.parametrize("size", BODIES)
def test_the_correct_pose_is_accepted_for_three_body_sizes(h, size):
    p, q = sample(h, h.Body(**BODIES[size]), yaw=-0.7)
    assert check_calibration_pose(p, q) == []
    assert calibrate(p, q, h.make_robot()).heading == pytest.approx(-0.7)


def test_a_hand_lower_than_the_other_is_refused_with_how_much(h):
    def low_right(p):
        p[RIGHT_HAND, 2] -= 0.097  # the case: accepted before

    problems = check_calibration_pose(*sample(h, h.Body(), 0.4, low_right))
    assert any("right hand 9.7 cm lower than the left: raise it" in m for m in problems), problems
    with pytest.raises(CalibrationError, match="9.7 cm lower"):
        calibrate(*sample(h, h.Body(), 0.4, low_right), h.make_robot())


def test_arms_out_to_the_sides_are_not_forward(h):
    def t_pose(p):  # hands at shoulder height, straight out sideways
        for i, side in ((2, 1.0), (3, -1.0)):
            p[i, 0], p[i, 1] = 0.0, side * 0.75

    problems = check_calibration_pose(*sample(h, h.Body(), 1.0, t_pose))
    assert any("not in front of the body" in m for m in problems), problems


def _window(rng, moving_link=None, speed_mps=0.0, duration_s=0.6, rate_hz=50.0):
    times = np.arange(0.0, duration_s, 1.0 / rate_hz)
    base = rng.normal(size=(6, 3))
    positions = base + rng.normal(scale=0.002, size=(len(times), 6, 3))  # a person's sway
    if moving_link is not None:
        positions[:, moving_link, 2] += speed_mps * times
    return times, positions


def test_stillness_refuses_a_moving_hand_and_says_which():
    rng = np.random.default_rng(3)
    assert check_stillness(*_window(rng)) == []
    # 0.3 m/s over the 0.5 s window: 15 cm travelled, 7.5 cm from the window's mean at its ends.
    problems = check_stillness(*_window(rng, RIGHT_HAND, 0.3))
    assert len(problems) == 1 and "hold still" in problems[0]
    assert "right hand 7.5 cm" in problems[0] and "left hand" not in problems[0]
    # Just under the allowed deviation passes: 2·MAX / 0.5 s, a little slower.
    slow = 0.9 * 2 * MAX_STILL_DEVIATION / 0.5
    assert check_stillness(*_window(rng, RIGHT_HAND, slow)) == []


def test_stillness_needs_half_a_second_of_frames():
    rng = np.random.default_rng(4)
    problems = check_stillness(*_window(rng, duration_s=0.2))
    assert problems and "hold the pose still for 0.5 s" in problems[0]
    assert check_stillness(np.zeros(0), np.zeros((0, 6, 3))) == [
        "no frames yet: is the streamer running?"]
