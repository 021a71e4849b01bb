"""Domain randomisation: the robot's masses and friction, and noise on what its sensors measure.

The loop's simulation steps the process-wide shared model (`sim.model.shared_g1_model`: read it,
never write it), so `PrivateModel` copies it once and, per episode, writes scaled masses,
inertias and friction into the copy and swaps it into the loop's `G1Sim` with a fresh MjData.
The controller's own model terms stay nominal, as on a real robot: `G1Sim.gravity_torque` keeps
the subtree masses it read at construction, and the loop's gains come from the calibrated
inertias.
"""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np

from controller.quaternion import quat_from_axis_angle, quat_mul
from policies.base import RobotState
from policies.training.config import RandomisationCfg

__all__ = ["PrivateModel", "SensorNoise", "TargetDisturbance"]


class PrivateModel:
    """A private copy of a shared model whose physical parameters are redrawn per episode.

    Args:
        shared: The model to copy (left unchanged).
    """

    def __init__(self, shared: mujoco.MjModel):
        self.shared = shared
        self.model = copy.copy(shared)  # MjModel's copy is deep: its own arrays
        self._mass = shared.body_mass.copy()
        self._inertia = shared.body_inertia.copy()
        self._friction = shared.geom_friction.copy()

    def draw(self, cfg: RandomisationCfg, rng: np.random.Generator) -> dict:
        """Scale the copy's masses, inertias (per body) and friction (one factor); returns the
        factors drawn (for the log)."""
        m = self.model
        scale = rng.uniform(1.0 - cfg.mass_scale, 1.0 + cfg.mass_scale, size=m.nbody)
        scale[0] = 1.0  # the world body
        m.body_mass[:] = self._mass * scale
        m.body_inertia[:] = self._inertia * scale[:, None]
        friction = float(rng.uniform(1.0 - cfg.friction_scale, 1.0 + cfg.friction_scale))
        m.geom_friction[:] = self._friction
        m.geom_friction[:, 0] *= friction
        # Derived constants (subtree masses, inverse weights) follow the new masses.
        mujoco.mj_setConst(m, mujoco.MjData(m))
        return {"mass_kg": float(m.body_mass.sum()), "friction_scale": friction}

    def install(self, sim) -> None:
        """Make `sim` (a `sim.simulation.G1Sim` built on `shared`) step the copy from its
        standing keyframe."""
        if sim.model is not self.shared:
            raise ValueError("the simulation was not built on the model this copy was made of")
        sim.model = self.model
        sim.data = mujoco.MjData(self.model)
        sim.reset("stand")


class SensorNoise:
    """Gaussian noise on what the robot's sensors measure: joint angles and velocities, the
    gyro and the IMU's orientation (a small random rotation).

    The expert and the student both act on the noisy state, so the label of a noisy
    observation is the expert's answer to that very observation. Noise on the student's input
    alone would teach it to ignore its proprioception (regression dilution: errors in the
    inputs bias the fitted gains towards zero), and its closed loop falls where the expert's
    stands.

    Args:
        cfg: The standard deviations.
        rng: Where the noise is drawn from.
    """

    def __init__(self, cfg: RandomisationCfg, rng: np.random.Generator):
        self.cfg, self._rng = cfg, rng

    def __call__(self, state: RobotState) -> RobotState:
        """`state` as the noisy sensors report it (a new RobotState)."""
        cfg, rng = self.cfg, self._rng
        n = len(state.q)
        tilt = rng.normal(0.0, cfg.rotation_noise, 3)
        angle = float(np.linalg.norm(tilt))
        quat = state.pelvis_quat
        if angle > 0.0:
            quat = quat_mul(quat_from_axis_angle(tilt / angle, angle), quat)
        return dataclasses.replace(
            state, q=state.q + rng.normal(0.0, cfg.joint_pos_noise_rad, n),
            qd=state.qd + rng.normal(0.0, cfg.joint_vel_noise_radps, n),
            pelvis_angular_velocity=state.pelvis_angular_velocity
            + rng.normal(0.0, cfg.gyro_noise_radps, 3),
            pelvis_quat=np.asarray(quat, float))


class TargetDisturbance:
    """Ornstein-Uhlenbeck offsets on the applied joint targets: `std_rad` stationary standard
    deviation, correlation time `tau_s`, one draw per policy tick of `period_s`.

    Correlated over a few ticks, they push the robot off the expert's path far enough for its
    labels to show the way back (white noise at 50 Hz is filtered out by the PD law).
    """

    def __init__(self, std_rad: float, tau_s: float, period_s: float, n: int,
                 rng: np.random.Generator):
        self._rho = float(np.exp(-period_s / tau_s))
        self._std = float(std_rad)
        self._rng = rng
        self._value = rng.normal(0.0, std_rad, n)

    def __call__(self) -> np.ndarray:
        innovation = self._rng.normal(0.0, self._std, self._value.shape)
        self._value = self._rho * self._value + np.sqrt(1.0 - self._rho ** 2) * innovation
        return self._value.copy()
