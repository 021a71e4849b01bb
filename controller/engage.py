"""Soft engage: link targets that travel from the robot's pose to the operator's over a set time.

When control engages (after calibration, Resume or a source switch) the operator's mapped pose
can be far from where the robot stands. Handing it to the policy in one tick makes the joints
jump at the PD law's full stiffness, with the velocity feedforward of that jump on top. Instead,
each link target starts at the robot's link pose and moves onto the (moving) mapped target:

    x(t) = (1 − s) x_robot(t₀) + s x_mapped(t),  R(t) = slerp(R_robot(t₀), R_mapped(t), s),

with s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = (t − t₀)/T, the minimum-jerk profile (zero velocity and
acceleration at both ends, so the target's own motion starts and ends smoothly). The velocity
feedforward is scaled by the same s: its q̇_t would otherwise carry the blend's own speed at
full weight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.errors import ParameterError
from controller.links import LEFT_HAND, RIGHT_HAND

__all__ = ["EngageBlend", "hand_gap", "minimum_jerk", "slerp"]


def minimum_jerk(tau) -> np.ndarray:
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ for τ clipped to [0, 1]; s(0) = 0, s(1) = 1, s' = s'' = 0 at both
    ends. Any shape; dimensionless."""
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return t**3 * (10.0 + t * (-15.0 + 6.0 * t))


def slerp(a, b, s) -> np.ndarray:
    """Spherical interpolation of unit quaternions (w, x, y, z) along the shorter arc.

    Args:
        a, b: Quaternions, shape (..., 4), unit norm.
        s: Fraction from a (0) to b (1), scalar or shape (...).

    Returns:
        Unit quaternions, shape (..., 4).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0.0, -b, b)  # q and −q are one rotation: take the shorter way
    dot = np.abs(dot)
    s = np.asarray(s, dtype=float)[..., None] if np.ndim(s) else float(s)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-6  # nearly equal: linear interpolation is exact to first order
    safe = np.where(near, 1.0, sin_theta)
    wa = np.where(near, 1.0 - s, np.sin((1.0 - s) * theta) / safe)
    wb = np.where(near, s, np.sin(s * theta) / safe)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def hand_gap(robot_positions, target_positions) -> tuple[float, str]:
    """The larger of the two hands' distances between the robot's links and the targets [m], and
    which hand ("left hand" or "right hand"). Positions of shape (6, 3) in [m]."""
    robot = np.asarray(robot_positions, dtype=float)
    target = np.asarray(target_positions, dtype=float)
    gaps = {name: float(np.linalg.norm(robot[i] - target[i]))
            for name, i in (("left hand", LEFT_HAND), ("right hand", RIGHT_HAND))}
    name = max(gaps, key=lambda k: gaps[k])
    return gaps[name], name


@dataclass(frozen=True)
class EngageBlend:
    """A blend from the robot's link poses at `start_s` onto the mapped targets over
    `duration_s`.

    Attributes:
        start_positions: The robot's link positions when control engaged, shape (6, 3), in [m].
        start_quats: Its link orientations (w, x, y, z), shape (6, 4).
        start_s: When control engaged [s, simulated time].
        duration_s: The blend's length T [s]; > 0.
    """

    start_positions: np.ndarray
    start_quats: np.ndarray
    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        if not self.duration_s > 0.0:
            raise ParameterError(f"engage duration must be positive, got {self.duration_s} s")

    def progress(self, time_s: float) -> float:
        """s in [0, 1] at `time_s` [s]: 1 once the blend is over."""
        return float(minimum_jerk((time_s - self.start_s) / self.duration_s))

    def done(self, time_s: float) -> bool:
        return time_s - self.start_s >= self.duration_s

    def targets(self, time_s: float, target_positions, target_quats, *,
                orientations: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
        """The blended link targets at `time_s` and the blend's s.

        Args:
            time_s: Now [s, simulated time].
            target_positions: The operator's mapped link positions now, shape (6, 3), in [m].
            target_quats: Their orientations (w, x, y, z), shape (6, 4).
            orientations: Blend the orientations too; False returns `target_quats` as they are.

        Returns:
            Positions (6, 3) [m], quaternions (6, 4), and s (dimensionless).
        """
        s = self.progress(time_s)
        positions = (1.0 - s) * self.start_positions + s * np.asarray(target_positions, float)
        quats = (slerp(self.start_quats, target_quats, s) if orientations
                 else np.asarray(target_quats, dtype=float))
        return positions, quats, s
