"""Pose (SE(3)) group axioms and consistency with 4x4 homogeneous matrices."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import Pose, ShapeError

SETTINGS = settings(max_examples=25, deadline=None)
seeds = st.integers(0, 2**32 - 1)


def random_pose(seed, shape=(5,)):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=shape + (4,))
    return Pose(rng.normal(size=shape + (3,)), q / np.linalg.norm(q, axis=-1, keepdims=True))


def assert_pose_close(a: Pose, b: Pose, atol=1e-12):
    np.testing.assert_allclose(a.position, b.position, atol=atol)
    np.testing.assert_allclose(np.abs(np.sum(a.quat * b.quat, -1)), 1.0, atol=atol)


@SETTINGS
@given(seeds)
def test_compose_with_inverse_is_identity(seed):
    a = random_pose(seed)
    assert_pose_close(a.compose(a.inverse()), Pose.identity(5))
    assert_pose_close(a.inverse() @ a, Pose.identity(5))


@SETTINGS
@given(seeds)
def test_associativity(seed):
    a, b, c = random_pose(seed), random_pose(seed + 1), random_pose(seed + 2)
    assert_pose_close((a @ b) @ c, a @ (b @ c))


@SETTINGS
@given(seeds)
def test_matches_homogeneous_matrices(seed):
    a, b = random_pose(seed), random_pose(seed + 1)
    # Composition and inversion agree with matrix products and matrix inversion.
    np.testing.assert_allclose((a @ b).as_matrix(), a.as_matrix() @ b.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(a.inverse().as_matrix(), np.linalg.inv(a.as_matrix()), atol=1e-12)
    points = np.random.default_rng(seed).normal(size=(5, 3))
    homogeneous = np.concatenate([points, np.ones((5, 1))], axis=-1)
    expected = np.einsum("nij,nj->ni", a.as_matrix(), homogeneous)[:, :3]
    np.testing.assert_allclose(a.apply(points), expected, atol=1e-12)
    assert_pose_close(Pose.from_matrix(a.as_matrix()), a)


@SETTINGS
@given(seeds)
def test_relative_to(seed):
    a, frame = random_pose(seed), random_pose(seed + 1)
    rel = a.relative_to(frame)
    assert_pose_close(rel, frame.inverse() @ a)
    assert_pose_close(frame @ rel, a)


def test_identity_shapes_and_broadcast():
    assert Pose.identity().shape == ()
    assert Pose.identity((2, 3)).position.shape == (2, 3, 3)
    a = random_pose(1, (4, 1))
    b = random_pose(2, (1, 6))
    assert (a @ b).shape == (4, 6)
    # One quaternion shared by a batch of positions broadcasts at construction.
    assert Pose(np.zeros((7, 3)), [1.0, 0, 0, 0]).quat.shape == (7, 4)


def test_indexing_keeps_components():
    a = random_pose(3, (4, 6))
    assert a[0].shape == (6,)
    assert a[1, 2].shape == ()
    assert a[..., 2].shape == (4,)
    assert a[:, [0, 3]].shape == (4, 2)
    np.testing.assert_array_equal(a[2, 5].quat, a.quat[2, 5])
    assert len(a) == 4


def test_immutable_and_validated():
    a = random_pose(4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.position = np.zeros((5, 3))
    with pytest.raises(ValueError):
        a.position[0, 0] = 1.0
    with pytest.raises(ShapeError):
        Pose(np.zeros((2, 3)), np.zeros((3, 4)))
    with pytest.raises(ShapeError):
        Pose(np.zeros(4), np.zeros(4))
