"""Facts about the Unitree G1 (29 DoF, rev 1.0) that the model XML does not carry.

Motor numbers are Unitree's specifications as used by mjlab (DESIGN.md, "The G1 model"). Joint
angles here *define* poses (standing, calibration); every length or height derived from them is
computed from the model's kinematics, never typed in.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROBOT_NAME = "unitree_g1"
MODEL_ENTRY = "g1_mjlab"

# Tracked links in the project's link order (pelvis, torso, hands, feet).
TRACKED_BODIES: tuple[str, ...] = (
    "pelvis",
    "torso_link",
    "left_wrist_yaw_link",
    "right_wrist_yaw_link",
    "left_ankle_roll_link",
    "right_ankle_roll_link",
)


@dataclass(frozen=True)
class MotorSpec:
    """One Unitree motor type.

    Attributes:
        name: Unitree's motor name.
        effort_limit: Peak torque in [N m].
        armature: Reflected rotor inertia in [kg m^2].
        velocity_limit: In [rad/s].
    """

    name: str
    effort_limit: float
    armature: float
    velocity_limit: float


MOTOR_5020 = MotorSpec("5020", 25.0, 0.003610, 37.0)
MOTOR_7520_14 = MotorSpec("7520-14", 88.0, 0.010178, 32.0)
MOTOR_7520_22 = MotorSpec("7520-22", 139.0, 0.025102, 20.0)
MOTOR_4010 = MotorSpec("4010", 5.0, 0.00425, 22.0)
MOTOR_2X5020 = MotorSpec("2x5020", 50.0, 0.00722, 37.0)

# Regexes over joint names; the first match wins.
_MOTOR_BY_PATTERN: tuple[tuple[str, MotorSpec], ...] = (
    (r"shoulder_(pitch|roll|yaw)_joint$", MOTOR_5020),
    (r"elbow_joint$", MOTOR_5020),
    (r"wrist_roll_joint$", MOTOR_5020),
    (r"wrist_(pitch|yaw)_joint$", MOTOR_4010),
    (r"hip_(pitch|yaw)_joint$", MOTOR_7520_14),
    (r"waist_yaw_joint$", MOTOR_7520_14),
    (r"hip_roll_joint$", MOTOR_7520_22),
    (r"knee_joint$", MOTOR_7520_22),
    (r"waist_(roll|pitch)_joint$", MOTOR_2X5020),
    (r"ankle_(pitch|roll)_joint$", MOTOR_2X5020),
)

# Two motors through a linkage: the paper (and its code) keep velocity feedforward off on them.
INDIRECT_DRIVE_PATTERN = r"(ankle_(pitch|roll)|waist_(roll|pitch))_joint$"

JOINT_GROUP_PATTERNS: dict[str, str] = {
    "legs": r"(hip|knee|ankle)_",
    "waist": r"waist_",
    "arms": r"(shoulder|elbow|wrist)_",
}


def motor_for_joint(joint_name: str) -> MotorSpec:
    """The motor that drives `joint_name`."""
    for pattern, motor in _MOTOR_BY_PATTERN:
        if re.search(pattern, joint_name):
            return motor
    raise KeyError(f"no G1 motor is known for joint {joint_name!r}")


def joint_group(joint_name: str) -> str:
    """'arms', 'legs' or 'waist'."""
    for group, pattern in JOINT_GROUP_PATTERNS.items():
        if re.search(pattern, joint_name):
            return group
    raise KeyError(f"joint {joint_name!r} is in no group")


def is_indirect_drive(joint_name: str) -> bool:
    """Whether the joint is driven through a linkage (ankles, waist roll/pitch)."""
    return re.search(INDIRECT_DRIVE_PATTERN, joint_name) is not None


def _mirrored(left: dict[str, float], flip: tuple[str, ...]) -> dict[str, float]:
    """Both sides' joint angles from the left side's, negating the joints in `flip` on the right."""
    pose = {}
    for name, value in left.items():
        pose[f"left_{name}_joint"] = value
        pose[f"right_{name}_joint"] = -value if name in flip else value
    return pose


_LATERAL = ("hip_roll", "hip_yaw", "ankle_roll", "shoulder_roll", "shoulder_yaw", "wrist_roll",
            "wrist_yaw")

# A pose the robot holds under PD (DESIGN.md): slightly bent knees, arms relaxed.
STANDING_POSE: dict[str, float] = _mirrored(
    {"hip_pitch": -0.1, "knee": 0.3, "ankle_pitch": -0.2, "shoulder_pitch": 0.2,
     "shoulder_roll": 0.2, "elbow": 1.28},
    flip=_LATERAL,
)

# The calibration pose of DESIGN.md: upright, feet under the hips, both arms straight forward at
# shoulder height. On the G1 the elbow is straight at +pi/2; a shoulder roll of 0.28 rad makes the
# arms parallel (at 0 they converge in front of the chest). Legs as in the standing pose, so the
# robot can hold the calibration pose it is asked to reproduce.
CALIBRATION_POSE: dict[str, float] = _mirrored(
    {"hip_pitch": -0.1, "knee": 0.3, "ankle_pitch": -0.2, "shoulder_pitch": -1.5707963267948966,
     "shoulder_roll": 0.28, "elbow": 1.5707963267948966},
    flip=_LATERAL,
)
