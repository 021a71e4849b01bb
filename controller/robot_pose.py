"""The robot's link poses in its calibration pose, and the constants read from them.

The sim/ side computes these poses by forward kinematics of the model standing at the origin in
the calibration pose; the controller never hard-codes robot numbers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.errors import CalibrationError
from controller.links import LEFT_FOOT, LEFT_HAND, PELVIS, RIGHT_FOOT, RIGHT_HAND, TORSO
from controller.quaternion import quat_to_matrix

__all__ = ["RobotCalibrationPose"]

HANDS = [LEFT_HAND, RIGHT_HAND]
FEET = [LEFT_FOOT, RIGHT_FOOT]
MIN_LENGTH = 0.05  # [m]; shorter pelvis heights or arm lengths make the ratios meaningless


def checked_array(name: str, value: Any, shape: tuple[int, ...], problems: list[str]) -> np.ndarray:
    """Convert ``value``, appending a problem (and returning NaNs) when it does not fit."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        problems.append(f"'{name}' is not numeric")
        return np.full(shape, np.nan)
    if arr.shape != shape:
        problems.append(f"'{name}' has shape {arr.shape}, expected {shape}")
        return np.full(shape, np.nan)
    if not np.all(np.isfinite(arr)):
        problems.append(f"'{name}' contains NaN or infinite values")
    arr.flags.writeable = False
    return arr


def unit_quats(name: str, quats: np.ndarray, problems: list[str], tol: float) -> np.ndarray:
    norms = np.linalg.norm(quats, axis=-1, keepdims=True)
    if np.all(np.isfinite(norms)) and np.any(np.abs(norms - 1.0) > tol):
        problems.append(f"'{name}' must hold unit quaternions (w, x, y, z); norms {norms.ravel()}")
    # Renormalise only what is visibly off, so that a saved and reloaded calibration keeps its
    # exact bits (dividing a unit quaternion by its norm again can change the last digit).
    off = np.abs(norms - 1.0) > 1e-12
    out = np.where(off & (norms > 0.0), quats / np.where(norms > 0.0, norms, 1.0), quats)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class RobotCalibrationPose:
    """The robot's six link poses in its calibration pose, from the model's forward kinematics.

    The robot stands at the origin (pelvis at (0, 0, z_r)) facing +x, upright with both arms
    straight forward, as the human does when calibrating.

    Attributes:
        positions: Link positions in the world frame, shape (6, 3), in [m], order ``LINK_NAMES``.
        quats: Link orientations (w, x, y, z), shape (6, 4).

    Raises:
        CalibrationError: If the arrays have the wrong shape, are not finite, the quaternions are
            not unit, the pelvis is not above the origin, or a hand is not in front of the torso.
    """

    positions: np.ndarray
    quats: np.ndarray

    def __post_init__(self) -> None:
        problems: list[str] = []
        p = checked_array("positions", self.positions, (6, 3), problems)
        q = unit_quats(
            "quats", checked_array("quats", self.quats, (6, 4), problems), problems, 1e-6
        )
        if not problems:
            if np.hypot(p[PELVIS, 0], p[PELVIS, 1]) > 1e-3:
                problems.append(
                    f"robot calibration pose must stand at the origin, but its pelvis is at x, y "
                    f"= {p[PELVIS, 0]:.4f}, {p[PELVIS, 1]:.4f} m: put the floating base at "
                    "(0, 0, z) before forward kinematics"
                )
            if p[PELVIS, 2] < MIN_LENGTH:
                problems.append(f"robot pelvis height {p[PELVIS, 2]:.3f} m is not above the floor")
        if problems:
            raise CalibrationError(["robot calibration pose: " + m for m in problems])
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "quats", q)
        if np.any(self.arm_lengths < MIN_LENGTH):
            raise CalibrationError(
                f"robot calibration pose: hands are not in front of the torso (forward reach "
                f"{self.arm_lengths} m): compute it with both arms straight forward"
            )

    @property
    def pelvis_height(self) -> float:
        """z_r: the pelvis height [m]."""
        return float(self.positions[PELVIS, 2])

    @property
    def pelvis_to_torso(self) -> np.ndarray:
        """p_diff = R_pelvis^T (p_torso - p_pelvis): torso offset in the pelvis frame, (3,) [m]."""
        r_pelvis = quat_to_matrix(self.quats[PELVIS])
        return (self.positions[TORSO] - self.positions[PELVIS]) @ r_pelvis

    @property
    def foot_positions(self) -> np.ndarray:
        """Standing foot positions (left, right), shape (2, 3), in [m]."""
        return self.positions[FEET].copy()

    @property
    def hands_in_torso(self) -> np.ndarray:
        """r = R_torso^T (p_hand - p_pelvis) per side (left, right), shape (2, 3), in [m]."""
        r_torso = quat_to_matrix(self.quats[TORSO])
        return (self.positions[HANDS] - self.positions[PELVIS]) @ r_torso

    @property
    def shoulders(self) -> np.ndarray:
        """sh_r = (0, r_y, r_z) per side, shape (2, 3), in [m]."""
        return self.hands_in_torso * np.array([0.0, 1.0, 1.0])

    @property
    def arm_lengths(self) -> np.ndarray:
        """l_r = r_x per side, shape (2,), in [m]."""
        return self.hands_in_torso[:, 0]

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of plain lists."""
        return {"positions": self.positions.tolist(), "quats": self.quats.tolist()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RobotCalibrationPose:
        """Inverse of :meth:`to_dict`; raises CalibrationError naming what is wrong."""
        if not isinstance(data, Mapping) or set(data) != {"positions", "quats"}:
            raise CalibrationError("'robot' must be a mapping with exactly 'positions' and 'quats'")
        return cls(data["positions"], data["quats"])
