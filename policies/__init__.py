"""Policies (observation in, joint position targets out), the paper's observation, checkpoints,
the holosoma locomotion networks and the solvers they use."""

from policies.arm_ik import ArmIK, ArmIKCfg
from policies.base import Policy, PolicyInput, PolicyOutput, RobotState
from policies.checkpoint import (
    CheckpointMetadata,
    CheckpointPolicy,
    LoadedCheckpoint,
    export_checkpoint,
    load_checkpoint,
)
from policies.contact import contact_force_share, contact_probability, measured_force_share
from policies.errors import CheckpointError, ObservationError, PolicyError
from policies.ik_solver import IKCfg, LinkIK
from policies.loco_ik import LocoIKCfg, LocoIKObservation, LocoIKPolicy
from policies.locomotion import (
    HOLOSOMA_DEFAULT_POSE,
    HOLOSOMA_MODELS,
    LocomotionCfg,
    LocomotionNet,
    holosoma_model_path,
)
from policies.observation import (
    LAYOUT_VERSION,
    ObservationInputs,
    ObservationLayout,
    ObsTerm,
    observation_terms,
    student_gait_layout,
    student_layout,
    student_velocity_layout,
    teacher_layout,
)

__all__ = [
    "ArmIK",
    "ArmIKCfg",
    "CheckpointError",
    "CheckpointMetadata",
    "CheckpointPolicy",
    "HOLOSOMA_DEFAULT_POSE",
    "HOLOSOMA_MODELS",
    "IKCfg",
    "LAYOUT_VERSION",
    "LinkIK",
    "LoadedCheckpoint",
    "LocoIKCfg",
    "LocoIKObservation",
    "LocoIKPolicy",
    "LocomotionCfg",
    "LocomotionNet",
    "ObsTerm",
    "ObservationError",
    "ObservationInputs",
    "ObservationLayout",
    "Policy",
    "PolicyError",
    "PolicyInput",
    "PolicyOutput",
    "RobotState",
    "contact_force_share",
    "contact_probability",
    "export_checkpoint",
    "holosoma_model_path",
    "load_checkpoint",
    "measured_force_share",
    "observation_terms",
    "student_gait_layout",
    "student_layout",
    "student_velocity_layout",
    "teacher_layout",
]
