"""The Unitree G1 in MuJoCo: model, base modes, stepping, readout and joint experiments.

Knows nothing about zenoh, the console or the API.
"""

from sim.calibration_pose import calibration_link_poses, robot_calibration_pose
from sim.delay_experiment import DelayExperimentCfg, run_delay_experiment, write_rows_json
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
from sim.impedance import (
    ImpedanceCalibration,
    ImpedanceCalibrationCfg,
    calibrate_impedance,
    distal_to_proximal,
    gains_from_calibration,
    measure_effective_inertia,
)
from sim.impedance_gains import (
    GainsFileError,
    ImpedanceGains,
    JointImpedance,
    default_gains_path,
    g1_model_identity,
    gains_for,
    load_gains,
    save_gains,
)
from sim.joint_tracking import SineTrackingCfg, SineTrackingResult, target_sequence, track_sine
from sim.model import (
    BASE_MODES,
    G1ModelCfg,
    build_g1_model,
    build_g1_spec,
    load_g1_spec,
    shared_g1_model,
)
from sim.oscillation import DampedMode, dominant_mode
from sim.pd_rollout import PDRollout, g1_pd_model, pd_servo_spec
from sim.plots import plot_calibration, plot_delay
from sim.render import render_keyframe
from sim.simulation import G1Sim

__all__ = [
    "BASE_MODES",
    "CALIBRATION_POSE",
    "DampedMode",
    "DelayExperimentCfg",
    "G1ModelCfg",
    "G1Sim",
    "GainsFileError",
    "ImpedanceCalibration",
    "ImpedanceCalibrationCfg",
    "ImpedanceGains",
    "JointImpedance",
    "ModelNotFoundError",
    "MotorSpec",
    "PDRollout",
    "STANDING_POSE",
    "SimError",
    "SineTrackingCfg",
    "SineTrackingResult",
    "TRACKED_BODIES",
    "UnknownJointError",
    "build_g1_model",
    "shared_g1_model",
    "build_g1_spec",
    "calibrate_impedance",
    "calibration_link_poses",
    "default_gains_path",
    "distal_to_proximal",
    "dominant_mode",
    "g1_model_identity",
    "g1_pd_model",
    "gains_for",
    "gains_from_calibration",
    "is_indirect_drive",
    "joint_group",
    "load_g1_spec",
    "load_gains",
    "measure_effective_inertia",
    "motor_for_joint",
    "pd_servo_spec",
    "plot_calibration",
    "plot_delay",
    "render_keyframe",
    "robot_calibration_pose",
    "run_delay_experiment",
    "save_gains",
    "target_sequence",
    "track_sine",
    "write_rows_json",
]
