"""One simulated G1: state readout, stepping, harness target and model-based torques.

`G1Sim` keeps MuJoCo's kinematics current between steps (it runs `mj_step2` then `mj_step1`), so
link poses, gravity torques and the mass matrix read between two steps belong to the state the
next torque will act on.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim import g1
from sim.errors import SimError, UnknownJointError
from sim.model import FREE_JOINT, HARNESS_BODY, G1ModelCfg, shared_g1_model
from sim.scenes import SceneRuntime, SceneStatus


class G1Sim:
    """The G1 in MuJoCo, with arrays in the model's actuator (= joint) order.

    Attributes:
        cfg: The model configuration.
        model: The compiled MjModel, shared by every G1Sim of the same configuration in the
            process (`sim.model.shared_g1_model`): read it, never write it.
        data: Its MjData; owned by whoever steps this object.
        joint_names: The 29 actuated joints, in order.
        effort_limit: (29,) peak torques in [N m].
        velocity_limit: (29,) in [rad/s].
        scene: The task scene's objects and success (sim/scenes.py; "none" has no objects).
    """

    def __init__(self, cfg: G1ModelCfg | None = None):
        self.cfg = cfg or G1ModelCfg()
        self.model = shared_g1_model(self.cfg)
        self.data = mujoco.MjData(self.model)
        model = self.model
        self.joint_names: list[str] = [
            model.joint(j).name for j in range(model.njnt)
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        self._joint_ids = np.array([model.joint(n).id for n in self.joint_names])
        self._qpos_adr = model.jnt_qposadr[self._joint_ids]
        self._dof_adr = model.jnt_dofadr[self._joint_ids]
        self._joint_body = model.jnt_bodyid[self._joint_ids]
        self._subtree_mass = model.body_subtreemass[self._joint_body]
        self.effort_limit = np.array([g1.motor_for_joint(n).effort_limit for n in self.joint_names])
        self.velocity_limit = np.array(
            [g1.motor_for_joint(n).velocity_limit for n in self.joint_names])
        self.tracked_body_ids = np.array([model.body(b).id for b in g1.TRACKED_BODIES])
        self._full_mass = np.zeros((model.nv, model.nv))
        self._free_qpos = model.joint(FREE_JOINT).qposadr[0] if self.has_free_joint else None
        self._free_dof = model.joint(FREE_JOINT).dofadr[0] if self.has_free_joint else None
        self._mocap = (model.body(HARNESS_BODY).mocapid[0]
                       if self.cfg.base_mode == "harness" else None)
        self.scene = SceneRuntime(self.cfg.scene, model)
        self.reset("stand")

    # ----------------------------------------------------------------------------- structure
    @property
    def has_free_joint(self) -> bool:
        return self.cfg.base_mode != "fixed"

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def qpos_address(self) -> np.ndarray:
        """(29,) index of each joint in `data.qpos`."""
        return self._qpos_adr

    @property
    def dof_address(self) -> np.ndarray:
        """(29,) index of each joint in `data.qvel`."""
        return self._dof_adr

    def joint_index(self, name: str) -> int:
        """Position of joint `name` in the project's joint order."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise UnknownJointError(name, self.joint_names) from None

    def pose_vector(self, pose: dict[str, float]) -> np.ndarray:
        """(29,) joint angles from a name -> angle dict; missing joints are 0."""
        for name in pose:
            self.joint_index(name)
        return np.array([pose.get(n, 0.0) for n in self.joint_names])

    # ----------------------------------------------------------------------------- state
    def reset(self, keyframe: str = "stand") -> None:
        """Restore a keyframe ("stand" or "calibration") and the scene's objects, and refresh
        the kinematics."""
        key = self.model.key(keyframe).id
        mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        self.scene.attempts = 0
        self.reset_scene()

    def reset_scene(self, throw_speed_mps: float | None = None) -> None:
        """Put the scene's objects where its task starts (the robot stays as it is); `catch`
        throws its ball at `throw_speed_mps` [m/s] (or the last speed)."""
        self.scene.reset(self.model, self.data, throw_speed_mps)
        mujoco.mj_step1(self.model, self.data)

    def scene_status(self, driven: bool = True) -> SceneStatus:
        """The task's state now (call once per policy tick: hits are found between calls);
        `driven`: the operator drives the robot (`SceneRuntime.update`)."""
        status, wrote = self.scene.update(self.model, self.data, driven)
        if wrote:
            mujoco.mj_step1(self.model, self.data)
        return status

    def object_state(self) -> np.ndarray:
        """(objects, 13) state of the scene's movable objects (`SceneRuntime.object_state`)."""
        return self.scene.object_state(self.data)

    def set_joint_state(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """Overwrite joint angles (and velocities) and refresh the kinematics."""
        self.data.qpos[self._qpos_adr] = q
        self.data.qvel[self._dof_adr] = 0.0 if qd is None else qd
        mujoco.mj_step1(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        """(29,) joint angles in [rad] (a copy)."""
        return self.data.qpos[self._qpos_adr].copy()

    @property
    def qd(self) -> np.ndarray:
        """(29,) joint velocities in [rad/s] (a copy)."""
        return self.data.qvel[self._dof_adr].copy()

    @property
    def applied_torque(self) -> np.ndarray:
        """(29,) torques applied by the actuators in the last step, after clipping, in [N m]."""
        return self.data.actuator_force.copy()

    def pelvis_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Pelvis position (3,) in [m] and quaternion (4,) (w, x, y, z) in the world."""
        body = self.tracked_body_ids[0]
        return self.data.xpos[body].copy(), self.data.xquat[body].copy()

    def pelvis_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Pelvis linear velocity (3,) in the world and angular velocity (3,) in the pelvis frame.

        Both zero with a fixed base. Units [m/s] and [rad/s] (MuJoCo's free-joint convention).
        """
        if not self.has_free_joint:
            return np.zeros(3), np.zeros(3)
        # Set in __init__ whenever the base is not fixed.
        assert self._free_dof is not None
        v = self.data.qvel[self._free_dof:self._free_dof + 6]
        return v[:3].copy(), v[3:].copy()

    def link_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """The six tracked links (pelvis, torso, hands, feet): positions (6, 3), quats (6, 4)."""
        ids = self.tracked_body_ids
        return self.data.xpos[ids].copy(), self.data.xquat[ids].copy()

    def foot_contact_forces(self) -> np.ndarray:
        """(2,) normal contact force between the floor and the left / right foot in [N].

        Sums the normal component of every active contact between the world body (the floor)
        and each ankle-roll link; zero when the foot is in the air or the model has no floor.
        """
        model, data = self.model, self.data
        out = np.zeros(2)
        if data.ncon == 0:
            return out
        bodies = model.geom_bodyid[data.contact.geom[: data.ncon]]  # (ncon, 2)
        on_floor = (bodies == 0).any(axis=1)  # body 0 is the world (the floor)
        wrench = np.zeros(6)  # contact frame: normal force first
        for k, foot in enumerate(self.tracked_body_ids[4:6]):
            for i in np.flatnonzero(on_floor & (bodies == foot).any(axis=1)):
                mujoco.mj_contactForce(model, data, int(i), wrench)
                out[k] += wrench[0]
        return out

    # ----------------------------------------------------------------------------- stepping
    def step(self, torque: np.ndarray) -> None:
        """Apply (29,) joint torques in [N m] for one physics step.

        MuJoCo clips them to the effort limits (the actuators' ctrlrange).
        """
        self.data.ctrl[:] = torque
        mujoco.mj_step2(self.model, self.data)
        mujoco.mj_step1(self.model, self.data)

    def set_harness_target(self, position: np.ndarray, quat: np.ndarray) -> None:
        """Where the harness pulls the pelvis: position (3,) [m], quat (4,) (w, x, y, z)."""
        if self._mocap is None:
            raise SimError(f"set_harness_target needs base_mode 'harness', not "
                           f"{self.cfg.base_mode!r}")
        self.data.mocap_pos[self._mocap] = position
        self.data.mocap_quat[self._mocap] = quat

    # ----------------------------------------------------------------------------- model terms
    def gravity_torque(self) -> np.ndarray:
        """(29,) joint torques in [N m] that hold the links beyond each joint against gravity.

        For a hinge i with axis a_i through anchor p_i, the generalised gravity force is
        (a_i x (c_i - p_i)) . (m_i g), with m_i and c_i the mass and centre of mass of the subtree
        beyond the joint; the compensation is its negative. This equals the actuated rows of
        MuJoCo's bias force at zero velocity, for a fixed or a floating base alike (only the
        distal subtree depends on joint i), at a fraction of the cost.
        """
        data = self.data
        r = data.subtree_com[self._joint_body] - data.xanchor[self._joint_ids]
        a = data.xaxis[self._joint_ids]
        # (a x r) . g with g along -z in every model we build; keep x/y for generality.
        g = self.model.opt.gravity
        moment_dot_g = (a[:, 0] * r[:, 1] - a[:, 1] * r[:, 0]) * g[2]
        if g[0] or g[1]:
            moment_dot_g += ((a[:, 1] * r[:, 2] - a[:, 2] * r[:, 1]) * g[0]
                             + (a[:, 2] * r[:, 0] - a[:, 0] * r[:, 2]) * g[1])
        return -moment_dot_g * self._subtree_mass

    def actuated_mass_matrix(self) -> np.ndarray:
        """(29, 29) joint-space inertia of the actuated joints [kg m^2], armature included.

        Uses the mass matrix of the current step (computed by mj_step1), so it costs only the
        dense copy.
        """
        full = self._full_mass
        mujoco.mj_fullM(self.model, self.data, full)
        return full[np.ix_(self._dof_adr, self._dof_adr)]

    def joint_inertia_diagonal(self) -> np.ndarray:
        """(29,) diagonal of the joint-space inertia matrix in [kg m^2], armature included."""
        mujoco.mj_fwdPosition(self.model, self.data)
        full = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, full)
        return full[self._dof_adr, self._dof_adr].copy()
