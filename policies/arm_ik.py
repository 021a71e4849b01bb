"""Arm-only inverse kinematics: both hands' poses in the torso frame -> 14 arm joint angles.

The arm chains hang off `torso_link`, so a hand pose relative to the torso fixes the arm joints
whatever the legs, waist and base do. Solving in that frame is what keeps locomotion drift (the
pelvis lagging or leading its target) from pulling the arms: only the operator's hands relative
to their own torso matter.

Damped least squares on MuJoCo's body Jacobians with a weak pull to a nominal pose, a few
warm-started iterations per call; each arm (7 joints, a 6-D task) is solved on its own, clamped
to the joint ranges.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from controller.quaternion import quat_apply, quat_conjugate, quat_mul, quat_to_rotvec
from sim import g1

__all__ = ["ArmIK", "ArmIKCfg"]

_SIDES = ("left", "right")


@dataclass(kw_only=True)
class ArmIKCfg:
    """Attributes:
    iterations: Regularised damped least-squares iterations per call (warm-started from the
        last solution).
    damping: Damping lambda [m] of the least-squares step (keeps a straight arm well behaved).
    rotation_weight: Weight of the orientation error [m/rad] against the position error; below 1
        so that where both cannot be met the hand's position wins.
    posture_weight: Weight of a pull towards a nominal arm pose [m/rad]: the calibration pose
        with the elbows bent by `elbow_bend_rad`. It picks one of the arm's redundant solutions
        and keeps the solver off the joint limits, where an unregularised solver gets stuck in
        a folded arm. It also biases the hand (4.5 cm on a pulled-in reach), which the
        `polish_iterations` that follow, without it, remove.
    polish_iterations: Iterations per call after the regularised ones, without the pull.
    elbow_bend_rad: Elbow flexion of the nominal pose and the warm start [rad]. The straight
        arm of the calibration pose is singular: from it the solver cannot tell which way to
        bend, and may hyperextend into the elbow's limit.
    max_step_rad: Largest change of one joint per iteration [rad].
    """

    iterations: int = 3
    polish_iterations: int = 2
    damping: float = 0.02
    rotation_weight: float = 0.3
    posture_weight: float = 0.05
    elbow_bend_rad: float = 0.5
    max_step_rad: float = 0.3


class ArmIK:
    """IK of both arms on a G1 model, in the torso frame.

    Args:
        model: A G1 model (any base mode); this object keeps its own MjData.
        cfg: Solver settings.

    Attributes:
        joint_names: The 14 arm joints, left then right, in model order within each arm.
    """

    def __init__(self, model: mujoco.MjModel, cfg: ArmIKCfg | None = None):
        self.cfg = cfg or ArmIKCfg()
        self.model = model
        self.data = mujoco.MjData(model)
        if model.nkey and "calibration" in [model.key(k).name for k in range(model.nkey)]:
            mujoco.mj_resetDataKeyframe(model, self.data, model.key("calibration").id)
        hinge = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        names = [model.joint(j).name for j in hinge]
        self.joint_names: tuple[str, ...] = tuple(
            n for side in _SIDES for n in names
            if n.startswith(side) and g1.joint_group(n) == "arms")
        ids = [model.joint(n).id for n in self.joint_names]
        self._qpos = model.jnt_qposadr[ids].reshape(2, -1)
        self._dofs = model.jnt_dofadr[ids].reshape(2, -1)
        self._range = model.jnt_range[ids].reshape(2, -1, 2)
        self._hands = [model.body(g1.TRACKED_BODIES[2 + k]).id for k in range(2)]
        torso = model.body(g1.TRACKED_BODIES[1]).id
        mujoco.mj_kinematics(model, self.data)
        self._torso_pos = self.data.xpos[torso].copy()
        self._torso_quat = self.data.xquat[torso].copy()
        # The G1's elbow is straight at +pi/2 and flexes towards smaller angles.
        elbows = np.array(["elbow" in n for n in self.joint_names]).reshape(2, -1)
        self._nominal = self.data.qpos[self._qpos] - self.cfg.elbow_bend_rad * elbows
        self.data.qpos[self._qpos] = self._nominal
        self._com_data = mujoco.MjData(model)
        self._com_data.qpos[:] = self.data.qpos
        mujoco.mj_comPos(model, self.data)
        #: Height of the whole-body centre of mass above the floor in the keyframe [m].
        self.com_height_m = float(self.data.subtree_com[0, 2])
        self._arm_roots = model.jnt_bodyid[ids].reshape(2, -1)[:, 0]  # the shoulder links
        self._arm_mass = model.body_subtreemass[self._arm_roots]
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def reset(self, arm_q: np.ndarray) -> None:
        """Warm start from arm joint angles (14,) [rad], `joint_names` order."""
        self.data.qpos[self._qpos.ravel()] = arm_q

    @property
    def q(self) -> np.ndarray:
        """(14,) arm joint angles of the last solution [rad], `joint_names` order."""
        return self.data.qpos[self._qpos.ravel()].copy()

    def com_shift(self, arm_q: np.ndarray, reference_q: np.ndarray) -> np.ndarray:
        """Whole-body centre-of-mass shift (3,) [m] in the torso frame when the arms move from
        `reference_q` to `arm_q` (both (14,) [rad], `joint_names` order)."""
        model, data = self.model, self._com_data
        shifts = []
        for q in (arm_q, reference_q):
            data.qpos[self._qpos.ravel()] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            moment = self._arm_mass @ data.subtree_com[self._arm_roots]
            shifts.append(moment)
        world = (shifts[0] - shifts[1]) / model.body_subtreemass[0]
        return quat_apply(quat_conjugate(self._torso_quat), world)

    def hand_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Hands in the torso frame at the last solution: positions (2, 3) [m], quats (2, 4)."""
        mujoco.mj_kinematics(self.model, self.data)
        inv = quat_conjugate(self._torso_quat)
        p = quat_apply(inv, self.data.xpos[self._hands] - self._torso_pos)
        return p, quat_mul(inv, self.data.xquat[self._hands])

    def solve(self, positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
        """Arm joint angles (14,) [rad] that put the hands at the targets.

        Args:
            positions: (2, 3) left and right hand positions in the torso frame [m].
            quats: (2, 4) their orientations relative to the torso (w, x, y, z).
        """
        model, data, cfg = self.model, self.data, self.cfg
        goal_p = self._torso_pos + quat_apply(self._torso_quat, np.asarray(positions, float))
        goal_q = quat_mul(self._torso_quat, np.asarray(quats, float))
        w = cfg.rotation_weight
        n = self._qpos.shape[1]
        for it in range(cfg.iterations + cfg.polish_iterations):
            # Minimise |J dq - e|^2 + lambda^2 |dq|^2 + mu^2 |q + dq - q_nominal|^2.
            mu = cfg.posture_weight if it < cfg.iterations else 0.0
            regular = (cfg.damping**2 + mu**2) * np.eye(n)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            for k, body in enumerate(self._hands):
                err_p = goal_p[k] - data.xpos[body]
                err_r = quat_to_rotvec(quat_mul(goal_q[k], quat_conjugate(data.xquat[body])))
                mujoco.mj_jacBody(model, data, self._jacp, self._jacr, body)
                jac = np.vstack([self._jacp[:, self._dofs[k]], w * self._jacr[:, self._dofs[k]]])
                err = np.concatenate([err_p, w * err_r])
                adr = self._qpos[k]
                pull = mu**2 * (self._nominal[k] - data.qpos[adr])
                step = np.linalg.solve(jac.T @ jac + regular, jac.T @ err + pull)
                step = np.clip(step, -cfg.max_step_rad, cfg.max_step_rad)
                data.qpos[adr] = np.clip(data.qpos[adr] + step, self._range[k, :, 0],
                                         self._range[k, :, 1])
        return self.q
