"""The loop's published state: an immutable snapshot per tick that readers never mutate.

The console renders from it and the API reports from it; neither touches the simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Snapshot:
    """One tick's state. Arrays are copies owned by the snapshot.

    Attributes:
        tick: Policy ticks since start.
        time_s: Simulated time [s].
        qpos: (nq,) full MuJoCo configuration (for rendering).
        q, qd, q_target, torque: (29,) joints [rad], [rad/s], [rad], [N m].
        link_positions, link_quats: (6, 3), (6, 4) the robot's tracked links.
        target_positions, target_quats: the mapped link targets, or None before calibration.
        operator_positions, operator_quats: the operator's tracked links (our frame), or None.
        safety: "waiting", "running", "hold" or "damped"; safety_reason says why.
        status: Everything else the console and API show (policy, base mode, source, tuning,
            gains, calibration, rates, timings, latency, tracking, streams, recording).
    """

    tick: int
    time_s: float
    qpos: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_target: np.ndarray
    torque: np.ndarray
    link_positions: np.ndarray
    link_quats: np.ndarray
    target_positions: np.ndarray | None
    target_quats: np.ndarray | None
    operator_positions: np.ndarray | None
    operator_quats: np.ndarray | None
    safety: str
    safety_reason: str
    status: dict[str, Any] = field(default_factory=dict)
