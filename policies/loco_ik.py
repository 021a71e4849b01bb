"""`loco-ik`: a pretrained locomotion network on legs and waist, arm IK on the hands (free base).

Legs and waist follow the holosoma G1 locomotion network (`policies.locomotion`) with its own
gains. Its velocity command comes from the mapped pelvis targets: the target's planar velocity
and yaw rate (backward differences, low-pass filtered), plus a proportional pull towards the
target pelvis position and heading so that the robot does not drift away from the operator
over a long walk. A dead band on the command freezes the gait clock when the operator stands.

The arms follow IK of the mapped hand targets expressed in the mapped torso frame
(`policies.arm_ik`), with gravity compensation and the server's velocity feedforward. The
network keeps seeing its own last action for the arms, not the IK targets (feeding it the IK
targets made one of the networks tilt).

The position and heading feedback reads the pelvis pose in the world, which the simulator knows
exactly; a real robot would need odometry for it (set `position_gain = yaw_gain = 0` for pure
feedforward).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np

from controller.links import LEFT_HAND, PELVIS, RIGHT_HAND, TORSO
from controller.quaternion import (
    quat_apply,
    quat_conjugate,
    quat_from_axis_angle,
    quat_mul,
    yaw_of,
)
from policies.arm_ik import ArmIK, ArmIKCfg
from policies.base import Policy, PolicyInput, PolicyOutput, RobotState
from policies.errors import PolicyError
from policies.locomotion import LocomotionCfg, LocomotionNet
from sim import g1

__all__ = ["LocoIKCfg", "LocoIKObservation", "LocoIKPolicy"]


_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2.0 * np.pi) - np.pi)


@dataclass(kw_only=True)
class LocoIKCfg:
    """Attributes:
    locomotion: The network and its clock.
    arm_ik: The arm solver.
    velocity_filter_s: Time constant of the low-pass filter on the target velocities [s].
    position_gain: Planar pelvis position error -> velocity command [1/s].
    yaw_gain: Heading error -> yaw-rate command [1/s]. 2 kept a standing robot stepping to
        correct small heading errors (calibration, 120 s: 258 support switches and hands
        15.4 mm, against 3.9 mm at 1) and did not help pacing (0.68 against 0.69 m).
    integral_gain: Integral of the position and heading errors in the robot's heading frame ->
        command [1/s^2], integrated only while the robot steps. It cancels the network's own
        bias: with the arms stretched forward the PPO net walks ~0.35 m/s faster than
        commanded and turns slower, which no proportional gain removes.
    integral_limit: Clip of each integral command (m/s, rad/s).
    dead_band_mps: Below this planar command (and `dead_band_radps`) the robot stands [m/s].
    dead_band_radps: Yaw-rate dead band [rad/s].
    max_forward_mps: Clip of the forward (and backward) command [m/s]. Above the network's
        own top speed (measured with commands up to 2.5 m/s: ~0.7 m/s for "ppo", ~0.8 m/s for
        "fastsac") a higher clip still lets the command saturate the net while the robot is
        behind. Over 120 s of `pace` (a person walking back and forth at up to 1.4 m/s) 0.8 m/s
        and 1 rad/s left the pelvis 0.87 m from its target on average, 1.2 m/s and 2 rad/s
        0.69 m (README, *The learned student*).
    max_lateral_mps: Clip of the lateral command [m/s].
    max_yaw_rate: Clip of the yaw-rate command [rad/s]. A person turns round in ~2 s
        (peaks over 2 rad/s); at 1 rad/s the robot came out of each turn ~1.5 rad behind.
    arm_observation: What the network sees of the arms: "own_targets" (its own arm targets at
        zero velocity, as if they tracked it perfectly) or "measured" (the IK-driven arms as
        they are). With the arms stretched forward "measured" made the PPO net walk backwards
        at 1 m/s on a zero command; "own_targets" stands and walks.
    arm_frame: Where the hand targets are taken relative to, both local so that locomotion
        drift never pulls the arms. "torso": the hands relative to the mapped torso go to the
        same place relative to the robot's torso. "pelvis": the hands relative to the mapped
        pelvis go to the same place relative to the robot's pelvis (through the robot's
        measured torso pose). The network leans the torso ~0.19 rad forward (waist pitch) to
        stand with the arms stretched forward, which "torso" passes on to the hands (8.7 cm in
        the pelvis frame, where E_l_pos is measured); "pelvis" compensates it with the arms.
        Driving the waist from the torso target instead made the network fall within 1.3 s.
    balance_tilt: Tell the network where the arms put the centre of mass. It was trained with
        its own arms near its default pose; stretched forward they move the whole-body CoM
        ~3.7 cm forward, and the net then walks ~0.35 m/s faster than commanded, cannot walk
        backwards and circles when turning. The pelvis orientation it observes is tilted by
        atan(CoM shift / CoM height) (pitch and roll, ~0.05 rad for arms forward), so that it
        leans against the shift as it would against a real tilt. Measured with the arms held
        forward, 10 s: 0.1 m/s -> 0.08 m/s (was 0.35), -0.2 m/s -> -0.13 m/s (was +0.15),
        turning 0.3 rad/s in place drifts 0.05 m (was 2 m).
    """

    locomotion: LocomotionCfg = field(default_factory=LocomotionCfg)
    arm_ik: ArmIKCfg = field(default_factory=ArmIKCfg)
    velocity_filter_s: float = 0.3
    position_gain: float = 1.0
    yaw_gain: float = 1.0
    integral_gain: float = 0.4
    integral_limit: float = 0.5
    dead_band_mps: float = 0.08
    dead_band_radps: float = 0.08
    max_forward_mps: float = 1.2
    max_lateral_mps: float = 0.5
    max_yaw_rate: float = 2.0
    arm_observation: Literal["own_targets", "measured"] = "own_targets"
    arm_frame: Literal["torso", "pelvis"] = "pelvis"
    balance_tilt: bool = True


@dataclass(frozen=True)
class LocoIKObservation:
    """What `LocoIKPolicy.observe` builds for `act`.

    Attributes:
        command: (3,) vx, vy [m/s] in the robot's heading frame, yaw rate [rad/s].
        network_input: (100,) the locomotion network's observation.
        hand_positions: (2, 3) hand targets in the frame the robot's torso must match [m].
        hand_quats: (2, 4) hand target orientations in that frame.
    """

    command: np.ndarray
    network_input: np.ndarray
    hand_positions: np.ndarray
    hand_quats: np.ndarray


class OperatorCommand:
    """The locomotion command (vx, vy in the robot's heading frame, yaw rate) from the mapped
    pelvis targets: their velocity (backward difference, first-order filter), plus a pull
    towards the target pelvis position and heading with an integral (`position_gain`,
    `yaw_gain`, `integral_gain`; 0 makes it the operator's velocity alone), a dead band and
    clips. Stateful: one call per policy tick.

    Args:
        cfg: `LocoIKCfg` (its command fields are read on every call).
    """

    def __init__(self, cfg: LocoIKCfg):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._prev: tuple[np.ndarray, float] | None = None
        self._velocity = np.zeros(3)
        self._integral = np.zeros(3)

    def __call__(self, state: RobotState, positions: np.ndarray, quats: np.ndarray,
                 period_s: float) -> np.ndarray:
        """(3,) the command for `state` and the (6, 3) / (6, 4) targets of this tick."""
        cfg = self.cfg
        target_xy = positions[PELVIS, :2]
        target_yaw = float(yaw_of(quats[PELVIS]))
        if self._prev is not None and period_s > 0:
            prev_xy, prev_yaw = self._prev
            raw = np.array([*(target_xy - prev_xy) / period_s,
                            _wrap(target_yaw - prev_yaw) / period_s])
            alpha = period_s / (cfg.velocity_filter_s + period_s)
            self._velocity += alpha * (raw - self._velocity)
        self._prev = (target_xy.copy(), target_yaw)

        robot_yaw = float(yaw_of(state.pelvis_quat))
        c, s = np.cos(robot_yaw), np.sin(robot_yaw)
        to_heading = np.array([[c, s], [-s, c]])  # world -> robot heading frame
        error = np.array([*to_heading @ (target_xy - state.pelvis_position[:2]),
                          _wrap(target_yaw - robot_yaw)])
        intent = np.concatenate([to_heading @ self._velocity[:2], self._velocity[2:]])
        intent += np.array([cfg.position_gain, cfg.position_gain, cfg.yaw_gain]) * error
        # The dead band acts on what the operator asks for (feedforward + proportional), so a
        # wound-up integral never keeps a standing robot stepping.
        if np.hypot(intent[0], intent[1]) < cfg.dead_band_mps and abs(
                intent[2]) < cfg.dead_band_radps:
            return np.zeros(3)
        self._integral = np.clip(self._integral + cfg.integral_gain * error * period_s,
                                 -cfg.integral_limit, cfg.integral_limit)
        limits = np.array([cfg.max_forward_mps, cfg.max_lateral_mps, cfg.max_yaw_rate])
        return np.clip(intent + self._integral, -limits, limits)



class LocoIKPolicy(Policy):
    """Locomotion network on legs + waist, IK on the arms.

    Args:
        joint_names: The model's 29 joints, in the order of every (29,) array.
        model: A G1 model for the arm kinematics (its own MjData is used); built if None.
        cfg: Settings.
    """

    # The warm-started arm IK (policies/arm_ik.py) folds into a joint-limit minimum and stays
    # there (hands 1.6-1.8 rad off) when the hands' targets turn from the standing pose to the
    # calibration pose along a slerp while their positions travel (walk_turn, measured); with
    # the orientations given at once it does not. The positions still blend.
    engage_orientations = False
    name = "loco-ik"
    base_mode = "free"

    def __init__(self, joint_names: Sequence[str], model: mujoco.MjModel | None = None,
                 cfg: LocoIKCfg | None = None):
        super().__init__(joint_names)
        self.cfg = cfg or LocoIKCfg()
        self.net = LocomotionNet(self.cfg.locomotion)
        self.policy_period_s = self.cfg.locomotion.policy_period_s
        missing = sorted(set(self.net.joint_names) ^ set(self.joint_names))
        if missing:
            raise PolicyError(f"the locomotion network's joints differ from the model's: "
                              f"{', '.join(missing)}")
        # q_net = q_model[perm]; targets_model[perm] = targets_net.
        self._perm = np.array([self.joint_names.index(n) for n in self.net.joint_names])
        groups = [g1.joint_group(n) for n in self.joint_names]
        self.arm_mask = np.array([g == "arms" for g in groups])
        self._net_arms = self.arm_mask[self._perm]
        kp, kd = np.zeros(len(joint_names)), np.zeros(len(joint_names))
        kp[self._perm], kd[self._perm] = self.net.kp, self.net.kd
        self.gains = (kp, kd)
        self.gain_mask = ~self.arm_mask
        self.feedforward_mask = self.arm_mask.copy()
        if model is None:
            from sim.model import G1ModelCfg, shared_g1_model

            model = shared_g1_model(G1ModelCfg(base_mode="free", floor=False))
        self.ik = ArmIK(model, self.cfg.arm_ik)
        self._arm_index = np.array([self.joint_names.index(n) for n in self.ik.joint_names])
        self.command = OperatorCommand(self.cfg)

    def reset(self, state: RobotState, default_pose: np.ndarray) -> None:
        self.net.reset()
        self.ik.reset(np.asarray(state.q)[self._arm_index])
        self.command.reset()

    def _own_arm_targets(self) -> np.ndarray:
        targets = np.empty(len(self.joint_names))
        targets[self._perm] = self.net.targets(self.net.last_action)
        return targets[self._arm_index]

    def observe(self, inputs: PolicyInput) -> LocoIKObservation:
        state = inputs.state
        positions = np.asarray(inputs.target_positions, float)
        quats = np.asarray(inputs.target_quats, float)
        command = self.command(state, positions, quats, inputs.policy_period_s)
        self.net.advance_clock(command)
        q = np.asarray(state.q, float)[self._perm]
        qd = np.asarray(state.qd, float)[self._perm]
        if self.cfg.arm_observation == "own_targets":
            q[self._net_arms] = self.net.targets(self.net.last_action)[self._net_arms]
            qd[self._net_arms] = 0.0
        pelvis_quat = np.asarray(state.pelvis_quat, float)
        if self.cfg.balance_tilt:
            shift = self.ik.com_shift(np.asarray(state.q, float)[self._arm_index],
                                      self._own_arm_targets())
            h = self.ik.com_height_m
            pitch, roll = np.arctan2(shift[0], h), -np.arctan2(shift[1], h)
            pelvis_quat = quat_mul(quat_mul(pelvis_quat, quat_from_axis_angle(_Y, pitch)),
                                   quat_from_axis_angle(_X, roll))
        network_input = self.net.observation(q, qd, pelvis_quat, state.pelvis_angular_velocity,
                                             command)
        hands = [LEFT_HAND, RIGHT_HAND]
        if self.cfg.arm_frame == "torso":
            frame_p, frame_q = positions[TORSO], quats[TORSO]
        else:
            # The target pelvis frame, placed where the robot's pelvis is relative to its torso,
            # i.e. T_target_torso' = T_target_pelvis (T_robot_pelvis^-1 T_robot_torso).
            robot_p, robot_q = state.link_positions, state.link_quats
            robot_inv = quat_conjugate(robot_q[PELVIS])
            rel_p = quat_apply(robot_inv, robot_p[TORSO] - robot_p[PELVIS])
            rel_q = quat_mul(robot_inv, robot_q[TORSO])
            frame_p = positions[PELVIS] + quat_apply(quats[PELVIS], rel_p)
            frame_q = quat_mul(quats[PELVIS], rel_q)
        frame_inv = quat_conjugate(frame_q)
        hand_positions = quat_apply(frame_inv, positions[hands] - frame_p)
        hand_quats = quat_mul(frame_inv, quats[hands])
        return LocoIKObservation(command, network_input, hand_positions, hand_quats)

    def act(self, observation: LocoIKObservation) -> PolicyOutput:
        action = self.net.infer(observation.network_input)
        targets = np.empty(len(self.joint_names))
        targets[self._perm] = self.net.targets(action)
        targets[self._arm_index] = self.ik.solve(observation.hand_positions,
                                                 observation.hand_quats)
        cmd = observation.command
        return PolicyOutput(
            joint_targets=targets,
            gravity_compensation=self.arm_mask.copy(),
            info={"command_vx_mps": float(cmd[0]), "command_vy_mps": float(cmd[1]),
                  "command_yaw_rate": float(cmd[2]), "gait_standing": bool(self.net.standing)},
        )


def build_loco_ik_policy(sim, argument: str | None = None) -> LocoIKPolicy:
    """The registry's builder of `loco-ik[:MODEL]` (policies/policy_registry.py).

    Args:
        sim: The simulated G1.
        argument: The locomotion network: "ppo", "fastsac" or an ONNX file; None for the default.

    The locomotion net was trained at one rate, so the loop must run at it (`required_period_s`).
    """
    cfg = LocoIKCfg() if argument is None else LocoIKCfg(locomotion=LocomotionCfg(model=argument))
    policy = LocoIKPolicy(sim.joint_names, cfg=cfg)
    policy.required_period_s = policy.policy_period_s
    return policy
