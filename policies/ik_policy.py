"""The "ik" policy: whole-body inverse kinematics from the six mapped link targets.

A policy that needs no training, so the whole stack runs today. It solves for the 29 joint targets
that place the pelvis, torso, hands and feet at their mapped targets (mink, daqp, warm-started from
its previous solution, joint limits respected) and holds the pelvis with the `harness` base mode.
It cannot balance and cannot compensate gravity through its targets, so it asks the loop for the
model's gravity torque on every joint (as Unitree's xr_teleoperate does).

This is a joint-space stand-in for the paper's learned policy: its latency is the PD law's plus
the hold, not like-for-like with the paper's robot, whose policy anticipates through its motion
prior.
"""

from __future__ import annotations

import mujoco
import numpy as np

from policies.base import Policy, PolicyInput, PolicyOutput, RobotState
from policies.ik_solver import IKCfg, LinkIK


class IKPolicy(Policy):
    """Args:
    model: The simulated G1 model (free or harness base; mink moves its free joint).
    joint_names: The 29 joints, model order.
    cfg: Solver settings.
    """

    name = "ik"
    base_mode = "harness"

    def __init__(self, model: mujoco.MjModel, joint_names: list[str] | tuple[str, ...],
                 cfg: IKCfg | None = None):
        super().__init__(joint_names)
        # Two warm-started iterations per tick: at 50 Hz the targets move little between ticks, and
        # a third left the residual (0.84 mm) and the lag behind the targets (< 0.1 ms) unchanged.
        self.solver = LinkIK(model, cfg or IKCfg(iterations=2))
        self._model = model
        hinge = [model.joint(n).id for n in self.joint_names]
        self._joint_qpos = model.jnt_qposadr[hinge]
        self._free_qpos = model.jnt_qposadr[0] if model.jnt_type[0] == 0 else None
        self._gravity = np.ones(len(self.joint_names), dtype=bool)

    def reset(self, state: RobotState, default_pose: np.ndarray) -> None:
        q = self._model.qpos0.copy()
        if self._free_qpos is not None:
            a = self._free_qpos
            q[a:a + 3], q[a + 3:a + 7] = state.pelvis_position, state.pelvis_quat
        q[self._joint_qpos] = state.q
        self.solver.reset(q)

    def observe(self, inputs: PolicyInput) -> tuple[np.ndarray, np.ndarray]:
        return inputs.target_positions, inputs.target_quats

    def act(self, observation: tuple[np.ndarray, np.ndarray]) -> PolicyOutput:
        positions, quats = observation
        joint_targets = self.solver.solve(positions, quats)
        return PolicyOutput(joint_targets=joint_targets,
                            harness_target=(positions[0].copy(), quats[0].copy()),
                            gravity_compensation=self._gravity)


def build_ik_policy(sim, argument: str | None = None) -> IKPolicy:
    """The registry's builder of `ik` (policies/policy_registry.py) for the robot `sim`."""
    return IKPolicy(sim.model, sim.joint_names)
