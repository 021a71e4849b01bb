"""DAgger in the real loop: who acts each tick, and the expert's label of every visited state.

`DaggerPolicy` is the loop's policy during a training episode. Each tick it builds the student's
observation exactly as the deployed student does (`StudentPolicy.observe`), runs the privileged
expert on the targets h ahead (`FutureTargets`), both on the state as noisy sensors measure it,
and lets the expert act with probability beta, else the student. Either way the expert's joint
targets at the state the robot is actually in, as a raw action (targets = default + scale *
action), are the label of the student's observation: with the student acting that is DAgger's
relabelling of the student's own states.

The expert is stateful (gait clock, velocity filter, IK warm start) and runs every tick on its
own outputs, whoever acts. The student's `last_action` term holds the action that was applied:
its own, or the expert's label when the expert acted.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from policies.base import Policy, PolicyInput, PolicyOutput, RobotState
from policies.errors import PolicyError
from policies.training.student_policy import StudentPolicy

__all__ = ["DaggerPolicy", "Dataset", "beta_of"]


def beta_of(iteration: int, decay: float) -> float:
    """Probability that the expert acts in a tick of `iteration` (1 in iteration 0)."""
    return 1.0 if iteration == 0 else float(decay) ** iteration


class Dataset:
    """The aggregated data set: student observations and the expert's labels, as appended."""

    def __init__(self, obs_size: int) -> None:
        self.obs_size = int(obs_size)
        self._obs: list[np.ndarray] = []
        self._labels: list[np.ndarray] = []
        self._tags: list[int] = []

    def add(self, obs: np.ndarray, labels: np.ndarray, tag: int) -> None:
        """Append (N, obs_size) observations and (N, 29) labels, tagged (e.g. the iteration)."""
        if len(obs) != len(labels):
            raise ValueError(f"{len(obs)} observations but {len(labels)} labels")
        if np.ndim(obs) != 2 or np.shape(obs)[1] != self.obs_size:
            raise ValueError(f"observations of shape {np.shape(obs)}, "
                             f"expected (N, {self.obs_size})")
        if len(obs):
            self._obs.append(np.asarray(obs, np.float32))
            self._labels.append(np.asarray(labels, np.float32))
            self._tags.append(tag)

    def __len__(self) -> int:
        return sum(len(o) for o in self._obs)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, obs_size) observations and (N, 29) labels, everything so far."""
        if not self._obs:
            return np.zeros((0, self.obs_size), np.float32), np.zeros((0, 29), np.float32)
        return np.concatenate(self._obs), np.concatenate(self._labels)


class DaggerPolicy(Policy):
    """Args:
    expert: The `loco-ik` policy the loop built (its gains and masks stay in force).
    student: The current student (its observation builder runs every tick; it acts only
        where `beta` says).
    future: The expert's targets from the loop's (`FutureTargets`).
    to_action: Joint targets -> raw action (`targets_to_action`).
    beta: Probability that the expert acts in a tick.
    noise: Robot state -> the state as noisy sensors measure it (both the student and the
        expert act on it).
    rng: Where the mixing is drawn from.
    keep_inputs: Keep every tick's expert input (`expert_inputs`, for tests).
    disturbance: () -> (29,) offsets added to the applied joint targets [rad] (not to the
        labels): the robot strays from where the acting policy would keep it and the expert
        shows how to come back (DART, Laskey et al. 2017); None for none.

    Attributes:
        observations, labels, student_acted: One entry per tick (lists of arrays and bools).
        expert_inputs: The expert's PolicyInput of every tick (kept only if `keep_inputs`).
    """

    name = "dagger"
    base_mode = "free"

    def __init__(self, expert: Policy, student: StudentPolicy,
                 future: Callable[[PolicyInput], PolicyInput],
                 to_action: Callable[[np.ndarray], np.ndarray], beta: float,
                 noise: Callable[[RobotState], RobotState], rng: np.random.Generator,
                 keep_inputs: bool = False,
                 disturbance: Callable[[], np.ndarray] | None = None):
        super().__init__(expert.joint_names)
        self.expert, self.student, self.future = expert, student, future
        self.to_action, self.beta, self.noise, self.rng = to_action, beta, noise, rng
        self.policy_period_s = expert.policy_period_s
        self.gains, self.gain_mask = expert.gains, expert.gain_mask
        self.feedforward_mask = expert.feedforward_mask
        self.engage_orientations = expert.engage_orientations
        self.keep_inputs = keep_inputs
        self.disturbance = disturbance
        self.observations: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.student_acted: list[bool] = []
        self.expert_inputs: list[PolicyInput] = []

    def reset(self, state: RobotState, default_pose: np.ndarray) -> None:
        self.expert.reset(state, default_pose)
        self.student.reset(state, default_pose)

    def observe(self, inputs: PolicyInput):
        inputs = dataclasses.replace(inputs, state=self.noise(inputs.state))
        student_obs = self.student.observe(inputs)
        expert_input = self.future(inputs)
        if self.keep_inputs:
            self.expert_inputs.append(expert_input)
        return student_obs, self.expert.observe(expert_input)

    def act(self, observation) -> PolicyOutput:
        student_obs, expert_obs = observation
        expert_out = self.expert.act(expert_obs)
        mask = expert_out.gravity_compensation
        if mask is None or not np.array_equal(mask, self.student.gravity_mask):
            # The student's file names the joints with compensation: they must be the expert's.
            raise PolicyError("the expert's gravity-compensated joints are not the student's")
        label = self.to_action(expert_out.joint_targets)
        student_acts = bool(self.rng.random() >= self.beta)
        if student_acts:
            out = self.student.act(student_obs)
            targets, gravity = out.joint_targets, out.gravity_compensation
        else:
            self.student.set_last_action(label)
            targets, gravity = expert_out.joint_targets, expert_out.gravity_compensation
        if self.disturbance is not None:
            targets = targets + self.disturbance()
        self.observations.append(student_obs)
        self.labels.append(label.astype(np.float32))
        self.student_acted.append(student_acts)
        return PolicyOutput(joint_targets=targets, gravity_compensation=gravity,
                            info={**expert_out.info, "student_acted": student_acts})
