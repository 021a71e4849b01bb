"""LeRobot's names for the G1's joints, for exports a LeRobot G1 robot can deploy from.

LeRobot 0.6.1's `unitree_g1` robot (`lerobot/robots/unitree_g1/g1_utils.py`, `G1_29_JointIndex`)
names the 29 motors `kLeftHipPitch` ... `kRightWristYaw` in Unitree's motor order; its observation
and action features are `<motor>.q` (joint angle [rad]) and its low-level state also carries
`<motor>.dq` and `<motor>.tau`. Our model names the same joints `left_hip_pitch_joint` ...; the
mapping below goes by name, never by position, so a model with another actuator order still
lands in LeRobot's order. `make lerobot-check` compares `LEROBOT_G1_MOTORS` with LeRobot's enum.
"""

from __future__ import annotations

import numpy as np

from recordings.errors import RecordingError

__all__ = ["LEROBOT_G1_MOTORS", "lerobot_g1_order", "lerobot_motor_name"]

LEROBOT_G1_MOTORS: tuple[str, ...] = (
    "kLeftHipPitch", "kLeftHipRoll", "kLeftHipYaw", "kLeftKnee", "kLeftAnklePitch",
    "kLeftAnkleRoll",
    "kRightHipPitch", "kRightHipRoll", "kRightHipYaw", "kRightKnee", "kRightAnklePitch",
    "kRightAnkleRoll",
    "kWaistYaw", "kWaistRoll", "kWaistPitch",
    "kLeftShoulderPitch", "kLeftShoulderRoll", "kLeftShoulderYaw", "kLeftElbow",
    "kLeftWristRoll", "kLeftWristPitch", "kLeftWristYaw",
    "kRightShoulderPitch", "kRightShoulderRoll", "kRightShoulderYaw", "kRightElbow",
    "kRightWristRoll", "kRightWristPitch", "kRightWristYaw",
)
"""LeRobot's G1 motor names in its motor order (index = Unitree motor index)."""


def lerobot_motor_name(joint_name: str) -> str:
    """`left_hip_pitch_joint` -> `kLeftHipPitch` (the name LeRobot's G1 robot uses)."""
    stem = joint_name.removesuffix("_joint")
    return "k" + "".join(part.capitalize() for part in stem.split("_"))


def lerobot_g1_order(joint_names: list[str]) -> np.ndarray:
    """Indices that take arrays in `joint_names` order to LeRobot's G1 motor order.

    Returns:
        (29,) int array `order` with `values[..., order]` in `LEROBOT_G1_MOTORS` order.

    Raises:
        RecordingError: The joints are not the G1's 29 (the message lists what does not map).
    """
    motors = [lerobot_motor_name(n) for n in joint_names]
    unknown = [n for n, m in zip(joint_names, motors, strict=True)
               if m not in LEROBOT_G1_MOTORS]
    missing = sorted(set(LEROBOT_G1_MOTORS) - set(motors))
    if unknown or missing or len(motors) != len(LEROBOT_G1_MOTORS):
        raise RecordingError(
            "joint naming lerobot_g1 needs the G1's 29 joints; "
            + (f"not a G1 joint: {', '.join(unknown[:5])}" if unknown else "")
            + ("; " if unknown and missing else "")
            + (f"missing: {', '.join(missing[:5])}" if missing else "")
            + (f" ({len(unknown)} unknown, {len(missing)} missing)"
               if len(unknown) > 5 or len(missing) > 5 else ""))
    return np.array([motors.index(m) for m in LEROBOT_G1_MOTORS])
