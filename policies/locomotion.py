"""The holosoma G1 29-DoF locomotion networks (ONNX), with their observation and gait clock.

holosoma-inference ships two velocity-commanded locomotion policies for the G1 (PPO and FastSAC),
trained at 50 Hz on 5 ms physics. What a caller must reproduce to run them, checked against the
package's own code (`holosoma_inference.policies.{base,locomotion}` and its G1 configs; see
tests/policies/test_policies_locomotion.py):

* the 100-float observation is the terms *sorted by name* (holosoma sorts `obs_dict` before
  concatenating), each scaled: actions (29, the raw last action), base_ang_vel (3, pelvis gyro
  x 0.25), command_ang_vel (1, yaw rate), command_lin_vel (2, vx, vy in the heading frame),
  cos_phase (2), dof_pos (29, q - default), dof_vel (29, x 0.05), projected_gravity (3, gravity
  direction in the pelvis frame), sin_phase (2);
* a two-foot gait clock with a 1 s period, left at 0 and right at pi when walking starts; it
  advances before each observation and freezes both feet at pi while the command is below
  0.01 (so standing still is a distinct, trained state);
* joint targets = default + 0.25 action, with the network's own kp/kd (ONNX metadata) and no
  velocity feedforward.

The wrapper is pure numpy + onnxruntime: state in, action out. It does not know the simulator.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from controller.quaternion import quat_apply, quat_conjugate
from policies.errors import CheckpointError

__all__ = [
    "GaitClock",
    "HOLOSOMA_DEFAULT_POSE",
    "HOLOSOMA_MODELS",
    "LocomotionCfg",
    "LocomotionNet",
    "holosoma_model_path",
]

#: Model name -> file inside the holosoma_inference package.
HOLOSOMA_MODELS: dict[str, str] = {
    "ppo": "models/loco/g1_29dof/ppo_g1_29dof.onnx",
    "fastsac": "models/loco/g1_29dof/fastsac_g1_29dof.onnx",
}

#: The pose the networks' actions are relative to, by joint name (holosoma's G1 29-DoF robot
#: config `default_dof_angles`; a test compares it with the package's own value).
HOLOSOMA_DEFAULT_POSE: dict[str, float] = {
    **{f"{side}_{name}_joint": value for side in ("left", "right")
       for name, value in (("hip_pitch", -0.312), ("knee", 0.669), ("ankle_pitch", -0.363),
                           ("shoulder_pitch", 0.2), ("elbow", 0.6))},
    "left_shoulder_roll_joint": 0.2,
    "right_shoulder_roll_joint": -0.2,
}

# Observation terms in the order the network reads them (alphabetical), with sizes and scales.
OBS_TERMS: tuple[tuple[str, int, float], ...] = (
    ("actions", 29, 1.0),
    ("base_ang_vel", 3, 0.25),
    ("command_ang_vel", 1, 1.0),
    ("command_lin_vel", 2, 1.0),
    ("cos_phase", 2, 1.0),
    ("dof_pos", 29, 1.0),
    ("dof_vel", 29, 0.05),
    ("projected_gravity", 3, 1.0),
    ("sin_phase", 2, 1.0),
)
OBS_SIZE = sum(size for _, size, _ in OBS_TERMS)


def holosoma_model_path(model: str) -> Path:
    """The ONNX file of a holosoma G1 model ("ppo" or "fastsac"), or `model` itself as a path.

    Raises:
        CheckpointError: If holosoma-inference is not installed or the file does not exist.
    """
    if model in HOLOSOMA_MODELS:
        try:
            root = resources.files("holosoma_inference")
        except ModuleNotFoundError:
            raise CheckpointError(
                "holosoma-inference is not installed; install it with `pip install --no-deps "
                "holosoma-inference==0.1.3` (make install does)") from None
        path = Path(str(root / HOLOSOMA_MODELS[model]))
    else:
        path = Path(model)
    if path.exists() and not path.is_file():  # a FIFO or a device would block the reader
        raise CheckpointError(f"locomotion model {path} is not a regular file")
    if not path.is_file():
        raise CheckpointError(f"locomotion model {model!r} not found at {path}; choose one of "
                              f"{', '.join(HOLOSOMA_MODELS)} or give a path to an ONNX file")
    return path


@dataclass(kw_only=True)
class LocomotionCfg:
    """Attributes:
    model: "ppo", "fastsac" or a path to an ONNX file with the same interface.
    action_scale: Joint target = default + action_scale * action [rad per unit].
    gait_period_s: Period of the gait clock [s].
    policy_period_s: Policy tick [s] (the clock advances by one tick per call).
    stand_threshold: Command norm below which the clock freezes (m/s and rad/s, as holosoma).
    action_clip: Raw actions are clipped to +- this (holosoma: 100).
    intra_op_threads: onnxruntime threads (1: the nets are tiny, threads only add jitter).
    """

    model: str = "ppo"
    action_scale: float = 0.25
    gait_period_s: float = 1.0
    policy_period_s: float = 0.02
    stand_threshold: float = 0.01
    action_clip: float = 100.0
    intra_op_threads: int = 1


class GaitClock:
    """holosoma's two-foot gait clock: left at 0 and right at pi when walking starts, both
    advancing by one tick per call, both frozen at pi while the command is below
    `stand_threshold`.

    Args:
        gait_period_s: Period of the clock [s].
        policy_period_s: One tick [s].
        stand_threshold: Command norm below which the clock freezes (m/s and rad/s).

    Attributes:
        phase: (2,) left and right foot [rad], in [-pi, pi).
        standing: Whether the clock is frozen.
    """

    def __init__(self, gait_period_s: float = 1.0, policy_period_s: float = 0.02,
                 stand_threshold: float = 0.01):
        self._phase_dt = 2.0 * np.pi * policy_period_s / gait_period_s
        self.stand_threshold = float(stand_threshold)
        self.reset()

    def reset(self) -> None:
        self.phase = np.array([0.0, np.pi])
        self.standing = False

    def advance(self, command: np.ndarray) -> None:
        """One tick for command (3,) vx, vy [m/s], yaw rate [rad/s]."""
        self.phase = np.fmod(self.phase + self._phase_dt + np.pi, 2.0 * np.pi) - np.pi
        threshold = self.stand_threshold
        if np.hypot(command[0], command[1]) < threshold and abs(command[2]) < threshold:
            self.phase[:] = np.pi
            self.standing = True
        elif self.standing:
            self.phase = np.array([0.0, np.pi])
            self.standing = False


class LocomotionNet:
    """One holosoma locomotion network with its gait clock and last action.

    Attributes:
        joint_names: The network's joint order (from the ONNX metadata `dof_names`).
        kp, kd: (29,) its PD gains [N m/rad], [N m s/rad], network order.
        default_pose: (29,) [rad], network order.
        phase: (2,) gait clock of the left and right foot [rad], in [-pi, pi).
        last_action: (29,) the raw action the network sees next tick.
    """

    def __init__(self, cfg: LocomotionCfg | None = None):
        import onnxruntime

        self.cfg = cfg or LocomotionCfg()
        self.path = holosoma_model_path(self.cfg.model)
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = self.cfg.intra_op_threads
        options.inter_op_num_threads = 1
        self.session = onnxruntime.InferenceSession(str(self.path), options,
                                                    providers=["CPUExecutionProvider"])
        meta = self.session.get_modelmeta().custom_metadata_map
        try:
            self.joint_names = tuple(json.loads(meta["dof_names"]))
            self.kp = np.array(json.loads(meta["kp"]), dtype=float)
            self.kd = np.array(json.loads(meta["kd"]), dtype=float)
        except KeyError as exc:
            raise CheckpointError(
                f"{self.path.name}: ONNX metadata lacks {exc.args[0]!r}; a holosoma locomotion "
                "model carries dof_names, kp and kd") from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        n = len(self.joint_names)
        if (len(inputs) != 1 or list(inputs[0].shape) != [1, OBS_SIZE] or len(outputs) != 1
                or list(outputs[0].shape) != [1, n] or self.kp.shape != (n,)
                or self.kd.shape != (n,)):
            raise CheckpointError(
                f"{self.path.name}: expected one input [1, {OBS_SIZE}] and one output [1, {n}] "
                f"with {n} gains, got inputs {[i.shape for i in inputs]}, outputs "
                f"{[o.shape for o in outputs]}, {self.kp.size} kp, {self.kd.size} kd")
        self._input = inputs[0].name
        self.default_pose = np.array([HOLOSOMA_DEFAULT_POSE.get(j, 0.0) for j in self.joint_names])
        self.clock = GaitClock(self.cfg.gait_period_s, self.cfg.policy_period_s,
                               self.cfg.stand_threshold)
        self._obs = np.zeros((1, OBS_SIZE), dtype=np.float32)
        self.reset()

    def reset(self) -> None:
        """Zero the last action and start the clock as holosoma's policy start does."""
        self.last_action = np.zeros(len(self.joint_names))
        self.clock.reset()

    @property
    def phase(self) -> np.ndarray:
        """(2,) the gait clock of the left and right foot [rad]."""
        return self.clock.phase

    @property
    def standing(self) -> bool:
        """Whether the clock is frozen (the command below the stand threshold)."""
        return self.clock.standing

    def advance_clock(self, command: np.ndarray) -> None:
        """One tick of the gait clock for command (vx, vy, yaw rate) (holosoma's order of work:
        the clock moves before the observation is built)."""
        self.clock.advance(command)

    def observation(self, q, qd, pelvis_quat, angular_velocity, command) -> np.ndarray:
        """The (100,) float32 observation, from the state in the network's joint order.

        Args:
            q: (29,) joint angles [rad].
            qd: (29,) joint velocities [rad/s].
            pelvis_quat: (4,) pelvis orientation in the world (w, x, y, z).
            angular_velocity: (3,) pelvis angular velocity in the pelvis frame [rad/s].
            command: (3,) vx, vy [m/s] in the heading frame and yaw rate [rad/s].
        """
        gravity = quat_apply(quat_conjugate(pelvis_quat), np.array([0.0, 0.0, -1.0]))
        parts = {
            "actions": self.last_action,
            "base_ang_vel": angular_velocity,
            "command_ang_vel": command[2:3],
            "command_lin_vel": command[:2],
            "cos_phase": np.cos(self.phase),
            "dof_pos": np.asarray(q) - self.default_pose,
            "dof_vel": qd,
            "projected_gravity": gravity,
            "sin_phase": np.sin(self.phase),
        }
        obs = self._obs[0]
        start = 0
        for name, size, scale in OBS_TERMS:
            obs[start:start + size] = np.asarray(parts[name]) * scale
            start += size
        return obs.copy()

    def infer(self, observation: np.ndarray) -> np.ndarray:
        """Raw action (29,) for a (100,) observation; it becomes the next `last_action`."""
        self._obs[0] = observation
        action = self.session.run(None, {self._input: self._obs})[0][0].astype(float)
        action = np.clip(action, -self.cfg.action_clip, self.cfg.action_clip)
        self.last_action = action
        return action

    def targets(self, action: np.ndarray) -> np.ndarray:
        """Joint targets (29,) [rad] of a raw action, network order."""
        return self.default_pose + self.cfg.action_scale * action

    def step(self, q, qd, pelvis_quat, angular_velocity, command) -> np.ndarray:
        """Clock, observation, inference: the joint targets (29,) [rad] for this tick."""
        self.advance_clock(np.asarray(command, dtype=float))
        obs = self.observation(q, qd, pelvis_quat, angular_velocity, command)
        return self.targets(self.infer(obs))
