"""One-shot calibration of the Cartesian mapping (paper Sec. II-B, "One-shot Calibration").

The human stands in the calibration pose once; from that single sample and the robot's link poses
in the same pose this module derives every constant of the mapping (:mod:`controller.mapping`):

* the calibration frame C (floor point under the pelvis, operator heading), in which every human
  pose is expressed: ``p' = R_C^T (p - o_C)``, ``q' = q_C^-1 * q``;
* per-link rotational offsets ``off_i = (q'_i,cal)^-1 * q^r_i,cal``;
* the pelvis height ratio ``s = z_r / z_h`` and the fixed foot offsets
  ``delta_k = p^r_k,cal - s p'_k,cal``;
* per side, shoulder anchors and arm lengths of human (``sh_h``, ``l_h``) and robot (``sh_r``,
  ``l_r``), measured in the frame at the pelvis with the robot's calibration torso rotation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from controller.errors import CalibrationError
from controller.links import PELVIS, TORSO
from controller.pose_check import calibration_frame, check_calibration_pose, finite_problems
from controller.quaternion import quat_conjugate, quat_from_yaw, quat_mul, quat_to_matrix
from controller.robot_pose import (
    FEET,
    HANDS,
    MIN_LENGTH,
    RobotCalibrationPose,
    checked_array,
    unit_quats,
)

__all__ = ["CALIBRATION_VERSION", "MappingCalibration", "calibrate"]

CALIBRATION_VERSION = 1


# Array fields of MappingCalibration and their shapes (scalars have shape ()).
_SHAPES: dict[str, tuple[int, ...]] = {
    "origin": (3,),
    "heading": (),
    "scale": (),
    "human_pelvis_height": (),
    "robot_pelvis_height": (),
    "offsets": (6, 4),
    "foot_deltas": (2, 3),
    "pelvis_to_torso": (3,),
    "human_shoulders": (2, 3),
    "human_arm_lengths": (2,),
    "robot_shoulders": (2, 3),
    "robot_arm_lengths": (2,),
    "human_positions": (6, 3),
    "human_quats": (6, 4),
}


@dataclass(frozen=True, eq=False)
class MappingCalibration:
    """Every parameter of the Cartesian mapping, fixed by one calibration.

    Attributes:
        origin: o_C, the floor point under the human pelvis at calibration, (3,) [m].
        heading: Yaw of the calibration frame C about +z [rad] (the operator's facing direction).
        scale: s = z_r / z_h, pelvis height ratio.
        human_pelvis_height: z_h, the human pelvis height in C at calibration [m].
        robot_pelvis_height: z_r [m].
        offsets: off_i = (q'_i,cal)^-1 * q^r_i,cal per link, (6, 4).
        foot_deltas: delta_k = p^r_k,cal - s p'_k,cal for (left, right) foot, (2, 3) [m].
        pelvis_to_torso: p_diff, torso position in the robot pelvis frame, (3,) [m].
        human_shoulders: sh_h = (0, h_y, h_z) per side, (2, 3) [m].
        human_arm_lengths: l_h = h_x per side, (2,) [m].
        robot_shoulders: sh_r per side, (2, 3) [m].
        robot_arm_lengths: l_r per side, (2,) [m].
        human_positions: The human calibration sample in the world frame, (6, 3) [m].
        human_quats: Its orientations (w, x, y, z), normalised, (6, 4).
        robot: The robot calibration pose the constants were read from.
    """

    origin: np.ndarray
    heading: float
    scale: float
    human_pelvis_height: float
    robot_pelvis_height: float
    offsets: np.ndarray
    foot_deltas: np.ndarray
    pelvis_to_torso: np.ndarray
    human_shoulders: np.ndarray
    human_arm_lengths: np.ndarray
    robot_shoulders: np.ndarray
    robot_arm_lengths: np.ndarray
    human_positions: np.ndarray
    human_quats: np.ndarray
    robot: RobotCalibrationPose

    def __post_init__(self) -> None:
        problems: list[str] = []
        for name, shape in _SHAPES.items():
            value = checked_array(name, getattr(self, name), shape, problems)
            object.__setattr__(self, name, float(value) if shape == () else value)
        if not isinstance(self.robot, RobotCalibrationPose):
            problems.append("'robot' must be a RobotCalibrationPose")
        if not problems:
            for name in ("offsets", "human_quats"):
                object.__setattr__(
                    self, name, unit_quats(name, getattr(self, name), problems, 1e-6)
                )
            lengths = {
                "human_pelvis_height": self.human_pelvis_height,
                "robot_pelvis_height": self.robot_pelvis_height,
                "human_arm_lengths": float(np.min(self.human_arm_lengths)),
                "robot_arm_lengths": float(np.min(self.robot_arm_lengths)),
            }
            problems += [
                f"'{k}' must be at least {MIN_LENGTH} m"
                for k, v in lengths.items()
                if v < MIN_LENGTH
            ]
            ratio = self.robot_pelvis_height / max(self.human_pelvis_height, MIN_LENGTH)
            if not math.isclose(self.scale, ratio, rel_tol=1e-9):
                problems.append("'scale' must equal robot_pelvis_height / human_pelvis_height")
        if problems:
            raise CalibrationError(["invalid mapping calibration: " + m for m in problems])

    @property
    def frame_quat(self) -> np.ndarray:
        """q_C, orientation of the calibration frame in the world, (4,)."""
        return quat_from_yaw(self.heading)

    @property
    def arm_scales(self) -> np.ndarray:
        """l_r / l_h per side, (2,)."""
        return self.robot_arm_lengths / self.human_arm_lengths

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict (plain lists and floats) with a ``"version"`` key."""
        out: dict[str, Any] = {"version": CALIBRATION_VERSION}
        for name in _SHAPES:
            value = getattr(self, name)
            out[name] = value.tolist() if isinstance(value, np.ndarray) else float(value)
        out["robot"] = self.robot.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MappingCalibration:
        """Rebuild a calibration from :meth:`to_dict` output.

        Raises:
            CalibrationError: Listing every missing or unknown key, wrong shape, non-numeric or
                non-finite value, or an unsupported version.
        """
        if not isinstance(data, Mapping):
            raise CalibrationError(f"a calibration must be a mapping, got {type(data).__name__}")
        if data.get("version") != CALIBRATION_VERSION:
            raise CalibrationError(
                f"calibration version {data.get('version')!r} is not supported by this build "
                f"(expected {CALIBRATION_VERSION}): recalibrate"
            )
        expected = {f.name for f in fields(cls)}
        problems = [f"missing key '{k}'" for k in sorted(expected - set(data))]
        problems += [f"unknown key '{k}'" for k in sorted(set(data) - expected - {"version"})]
        if problems:
            raise CalibrationError(["invalid mapping calibration: " + m for m in problems])
        # Any: the fields differ in type by name (floats and arrays); __post_init__ converts
        # and checks each one again.
        values: dict[str, Any] = {
            name: checked_array(name, data[name], shape, problems)
            for name, shape in _SHAPES.items()
        }
        if problems:
            raise CalibrationError(["invalid mapping calibration: " + m for m in problems])
        return cls(**values, robot=RobotCalibrationPose.from_dict(data["robot"]))


def calibrate(
    human_positions, human_quats, robot: RobotCalibrationPose, check_pose: bool = True
) -> MappingCalibration:
    """Compute the mapping calibration from one human sample in the calibration pose.

    Args:
        human_positions: Human link positions in the world frame (Z up, floor z = 0), shape
            (6, 3), in [m], order ``LINK_NAMES``.
        human_quats: Human link orientations (w, x, y, z), shape (6, 4). In VR, substitute
            :func:`controller.mapping.torso_quat_from_headset` for the torso first.
        robot: The robot's link poses in the same pose.
        check_pose: Run :func:`check_calibration_pose` first and refuse an implausible pose.

    Returns:
        The calibration.

    Raises:
        CalibrationError: Listing every problem found, in words an operator can act on.
    """
    try:
        p = np.array(human_positions, dtype=float)
        q = np.array(human_quats, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"calibration sample is not numeric: {exc}") from exc
    if p.shape != (6, 3) or q.shape != (6, 4):
        raise CalibrationError(check_calibration_pose(p, q))
    # Without the pose check, still refuse what no arithmetic can use.
    problems = check_calibration_pose(p, q) if check_pose else finite_problems(p, q)
    if problems:
        raise CalibrationError(problems)
    norms = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norms < 1e-6):
        raise CalibrationError("a quaternion is zero: check the tracker orientations")
    q = q / norms

    origin, heading = calibration_frame(p)
    frame_quat = quat_from_yaw(heading)
    local_p = (p - origin) @ quat_to_matrix(frame_quat)
    local_q = quat_mul(quat_conjugate(frame_quat), q)
    offsets = quat_mul(quat_conjugate(local_q), robot.quats)

    z_h = local_p[PELVIS, 2]
    if z_h < MIN_LENGTH:
        raise CalibrationError(
            f"pelvis height {z_h:.3f} m is not above the floor: is the pelvis tracker assigned?"
        )
    scale = robot.pelvis_height / z_h
    # The frame at the pelvis with the mapped torso rotation, which at calibration is the
    # robot's torso rotation, measures human and robot arms alike.
    hands = (local_p[HANDS] - local_p[PELVIS]) @ quat_to_matrix(robot.quats[TORSO])
    if np.any(hands[:, 0] < MIN_LENGTH):
        raise CalibrationError(
            "hands are not in front of the body: stretch both arms straight forward"
        )
    return MappingCalibration(
        origin=origin,
        heading=heading,
        scale=scale,
        human_pelvis_height=z_h,
        robot_pelvis_height=robot.pelvis_height,
        offsets=offsets,
        foot_deltas=robot.foot_positions - scale * local_p[FEET],
        pelvis_to_torso=robot.pelvis_to_torso,
        human_shoulders=hands * np.array([0.0, 1.0, 1.0]),
        human_arm_lengths=hands[:, 0],
        robot_shoulders=robot.shoulders,
        robot_arm_lengths=robot.arm_lengths,
        human_positions=p,
        human_quats=q,
        robot=robot,
    )
