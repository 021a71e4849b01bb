"""Shared fixtures for the controller tests: a synthetic robot and a parametric human body.

The robot's numbers are G1-like but invented here; the controller never sees real model data in
these tests. Helpers are exposed as session fixtures (plain functions would need this folder to
be a package, which would shadow the real ``controller`` package under pytest's rootdir import).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from controller import RobotCalibrationPose


def axis_angle(axis, angle) -> np.ndarray:
    """Unit quaternion from the half-angle formula, written out here (not the library's)."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def hamilton(a, b) -> np.ndarray:
    """Single Hamilton product via the scalar/vector form, independent of quat_mul."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    w = a[0] * b[0] - a[1:] @ b[1:]
    v = a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])
    return np.concatenate([[w], v])


def make_robot(torso_pitch: float = 0.0) -> RobotCalibrationPose:
    """G1-like calibration pose: standing at the origin facing +x, arms straight forward."""
    positions = np.array(
        [
            [0.0, 0.0, 0.78],
            [-0.004, 0.0, 0.824],
            [0.38, 0.13, 1.10],
            [0.38, -0.13, 1.10],
            [-0.026, 0.118, 0.044],
            [-0.026, -0.118, 0.044],
        ]
    )
    quats = np.array(
        [
            [1.0, 0.0, 0.0, 0.0],
            axis_angle([0, 1, 0], torso_pitch) if torso_pitch else [1.0, 0.0, 0.0, 0.0],
            axis_angle([0.3, 1.0, -0.2], 1.2),  # wrist links roll the palms inwards
            axis_angle([-0.3, 1.0, 0.2], 1.2),
            axis_angle([0.0, 1.0, 0.0], 0.1),
            axis_angle([0.1, 1.0, 0.0], 0.1),
        ]
    )
    return RobotCalibrationPose(positions, quats)


@dataclass(frozen=True)
class Body:
    """A parametric human standing in the calibration pose, in its own frame (x fwd, z up)."""

    pelvis_height: float = 0.95
    shoulder_height: float = 1.40
    shoulder_half_width: float = 0.19
    reach: float = 0.62  # hand forward of the pelvis, arms straight forward [m]
    foot_half_spread: float = 0.12

    def positions(self) -> np.ndarray:
        return np.array(
            [
                [0.0, 0.0, self.pelvis_height],
                [0.03, 0.0, self.pelvis_height + 0.3],
                [self.reach, self.shoulder_half_width, self.shoulder_height],
                [self.reach, -self.shoulder_half_width, self.shoulder_height],
                [0.03, self.foot_half_spread, 0.08],
                [0.03, -self.foot_half_spread, 0.08],
            ]
        )


def random_unit_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def place(local_positions, local_quats, origin_xy, yaw):
    """Put body-frame poses into the capture volume: rotate by ``yaw`` and shift."""
    p = np.asarray(local_positions) @ yaw_matrix(yaw).T
    p = p + np.array([origin_xy[0], origin_xy[1], 0.0])
    q_yaw = axis_angle([0, 0, 1], yaw)
    q = np.array([hamilton(q_yaw, qi) for qi in np.reshape(local_quats, (-1, 4))])
    return p, q.reshape(np.shape(local_quats))


class Helpers:
    axis_angle = staticmethod(axis_angle)
    yaw_matrix = staticmethod(yaw_matrix)
    hamilton = staticmethod(hamilton)
    make_robot = staticmethod(make_robot)
    random_unit_quats = staticmethod(random_unit_quats)
    place = staticmethod(place)
    Body = Body
    # Fixed, arbitrary tracker mountings: what the captured orientation of each link is when the
    # body link itself is level and faces forward.
    MOUNTS = random_unit_quats(np.random.default_rng(7), 6)


@pytest.fixture(scope="session")
def h() -> type[Helpers]:
    return Helpers
