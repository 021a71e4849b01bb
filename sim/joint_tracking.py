"""One joint of the fixed-base G1 tracking a sine (or a ramp) under the feedforward PD law.

This is the paper's low-level experiment (Sec. VI-B): a sine target on one joint while every
other joint holds its pose under its own PD, gravity compensated from the model (at ω_n = 10 the
gains are soft enough that gravity alone would shift the delay by tens of milliseconds).

Two target modes: "continuous" updates the target every physics step; "zoh" samples it at the
policy period and holds it, with the feedforward velocity the backward difference of consecutive
held targets, as the real-time loop does.

`target_sequence` computes the targets of either mode once; `track_sine` steps them through a
Python loop with `controller.pd.pd_torque` (the server's law), and `sim.delay_experiment` runs
many of them at once inside MuJoCo (`sim.pd_rollout`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from controller.gains import gains_from_impedance
from controller.pd import pd_torque
from sim.model import G1ModelCfg
from sim.simulation import G1Sim

TargetMode = Literal["continuous", "zoh"]
Signal = Literal["sine", "ramp"]


@dataclass(kw_only=True)
class SineTrackingCfg:
    """Attributes:
    joint: The joint under test.
    omega: Target frequency in [rad/s] (the paper: 3.14).
    amplitude: Target amplitude in [rad].
    omega_n: Closed-loop natural frequency in [rad/s].
    zeta: Damping ratio.
    eta: Velocity feedforward ratio of the joint under test.
    mode: "continuous" or "zoh".
    policy_period_s: Hold period of "zoh" targets in [s].
    duration_s: Simulated time in [s].
    timestep: Physics step in [s].
    pose: Keyframe the robot starts in and holds ("stand" or "calibration").
    gravity_compensation: Add the model's gravity torque on every joint.
    signal: "sine" (amplitude A sin(ω t) around the pose) or "ramp" (constant velocity
        `ramp_velocity`, centred on the pose over `duration_s`; the joint starts at rest at the
        ramp's start).
    ramp_velocity: Velocity of the ramp in [rad/s].
    """

    joint: str = "left_elbow_joint"
    omega: float = 3.14
    amplitude: float = 0.2
    omega_n: float = 10.0
    zeta: float = 1.0
    eta: float = 0.0
    mode: TargetMode = "continuous"
    policy_period_s: float = 0.02
    duration_s: float = 12.0
    timestep: float = 0.001
    pose: str = "stand"
    gravity_compensation: bool = True
    signal: Signal = "sine"
    ramp_velocity: float = 0.2

    def __post_init__(self) -> None:
        if self.mode not in ("continuous", "zoh"):
            raise ValueError(f"mode must be 'continuous' or 'zoh', got {self.mode!r}")
        if self.signal not in ("sine", "ramp"):
            raise ValueError(f"signal must be 'sine' or 'ramp', got {self.signal!r}")

    @property
    def hold_steps(self) -> int:
        """Physics steps per target update (1 in "continuous" mode)."""
        if self.mode == "continuous":
            return 1
        return max(1, round(self.policy_period_s / self.timestep))

    def steps(self) -> int:
        """Physics steps in `duration_s`."""
        return round(self.duration_s / self.timestep)

    def reference(self, t: np.ndarray) -> np.ndarray:
        """The continuous reference minus the pose, at times `t` [s], in [rad]."""
        t = np.asarray(t, dtype=float)
        if self.signal == "ramp":
            return self.ramp_velocity * (t - 0.5 * self.duration_s)
        return self.amplitude * np.sin(self.omega * t)


def target_sequence(cfg: SineTrackingCfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference, target and target velocity at every physics step, relative to the pose.

    Step k (time k dt) sees the target last sampled at a multiple of `cfg.hold_steps`, and the
    backward difference of the last two samples over their period (zero for the first sample).

    Returns:
        reference, q_target [rad] and qd_target [rad/s], each (cfg.steps(),).
    """
    steps, hold, dt = cfg.steps(), cfg.hold_steps, cfg.timestep
    k = np.arange(steps)
    reference = cfg.reference(k * dt)
    sample = (k // hold) * hold
    q_target = cfg.reference(sample * dt)
    previous = cfg.reference(np.maximum(sample - hold, 0) * dt)
    qd_target = np.where(sample > 0, (q_target - previous) / (hold * dt), 0.0)
    return reference, q_target, qd_target


@dataclass(frozen=True)
class SineTrackingResult:
    """Sampled every physics step.

    Attributes:
        time_s: (n,) simulated time.
        reference: (n,) the continuous reference (sine or ramp) around the pose, [rad].
        target: (n,) the target the PD law saw (held in "zoh" mode), [rad].
        position: (n,) the joint's angle, [rad].
        velocity: (n,) the joint's velocity, [rad/s].
        target_velocity: (n,) the feedforward velocity the PD law saw, [rad/s].
        inertia: Effective inertia the gains were computed from, [kg m^2].
    """

    time_s: np.ndarray
    reference: np.ndarray
    target: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    target_velocity: np.ndarray
    inertia: float


def track_sine(cfg: SineTrackingCfg, inertia: np.ndarray | None = None,
               sim: G1Sim | None = None) -> SineTrackingResult:
    """Run the experiment.

    Args:
        cfg: What to run.
        inertia: (29,) effective inertias [kg m^2] for the gains; the joint-space inertia matrix
            diagonal at the pose (armature included) if None.
        sim: A fixed-base G1Sim to reuse; built if None.
    """
    if sim is None:
        sim = G1Sim(G1ModelCfg(base_mode="fixed", floor=False, timestep=cfg.timestep))
    sim.reset(cfg.pose)
    i = sim.joint_index(cfg.joint)
    if inertia is None:
        inertia = sim.joint_inertia_diagonal()
    kp, kd = gains_from_impedance(np.asarray(inertia, float), cfg.omega_n, cfg.zeta)
    eta = np.zeros(29)
    eta[i] = cfg.eta
    hold = sim.q
    reference, target, target_velocity = target_sequence(cfg)
    start = hold.copy()
    start[i] += target[0]
    sim.set_joint_state(start)
    q_target = hold.copy()
    qd_target = np.zeros(29)
    steps = cfg.steps()

    qpos_adr, dof_adr = sim.qpos_address[i], sim.dof_address[i]
    out = np.empty((6, steps))
    for k in range(steps):
        q_target[i] = hold[i] + target[k]
        qd_target[i] = target_velocity[k]
        torque = pd_torque(sim.q, sim.qd, q_target, qd_target, kp, kd, eta, sim.effort_limit)
        if cfg.gravity_compensation:
            torque += sim.gravity_torque()
        out[:, k] = (k * sim.timestep, hold[i] + reference[k], q_target[i],
                     sim.data.qpos[qpos_adr], sim.data.qvel[dof_adr], qd_target[i])
        sim.step(torque)
    time_s, reference_rad, target_rad, position, velocity, velocity_target = out
    return SineTrackingResult(time_s=time_s, reference=reference_rad, target=target_rad,
                              position=position, velocity=velocity,
                              target_velocity=velocity_target, inertia=float(inertia[i]))
