"""Pure math of the ExtremControl console: rotations, rigid transforms, the Cartesian mapping and
its one-shot calibration (Sec. II-B), the PD law with velocity feedforward, gains from impedance,
the closed-loop theory (Sec. III), delay estimation and tracking errors.

numpy only; no I/O. Quaternions are (w, x, y, z); SI units; world frame Z up, X forward.
"""

from controller.calibration import CALIBRATION_VERSION, MappingCalibration, calibrate
from controller.delay import (
    DelayEstimate,
    estimate_delay,
    estimate_delay_with_confidence,
    sine_phase_delay,
    whole_periods,
)
from controller.errors import (
    CalibrationError,
    ControllerError,
    DelayEstimationError,
    ParameterError,
    ShapeError,
)
from controller.gains import (
    damping_ratio,
    effective_inertia_from_period,
    gains_from_impedance,
    natural_frequency,
)
from controller.links import (
    LEFT_FOOT,
    LEFT_HAND,
    LINK_NAMES,
    NUM_LINKS,
    PELVIS,
    RIGHT_FOOT,
    RIGHT_HAND,
    TORSO,
)
from controller.mapping import CartesianMapping, map_reference, torso_quat_from_headset
from controller.pd import default_eta, pd_torque, target_velocity
from controller.pose_check import calibration_frame, check_calibration_pose
from controller.prediction import predict_links, prediction_lead
from controller.quaternion import (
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
from controller.robot_pose import RobotCalibrationPose
from controller.se3 import Pose
from controller.target_rate import joint_rates, link_rates, polynomial_rate
from controller.theory import (
    amplitude_ratio,
    closed_loop_response,
    delay_approx,
    delay_exact,
    eta_upper_bound,
    hold_delay,
    phase,
    zoh_delay,
    zoh_response,
)
from controller.tracking import TrackingErrors, link_errors, tracking_errors

__all__ = [
    # links
    "LINK_NAMES",
    "NUM_LINKS",
    "PELVIS",
    "TORSO",
    "LEFT_HAND",
    "RIGHT_HAND",
    "LEFT_FOOT",
    "RIGHT_FOOT",
    # errors
    "ControllerError",
    "CalibrationError",
    "DelayEstimationError",
    "ParameterError",
    "ShapeError",
    # quaternion
    "matrix_to_quat",
    "quat_align_vectors",
    "quat_angle_between",
    "quat_apply",
    "quat_conjugate",
    "quat_from_axis_angle",
    "quat_from_rotvec",
    "quat_from_xyzw",
    "quat_from_yaw",
    "quat_inverse",
    "quat_left_matrix",
    "quat_mul",
    "quat_normalize",
    "quat_right_matrix",
    "quat_to_axis_angle",
    "quat_to_matrix",
    "quat_to_rot6d",
    "quat_to_rotvec",
    "quat_to_xyzw",
    "yaw_of",
    # se3
    "Pose",
    # calibration and mapping
    "CALIBRATION_VERSION",
    "RobotCalibrationPose",
    "MappingCalibration",
    "calibrate",
    "calibration_frame",
    "check_calibration_pose",
    "CartesianMapping",
    "map_reference",
    "torso_quat_from_headset",
    # pd and gains
    "pd_torque",
    "target_velocity",
    "default_eta",
    "gains_from_impedance",
    "effective_inertia_from_period",
    "natural_frequency",
    "damping_ratio",
    # theory
    "closed_loop_response",
    "phase",
    "amplitude_ratio",
    "delay_exact",
    "delay_approx",
    "eta_upper_bound",
    "zoh_response",
    "zoh_delay",
    "hold_delay",
    # delay estimation and tracking
    "estimate_delay",
    "estimate_delay_with_confidence",
    "DelayEstimate",
    "sine_phase_delay",
    "whole_periods",
    "TrackingErrors",
    "tracking_errors",
    "link_errors",
    # stream-rate target velocities and prediction
    "polynomial_rate",
    "link_rates",
    "joint_rates",
    "predict_links",
    "prediction_lead",
]
