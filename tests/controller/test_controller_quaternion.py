"""Quaternion algebra against independent constructions (Rodrigues, scalar/vector products)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import (
    ParameterError,
    matrix_to_quat,
    quat_align_vectors,
    quat_angle_between,
    quat_apply,
    quat_conjugate,
    quat_from_axis_angle,
    quat_from_rotvec,
    quat_from_xyzw,
    quat_from_yaw,
    quat_inverse,
    quat_left_matrix,
    quat_mul,
    quat_normalize,
    quat_right_matrix,
    quat_to_axis_angle,
    quat_to_matrix,
    quat_to_rot6d,
    quat_to_rotvec,
    quat_to_xyzw,
    yaw_of,
)

SETTINGS = settings(max_examples=25, deadline=None)
seeds = st.integers(0, 2**32 - 1)


def rodrigues(axis, angle):
    """R = I + sin(t) K + (1 - cos(t)) K^2, independent of the quaternion code."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def random_quats(seed, n=8):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def same_rotation(a, b, atol=1e-12):
    np.testing.assert_allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=atol)


@SETTINGS
@given(seeds)
def test_product_composes_rotation_matrices(seed):
    a, b = random_quats(seed, 5), random_quats(seed + 1, 5)
    np.testing.assert_allclose(
        quat_to_matrix(quat_mul(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-12
    )


@SETTINGS
@given(seeds)
def test_product_is_associative(seed):
    a, b, c = random_quats(seed, 3)
    np.testing.assert_allclose(quat_mul(quat_mul(a, b), c), quat_mul(a, quat_mul(b, c)), atol=1e-12)


@SETTINGS
@given(seeds)
def test_left_and_right_matrices(seed):
    p, q = random_quats(seed, 2)
    np.testing.assert_allclose(quat_left_matrix(q) @ p, quat_mul(q, p), atol=1e-14)
    np.testing.assert_allclose(quat_right_matrix(q) @ p, quat_mul(p, q), atol=1e-14)


def test_identity_and_inverse():
    q = random_quats(3, 6)
    identity = np.array([1.0, 0, 0, 0])
    np.testing.assert_allclose(
        quat_mul(q, quat_conjugate(q)), np.tile(identity, (6, 1)), atol=1e-14
    )
    # The inverse also works for non-unit quaternions, the conjugate does not.
    scaled = 2.5 * q
    np.testing.assert_allclose(
        quat_mul(scaled, quat_inverse(scaled)), np.tile(identity, (6, 1)), atol=1e-14
    )
    np.testing.assert_allclose(quat_mul(identity, q), q)


def test_normalize():
    q = np.array([[0.0, 3.0, 0.0, 4.0]])
    np.testing.assert_allclose(quat_normalize(q), [[0.0, 0.6, 0.0, 0.8]])
    with pytest.raises(ParameterError):
        quat_normalize([0.0, 0.0, 0.0, 0.0])


@SETTINGS
@given(seeds)
def test_apply_equals_matrix_vector_product(seed):
    q = random_quats(seed, 7)
    v = np.random.default_rng(seed).normal(size=(7, 3))
    np.testing.assert_allclose(
        quat_apply(q, v), np.einsum("nij,nj->ni", quat_to_matrix(q), v), atol=1e-12
    )


@pytest.mark.parametrize(
    "axis, angle",
    [
        ([1, 0, 0], 0.3),
        ([0, 1, 0], -1.2),
        ([0, 0, 1], np.pi / 2),
        ([1, 2, 3], 2.9),
        ([1, -1, 0], 0),
    ],
)
def test_axis_angle_matches_rodrigues(axis, angle):
    q = quat_from_axis_angle(axis, angle)
    np.testing.assert_allclose(quat_to_matrix(q), rodrigues(axis, angle), atol=1e-14)
    np.testing.assert_allclose(
        quat_from_rotvec(np.asarray(axis) / np.linalg.norm(axis) * angle), q, atol=1e-14
    )


@SETTINGS
@given(seeds)
def test_matrix_round_trips(seed):
    q = random_quats(seed, 10)
    back = matrix_to_quat(quat_to_matrix(q))
    same_rotation(back, q)
    assert np.all(back[:, 0] >= 0.0)
    # The other way, from matrices built without quaternions (QR gives orthonormal frames).
    m, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(10, 3, 3)))
    m = m * np.sign(np.linalg.det(m))[:, None, None]
    np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(m)), m, atol=1e-12)


@pytest.mark.parametrize("angle", [np.pi, np.pi - 1e-9, np.pi - 1e-5, 3.0])
@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 2, -2], [-0.3, 0.1, 0.9]])
def test_matrix_to_quat_near_half_turn(axis, angle):
    m = rodrigues(axis, angle)
    q = matrix_to_quat(m)
    unit = np.asarray(axis, float) / np.linalg.norm(axis)
    expected = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * unit])
    same_rotation(q, expected, atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(q), m, atol=1e-12)


@SETTINGS
@given(seeds)
def test_axis_angle_and_rotvec_round_trip(seed):
    q = random_quats(seed, 6)
    axis, angle = quat_to_axis_angle(q)
    assert np.all((angle >= 0) & (angle <= np.pi))
    same_rotation(quat_from_axis_angle(axis, angle), q)
    same_rotation(quat_from_rotvec(quat_to_rotvec(q)), q)


def test_rotvec_small_angles_and_identity():
    r = np.array([[1e-9, -2e-9, 3e-10], [0.0, 0.0, 0.0]])
    q = quat_from_rotvec(r)
    np.testing.assert_allclose(quat_to_rotvec(q), r, atol=1e-20)
    axis, angle = quat_to_axis_angle([1.0, 0, 0, 0])
    assert angle == 0.0 and np.allclose(axis, [1, 0, 0])


def test_xyzw_conversion():
    np.testing.assert_array_equal(quat_from_xyzw([0.1, 0.2, 0.3, 0.9]), [0.9, 0.1, 0.2, 0.3])
    q = random_quats(5, 4)
    np.testing.assert_array_equal(quat_from_xyzw(quat_to_xyzw(q)), q)


@pytest.mark.parametrize("yaw", [-3.0, -1.0, 0.0, 0.5, 2.0, np.pi])
def test_yaw(yaw):
    assert np.isclose(yaw_of(quat_from_yaw(yaw)), yaw)
    # A pitch and roll applied in the body frame after the yaw do not change the heading of x
    # (atan2 of the rotated x axis, computed here from the matrix).
    tilted = quat_mul(quat_from_yaw(yaw), quat_from_axis_angle([0.2, 1.0, 0.0], 0.7))
    x_axis = quat_to_matrix(tilted)[:, 0]
    assert np.isclose(yaw_of(tilted), np.arctan2(x_axis[1], x_axis[0]))
    np.testing.assert_allclose(
        quat_to_matrix(quat_from_yaw(yaw)), rodrigues([0, 0, 1], yaw), atol=1e-14
    )


def test_angle_between():
    q = random_quats(11, 5)
    np.testing.assert_allclose(quat_angle_between(q, -q), 0.0, atol=1e-7)
    for angle in (0.0, 0.4, 2.0, np.pi):
        turned = quat_mul(q, quat_from_axis_angle([1.0, -2.0, 0.5], angle))
        np.testing.assert_allclose(quat_angle_between(q, turned), angle, atol=1e-7)
        np.testing.assert_allclose(quat_angle_between(q, -turned), angle, atol=1e-7)


@SETTINGS
@given(seeds)
def test_align_vectors(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(2, 6, 3))
    q = quat_align_vectors(a, b)
    unit_a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    unit_b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    np.testing.assert_allclose(quat_apply(q, unit_a), unit_b, atol=1e-12)
    # Minimal: the rotation angle is the angle between the directions, about a x b.
    _, angle = quat_to_axis_angle(q)
    np.testing.assert_allclose(angle, np.arccos(np.sum(unit_a * unit_b, -1)), atol=1e-7)
    np.testing.assert_allclose(np.sum(q[:, 1:] * a, -1), 0.0, atol=1e-12)


@pytest.mark.parametrize("a", [[0, 0, 1], [1, 0, 0], [0.3, -0.5, 0.8], [0, 1, 1e-9]])
def test_align_vectors_antiparallel_and_parallel(a):
    a = np.asarray(a, float)
    q = quat_align_vectors(a, -2.0 * a)
    np.testing.assert_allclose(quat_apply(q, a), -a, atol=1e-12)
    assert np.isclose(quat_to_axis_angle(q)[1], np.pi)
    np.testing.assert_allclose(quat_align_vectors(a, 3.0 * a), [1, 0, 0, 0], atol=1e-15)
    with pytest.raises(ParameterError):
        quat_align_vectors(a, np.zeros(3))


def test_rot6d():
    np.testing.assert_allclose(quat_to_rot6d([1.0, 0, 0, 0]), [1, 0, 0, 0, 1, 0])
    # A quarter turn about z takes x to y and y to -x.
    q = quat_from_axis_angle([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(quat_to_rot6d(q), [0, 1, 0, -1, 0, 0], atol=1e-15)
    m = rodrigues([1, 2, 3], 1.1)
    np.testing.assert_allclose(quat_to_rot6d(matrix_to_quat(m)), m[:, :2].T.ravel(), atol=1e-14)
