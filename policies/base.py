"""The policy interface: observation in, joint position targets out.

The server's loop calls, once per policy tick, `observe` (timed as the "observation" stage) and
then `act` (timed as "policy"). Arrays that cross this boundary are in the model's joint order
(`Policy.joint_names`, the 29 actuated G1 joints) and the world frame (Z up), quaternions
(w, x, y, z).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from sim.simulation import G1Sim


@dataclass(frozen=True)
class RobotState:
    """What the robot measures, at one policy tick.

    Attributes:
        time_s: Simulated time [s].
        q: (29,) joint angles [rad].
        qd: (29,) joint velocities [rad/s].
        pelvis_position: (3,) world [m] (privileged on a real robot).
        pelvis_quat: (4,) world orientation (the IMU).
        pelvis_linear_velocity: (3,) world [m/s] (privileged).
        pelvis_angular_velocity: (3,) in the pelvis frame [rad/s] (the IMU gyro).
        link_positions: (6, 3) tracked links, world [m], LINK_NAMES order.
        link_quats: (6, 4) tracked links, world.
        foot_forces: (2,) vertical contact force on the left and right foot [N].
    """

    time_s: float
    q: np.ndarray
    qd: np.ndarray
    pelvis_position: np.ndarray
    pelvis_quat: np.ndarray
    pelvis_linear_velocity: np.ndarray
    pelvis_angular_velocity: np.ndarray
    link_positions: np.ndarray
    link_quats: np.ndarray
    foot_forces: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @classmethod
    def from_sim(cls, sim: G1Sim) -> RobotState:
        """What the robot measures now, read from the simulator `sim` (arrays are copies).

        The one readout of the robot's state: the server's loop builds every tick's state with
        it, and so does anything else that feeds a policy from a `G1Sim`.
        """
        pelvis_position, pelvis_quat = sim.pelvis_pose()
        linear, angular = sim.pelvis_velocity()
        positions, quats = sim.link_poses()
        return cls(time_s=sim.time, q=sim.q, qd=sim.qd, pelvis_position=pelvis_position,
                   pelvis_quat=pelvis_quat, pelvis_linear_velocity=linear,
                   pelvis_angular_velocity=angular, link_positions=positions, link_quats=quats,
                   foot_forces=sim.foot_contact_forces())


@dataclass(frozen=True)
class PolicyInput:
    """Everything a policy may look at in one tick.

    Attributes:
        state: The robot.
        target_positions: (6, 3) mapped link targets T^r, world [m], LINK_NAMES order.
        target_quats: (6, 4) mapped link targets, world.
        policy_period_s: Time since the previous tick [s].
    """

    state: RobotState
    target_positions: np.ndarray
    target_quats: np.ndarray
    policy_period_s: float


@dataclass(frozen=True)
class PolicyOutput:
    """What a policy commands for the next tick.

    Attributes:
        joint_targets: (29,) position targets q_t [rad], model joint order.
        harness_target: (position (3,), quat (4,)) for the pelvis in `harness` base mode, or None.
        gravity_compensation: (29,) bool, joints that get the model's gravity torque added (an IK
            policy cannot compensate gravity through its targets; a learned policy does).
        info: Free-form numbers for status and recording (e.g. commanded velocity).
    """

    joint_targets: np.ndarray
    harness_target: tuple[np.ndarray, np.ndarray] | None = None
    gravity_compensation: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)


class Policy(ABC):
    """A controller that turns link targets and robot state into joint targets.

    Attributes:
        name: Shown in status, the console and reports (e.g. "ik", "loco-ik").
        joint_names: The 29 joint names in the order of every (29,) array.
        base_mode: The floating-base mode it needs ("free", "harness", "fixed").
        policy_period_s: The rate it was designed for [s].
        gains: Per-joint (kp, kd) it carries (a checkpoint's own), or None to use the server's
            gains from ω_n; where given, ω_n does not change them.
        gain_mask: (29,) bool, which joints `gains` applies to (None: all).
        feedforward_mask: (29,) bool, joints on which the server's velocity feedforward (eta)
            may act; elsewhere eta is 0, as for joints driven by a network trained without
            feedforward (None: all joints, the server's own per-joint eta).
        engage_orientations: Whether a soft engage (controller/engage.py) blends the link
            targets' orientations as well as their positions; False hands the operator's
            orientations to the policy at once and blends positions only.
    """

    name: str = "policy"
    base_mode: str = "harness"
    policy_period_s: float = 0.02
    gains: tuple[np.ndarray, np.ndarray] | None = None
    gain_mask: np.ndarray | None = None
    feedforward_mask: np.ndarray | None = None
    engage_orientations: bool = True

    def __init__(self, joint_names: list[str] | tuple[str, ...]):
        self.joint_names = tuple(joint_names)

    @abstractmethod
    def reset(self, state: RobotState, default_pose: np.ndarray) -> None:
        """Start from `state`; `default_pose` (29,) is the standing pose."""

    @abstractmethod
    def observe(self, inputs: PolicyInput) -> Any:
        """Build this policy's observation (the "observation" stage)."""

    @abstractmethod
    def act(self, observation: Any) -> PolicyOutput:
        """Infer the joint targets (the "policy" stage)."""
