"""Tracking errors on tiny examples computed by hand."""

import numpy as np
import pytest

from controller import (
    LEFT_HAND,
    PELVIS,
    RIGHT_HAND,
    ParameterError,
    TrackingErrors,
    link_errors,
    tracking_errors,
)

TARGET_P = np.array(
    [[0, 0, 1.0], [0, 0, 1.2], [0.4, 0.2, 1.3], [0.4, -0.2, 1.3], [0, 0.1, 0.05], [0, -0.1, 0.05]]
)
IDENTITY = np.tile([1.0, 0, 0, 0], (6, 1))


def quat_x(angle):
    return np.array([np.cos(angle / 2), np.sin(angle / 2), 0, 0])


def quat_z(angle):
    return np.array([np.cos(angle / 2), 0, 0, np.sin(angle / 2)])


def test_hand_computed_example():
    # Robot: everything 0.1 m off along x, the left hand another 5 cm up, the right hand turned
    # by 0.2 rad about x. Pelvis orientations equal, so the pelvis frames differ by the shift.
    robot_p = TARGET_P + [0.1, 0.0, 0.0]
    robot_p[LEFT_HAND, 2] += 0.05
    robot_q = IDENTITY.copy()
    robot_q[RIGHT_HAND] = quat_x(0.2)
    errors = tracking_errors(robot_p, robot_q, TARGET_P, IDENTITY)
    assert np.isclose(errors.E_pos, (5 * 0.1 + np.hypot(0.1, 0.05)) / 6)
    assert np.isclose(errors.E_l_pos, 0.05 / 5)  # five links besides the pelvis
    assert np.isclose(errors.E_l_rot, 0.2 / 5)
    assert errors.as_dict() == {
        "E_pos": errors.E_pos,
        "E_l_pos": errors.E_l_pos,
        "E_l_rot": errors.E_l_rot,
    }


def test_local_errors_ignore_a_rigid_motion_of_the_whole_robot():
    # Robot = target turned 0.7 rad about z through the origin and shifted: local errors vanish,
    # the global error is the mean displacement computed directly.
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    robot_p = TARGET_P @ rot.T + [0.3, -0.2, 0.0]
    robot_q = np.tile(quat_z(0.7), (6, 1))
    errors = tracking_errors(robot_p, robot_q, TARGET_P, IDENTITY)
    assert np.isclose(errors.E_l_pos, 0.0, atol=1e-12)
    assert np.isclose(errors.E_l_rot, 0.0, atol=1e-7)
    assert np.isclose(errors.E_pos, np.mean(np.linalg.norm(robot_p - TARGET_P, axis=1)))


def test_pelvis_rotation_error_shows_in_local_positions():
    # Robot pelvis turned by 90 degrees about z; the left hand target is 0.4 m ahead, 0.2 m left
    # of the pelvis, so seen from the turned pelvis it is at (0.2, -0.4): error |(0.2, 0.6)|.
    robot_q = IDENTITY.copy()
    robot_q[PELVIS] = quat_z(np.pi / 2)
    _, local_pos, local_rot = link_errors(TARGET_P, robot_q, TARGET_P, IDENTITY)
    assert np.isclose(local_pos[LEFT_HAND], np.hypot(0.2, 0.6))
    assert np.isclose(local_rot[LEFT_HAND], np.pi / 2)
    assert local_pos[PELVIS] == 0.0 and np.isclose(local_rot[PELVIS], 0.0)


def test_link_selection_and_batches():
    robot_p = np.broadcast_to(TARGET_P + [0.0, 0.0, 0.02], (4, 3, 6, 3))
    robot_q = np.broadcast_to(IDENTITY, (4, 3, 6, 4))
    errors = tracking_errors(
        robot_p,
        robot_q,
        np.broadcast_to(TARGET_P, (4, 3, 6, 3)),
        robot_q,
        links=["left_hand", RIGHT_HAND],
    )
    assert errors == TrackingErrors(E_pos=pytest.approx(0.02), E_l_pos=0.0, E_l_rot=0.0)
    only_pelvis = tracking_errors(TARGET_P + 0.1, IDENTITY, TARGET_P, IDENTITY, links=[PELVIS])
    assert np.isclose(only_pelvis.E_pos, np.sqrt(3) * 0.1)
    assert only_pelvis.E_l_pos == 0.0
    with pytest.raises(ParameterError):
        tracking_errors(TARGET_P, IDENTITY, TARGET_P, IDENTITY, links=["head"])
