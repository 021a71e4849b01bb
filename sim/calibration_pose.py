"""The robot's side of the one-shot calibration: its link poses in the calibration pose.

Computed by forward kinematics of the model in `g1.CALIBRATION_POSE`, standing with the feet on
the floor and the pelvis above the origin, so every robot constant of the mapping (pelvis height,
pelvis-to-torso offset, shoulders, arm lengths, standing feet) comes from the model.
"""

from __future__ import annotations

import mujoco
import numpy as np

from controller.calibration import RobotCalibrationPose
from sim import g1
from sim.model import G1ModelCfg, shared_g1_model


def calibration_link_poses(model: mujoco.MjModel | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Link positions (6, 3) [m] and quats (6, 4) of the G1 in its calibration keyframe.

    Args:
        model: A G1 model with a free base and the "calibration" keyframe; built if None.
    """
    return _keyframe_link_poses("calibration", model)


def standing_link_poses(model: mujoco.MjModel | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Link positions (6, 3) [m] and quats (6, 4) of the G1 standing (the "stand" keyframe),
    pelvis above the origin facing +x: targets that mean "stand still here"."""
    return _keyframe_link_poses("stand", model)


def _keyframe_link_poses(keyframe: str, model: mujoco.MjModel | None):
    if model is None:
        model = _free_model()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(keyframe).id)
    mujoco.mj_kinematics(model, data)
    ids = [model.body(name).id for name in g1.TRACKED_BODIES]
    return data.xpos[ids].copy(), data.xquat[ids].copy()


def _free_model() -> mujoco.MjModel:
    """A free-base, floorless G1 for kinematics (compiled once per process)."""
    return shared_g1_model(G1ModelCfg(base_mode="free", floor=False))


def robot_calibration_pose(model: mujoco.MjModel | None = None) -> RobotCalibrationPose:
    """The mapping's robot constants for the G1, from its kinematics."""
    positions, quats = calibration_link_poses(model)
    return RobotCalibrationPose(positions=positions, quats=quats)
