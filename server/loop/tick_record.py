"""What the loop did in one policy tick, handed to listeners (recorder, state publisher)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from server.io.frames import PoseFrame
    from sim.scenes import SceneStatus


@dataclass(frozen=True)
class TickRecord:
    """One policy tick. Arrays are (29,) in model joint order unless said otherwise.

    Attributes:
        tick: Tick index since the loop started.
        time_s: Simulated time at the start of the tick [s].
        wall_ns: Loop clock at the start of the tick (monotonic ns; sim ns in lock-step).
        frame: The operator frame the tick used (raw poses as received, our frame), or None.
        target_positions, target_quats: (6, 3), (6, 4) mapped link targets, or None.
        observation: The policy's observation (an array for learned policies), or None.
        action: Joint targets q_t the tick installed [rad].
        target_velocity: The feedforward velocity q̇_t [rad/s].
        q, qd: Joint state at the start of the tick.
        torque: Applied torque in the tick's last physics step [N m].
        kp, kd, eta: Gains in force.
        link_positions, link_quats: (6, 3), (6, 4) the robot's links at the start of the tick.
        pelvis_linear_velocity, pelvis_angular_velocity: (3,) world / pelvis frame.
        stage_ms: Stage durations of this tick [ms] (NaN where a stage did not run).
        errors: Per-link errors at the start of the tick: (3, 6) rows E_pos, E_l_pos, E_l_rot,
            or None without targets.
        safety: The safety state.
        foot_forces: (2,) vertical contact force on the left and right foot [N].
        objects: (objects, 13) the task scene's movable objects at the start of the tick
            (`sim.scenes.SceneRuntime.object_state`), or None in the empty scene.
        scene: The scene's task state at the start of the tick, or None in the empty scene.
    """

    tick: int
    time_s: float
    wall_ns: int
    frame: PoseFrame | None  # noqa: F821 (imported for type checking only)
    target_positions: np.ndarray | None
    target_quats: np.ndarray | None
    observation: np.ndarray | None
    action: np.ndarray
    target_velocity: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    torque: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    eta: np.ndarray
    link_positions: np.ndarray
    link_quats: np.ndarray
    pelvis_linear_velocity: np.ndarray
    pelvis_angular_velocity: np.ndarray
    stage_ms: dict[str, float]
    errors: np.ndarray | None
    safety: str
    foot_forces: np.ndarray | None = None
    objects: np.ndarray | None = None
    scene: SceneStatus | None = None  # noqa: F821 (imported for type checking only)
