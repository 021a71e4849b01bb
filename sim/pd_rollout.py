"""The joint PD law inside MuJoCo, for many fixed-base rollouts at once (`mujoco.rollout`).

A Python loop costs tens of microseconds per physics step; the impedance calibration and the
delay sweep need millions of steps. Here every actuator is a PD servo, force
``kp ctrl - kp q - kd qd`` clipped to the motor's effort limit, so a rollout needs no Python per
step: the control sequence is the target, and the velocity feedforward goes into it,
``ctrl = q_t + eta (kd / kp) qd_t``, which makes the force exactly the server's
``kp (q_t - q) - kd qd + eta kd qd_t`` (`controller.pd.pd_torque`).

Gravity is compensated by `gravcomp = 1` on every body: on a fixed base that is exactly the
model's generalised gravity force (`G1Sim.gravity_torque`), applied as a passive force. (On a
floating base it would hold the whole robot up, which is why the server computes joint torques.)
The integrator is semi-implicit Euler, which treats the servos' velocity term explicitly as the
server's torque loop does; contacts are off (these experiments hold the robot in the air).
"""

from __future__ import annotations

import copy
import os

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from sim.errors import SimError, UnknownJointError
from sim.model import G1ModelCfg, build_g1_spec

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
_MAX_OUTPUT_BYTES = 64 << 20  # per rollout call; longer runs are chained in time


def pd_servo_spec(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """Turn a fixed-base spec whose actuators drive hinges into PD servos, in place.

    Each actuator's `ctrlrange` (if limited) becomes its force limit; gains are set later per
    rollout (`PDRollout.run`). Every body gets gravity compensation, the integrator becomes
    Euler and contacts are disabled. Returns `spec`.
    """
    for actuator in spec.actuators:
        limited = actuator.ctrllimited == mujoco.mjtLimited.mjLIMITED_TRUE
        limit = float(actuator.ctrlrange[1]) if limited else 0.0
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        actuator.forcelimited = (mujoco.mjtLimited.mjLIMITED_TRUE if limited
                                 else mujoco.mjtLimited.mjLIMITED_FALSE)
        actuator.forcerange = [-limit, limit]
        actuator.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        actuator.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        actuator.gainprm[:3] = [1.0, 0.0, 0.0]
        actuator.biasprm[:3] = [0.0, -1.0, 0.0]
    for body in spec.bodies:
        body.gravcomp = 1.0
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return spec


def g1_pd_model(timestep: float = 0.001) -> mujoco.MjModel:
    """The fixed-base G1 (no floor) with PD-servo actuators, compiled."""
    spec = build_g1_spec(G1ModelCfg(base_mode="fixed", floor=False, timestep=timestep))
    return pd_servo_spec(spec).compile()


class PDRollout:
    """Batched rollouts of one fixed-base model under per-rollout PD gains (one caller at a time).

    Args:
        model: A model from `pd_servo_spec` (one actuator per hinge, joint transmission).
        keyframe: Keyframe whose joint angles are the pose `q0` (None: `qpos0`).
        nthread: Rollout threads (default: the number of CPUs).

    Attributes:
        joint_names: The actuated joints, in actuator order (the order of every array here).
        q0: (n,) the pose in [rad].
        timestep: Physics step in [s].
    """

    def __init__(self, model: mujoco.MjModel, keyframe: str | None = None,
                 nthread: int | None = None):
        if model.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER or model.nu == 0:
            raise SimError("PDRollout needs a model built with pd_servo_spec")
        self.model = model
        joints = model.actuator_trnid[:, 0]
        self.joint_names = [model.joint(j).name for j in joints]
        self._qpos_adr = model.jnt_qposadr[joints]
        self._dof_adr = model.jnt_dofadr[joints]
        data = mujoco.MjData(model)
        if keyframe is not None:
            mujoco.mj_resetDataKeyframe(model, data, model.key(keyframe).id)
        self._state0 = np.empty(mujoco.mj_stateSize(model, _FULL))
        mujoco.mj_getState(model, data, self._state0, _FULL)
        self.q0 = data.qpos[self._qpos_adr].copy()
        self.timestep = float(model.opt.timestep)
        self._nthread = max(1, nthread or os.cpu_count() or 1)
        self._datas = [mujoco.MjData(model) for _ in range(self._nthread)]
        self._pool: list[mujoco.MjModel] = []
        self._runner: mj_rollout.Rollout | None = None

    @classmethod
    def g1(cls, timestep: float = 0.001, pose: str = "stand") -> PDRollout:
        """The fixed-base G1 held in keyframe `pose`."""
        return cls(g1_pd_model(timestep), keyframe=pose)

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise UnknownJointError(name, self.joint_names) from None

    def mass_matrix_diagonal(self) -> np.ndarray:
        """(n,) joint-space inertia diagonal at the pose in [kg m^2], armature included."""
        data = mujoco.MjData(self.model)
        mujoco.mj_setState(self.model, data, self._state0, _FULL)
        mujoco.mj_fwdPosition(self.model, data)
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, data, full)
        return full[self._dof_adr, self._dof_adr].copy()

    def _models(self, kp: np.ndarray, kd: np.ndarray) -> list[mujoco.MjModel]:
        """One model per row of gains; identical rows share a copy."""
        rows, inverse = np.unique(np.concatenate([kp, kd], axis=1), axis=0, return_inverse=True)
        while len(self._pool) < len(rows):
            self._pool.append(copy.copy(self.model))
        n = self.num_joints
        for model, row in zip(self._pool, rows, strict=False):
            model.actuator_gainprm[:, 0] = row[:n]
            model.actuator_biasprm[:, 1] = -row[:n]
            model.actuator_biasprm[:, 2] = -row[n:]
        return [self._pool[i] for i in np.ravel(inverse)]

    def run(self, kp: np.ndarray, kd: np.ndarray, ctrl: np.ndarray, nstep: int,
            q_init: np.ndarray | None = None, qd_init: np.ndarray | None = None,
            joints: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Roll out B simulations of `nstep` physics steps.

        Args:
            kp: (B, n) stiffness per rollout and joint [N m/rad].
            kd: (B, n) damping [N m s/rad].
            ctrl: (B, nstep, n) servo targets per step [rad], or (B, 1, n) held throughout.
            nstep: Number of steps.
            q_init: (B, n) initial joint angles [rad] (default: the pose).
            qd_init: (B, n) initial joint velocities [rad/s] (default: zero).
            joints: Indices of the joints to return (default: all n).

        Returns:
            Joint angles and velocities, each (B, nstep + 1, len(joints)): sample k is the state
            at time k * timestep, before the k-th step's control acts (sample 0 is the initial
            state).
        """
        kp, kd = np.atleast_2d(kp).astype(float), np.atleast_2d(kd).astype(float)
        batch, n = kp.shape
        ctrl = np.asarray(ctrl, dtype=float)
        if kd.shape != (batch, n) or ctrl.ndim != 3 or ctrl.shape[0] != batch \
                or ctrl.shape[2] != n or ctrl.shape[1] not in (1, nstep):
            raise SimError(f"PDRollout.run: kp {kp.shape}, kd {kd.shape}, ctrl {ctrl.shape} do "
                           f"not fit {batch} rollouts of {nstep} steps on {n} joints")
        state = np.tile(self._state0, (batch, 1))
        qpos_col, qvel_col = 1 + self._qpos_adr, 1 + self.model.nq + self._dof_adr
        if q_init is not None:
            state[:, qpos_col] = q_init
        state[:, qvel_col] = 0.0 if qd_init is None else qd_init
        models = self._models(kp, kd)
        if self._runner is None:
            self._runner = mj_rollout.Rollout(nthread=self._nthread)
        if joints is not None:
            qpos_col, qvel_col = qpos_col[list(joints)], qvel_col[list(joints)]
        q = np.empty((batch, nstep + 1, len(qpos_col)))
        qd = np.empty((batch, nstep + 1, len(qpos_col)))
        q[:, 0], qd[:, 0] = state[:, qpos_col], state[:, qvel_col]
        chunk = max(1, _MAX_OUTPUT_BYTES // (8 * state.shape[1] * batch))
        for start in range(0, nstep, chunk):
            steps = min(chunk, nstep - start)
            part = ctrl if ctrl.shape[1] == 1 else ctrl[:, start:start + steps]
            out, _ = self._runner.rollout(models, self._datas, state, part, nstep=steps)
            q[:, start + 1:start + 1 + steps] = out[:, :, qpos_col]
            qd[:, start + 1:start + 1 + steps] = out[:, :, qvel_col]
            state = out[:, -1].copy()
        return q, qd

    def close(self) -> None:
        """Stop the rollout threads (also done when the object is collected)."""
        if self._runner is not None:
            self._runner.close()
            self._runner = None

    def __enter__(self) -> PDRollout:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
