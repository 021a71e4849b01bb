"""The Unitree G1 in MuJoCo: model, base modes, stepping, readout and joint experiments.

Knows nothing about zenoh, the console or the API.
"""

from sim.calibration_pose import calibration_link_poses, robot_calibration_pose
from sim.errors import ModelNotFoundError, SimError, UnknownJointError
from sim.g1 import (
    CALIBRATION_POSE,
    STANDING_POSE,
    TRACKED_BODIES,
    MotorSpec,
    is_indirect_drive,
    joint_group,
    motor_for_joint,
)
from sim.joint_tracking import SineTrackingCfg, SineTrackingResult, track_sine
from sim.model import BASE_MODES, G1ModelCfg, build_g1_model, build_g1_spec, load_g1_spec
from sim.render import render_keyframe
from sim.simulation import G1Sim

__all__ = [
    "BASE_MODES",
    "CALIBRATION_POSE",
    "G1ModelCfg",
    "G1Sim",
    "ModelNotFoundError",
    "MotorSpec",
    "STANDING_POSE",
    "SimError",
    "SineTrackingCfg",
    "SineTrackingResult",
    "TRACKED_BODIES",
    "UnknownJointError",
    "build_g1_model",
    "build_g1_spec",
    "calibration_link_poses",
    "is_indirect_drive",
    "joint_group",
    "load_g1_spec",
    "motor_for_joint",
    "render_keyframe",
    "robot_calibration_pose",
    "track_sine",
]
