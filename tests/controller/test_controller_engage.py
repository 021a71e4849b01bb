"""Soft engage's math (controller/engage.py): the minimum-jerk profile, slerp and the blend."""

from __future__ import annotations

import numpy as np
import pytest

from controller.engage import EngageBlend, hand_gap, minimum_jerk, slerp
from controller.errors import ParameterError
from controller.quaternion import quat_angle_between, quat_from_axis_angle


def test_minimum_jerk_starts_and_ends_at_rest():
    tau = np.linspace(0.0, 1.0, 2001)
    s = minimum_jerk(tau)
    h = tau[1] - tau[0]
    velocity = np.gradient(s, h)
    assert s[0] == 0.0 and s[-1] == 1.0 and minimum_jerk(0.5) == pytest.approx(0.5)
    assert np.all(np.diff(s) >= 0.0)  # never turns back
    # By hand, s' = 30τ²(1−τ)²: zero with a zero slope (s'' = 60τ(1−τ)(1−2τ)) at both ends,
    # 15/8 at τ = 1/2. Finite differences of the implementation must agree.
    np.testing.assert_allclose(velocity[1:-1], 30 * tau[1:-1]**2 * (1 - tau[1:-1])**2, atol=1e-5)
    assert abs(velocity[0]) < 1e-5 and abs(velocity[-1]) < 1e-5
    assert velocity.max() == pytest.approx(15.0 / 8.0, rel=1e-4)
    assert minimum_jerk(-1.0) == 0.0 and minimum_jerk(3.0) == 1.0


def test_slerp_turns_at_a_constant_rate_along_the_shorter_arc():
    a = quat_from_axis_angle([0.0, 0.0, 1.0], 0.2)
    b = quat_from_axis_angle([0.3, 1.0, 0.0], 1.4)
    total = float(quat_angle_between(a, b))
    for s in (0.0, 0.25, 0.5, 0.9, 1.0):
        q = slerp(a, b, s)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        assert float(quat_angle_between(a, q)) == pytest.approx(s * total, abs=1e-9)
        assert float(quat_angle_between(q, b)) == pytest.approx((1 - s) * total, abs=1e-9)
    # −b is the same rotation: the path is the same short one, not the long way round.
    np.testing.assert_allclose(quat_angle_between(slerp(a, -b, 0.5), slerp(a, b, 0.5)), 0.0,
                               atol=1e-9)
    np.testing.assert_allclose(slerp(a, a, 0.3), a, atol=1e-12)  # equal ends: no 0/0


def test_the_blend_goes_from_the_robot_pose_onto_the_moving_target():
    rng = np.random.default_rng(0)
    start_p = rng.normal(size=(6, 3))
    start_q = np.tile([1.0, 0.0, 0.0, 0.0], (6, 1))
    blend = EngageBlend(start_p, start_q, start_s=10.0, duration_s=2.0)
    target_q = np.tile(quat_from_axis_angle([1.0, 0.0, 0.0], 0.6), (6, 1))
    p0, q0, s0 = blend.targets(10.0, start_p + 1.0, target_q)
    np.testing.assert_allclose(p0, start_p)
    np.testing.assert_allclose(q0, start_q)
    assert s0 == 0.0 and not blend.done(10.0)
    # Midway: half of the way (s(1/2) = 1/2) towards where the target is *now*.
    moved = start_p + 3.0
    p1, q1, s1 = blend.targets(11.0, moved, target_q)
    np.testing.assert_allclose(p1, start_p + 1.5)
    np.testing.assert_allclose(quat_angle_between(q1, start_q), 0.3, atol=1e-9)
    p2, _, s2 = blend.targets(12.0, moved, target_q)
    np.testing.assert_allclose(p2, moved)
    assert blend.done(12.0)
    assert s2 == 1.0
    with pytest.raises(ParameterError, match="positive"):
        EngageBlend(start_p, start_q, start_s=0.0, duration_s=0.0)


def test_hand_gap_names_the_hand_further_away():
    robot = np.zeros((6, 3))
    target = np.zeros((6, 3))
    target[3] = [0.0, 0.3, 0.4]  # right hand (LINK_NAMES order)
    target[2] = [0.1, 0.0, 0.0]
    gap, hand = hand_gap(robot, target)
    assert hand == "right hand" and gap == pytest.approx(0.5)
