"""Joint-space inverse kinematics on the six tracked links (mink, daqp).

Used twice: as the paper's "Joint-Space (raw)" baseline in the mapping benchmark (six frame tasks,
a few warm-started iterations per frame), and inside the IK policy that drives the G1 without a
learned network.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from sim import g1

# Per-link task weights (position, orientation), in LINK_NAMES order. The torso's position is
# implied by the pelvis, so only its orientation is weighted.
DEFAULT_COSTS: tuple[tuple[float, float], ...] = (
    (1.0, 1.0),  # pelvis
    (0.0, 1.0),  # torso
    (1.0, 0.5),  # left hand
    (1.0, 0.5),  # right hand
    (1.0, 0.5),  # left foot
    (1.0, 0.5),  # right foot
)


@dataclass(kw_only=True)
class IKCfg:
    """Attributes:
    iterations: Solver iterations per call (warm-started from the last solution).
    dt: Integration step of the IK velocity in [s]; it scales the joint-limit constraint.
    damping: Levenberg-Marquardt damping of the QP.
    costs: Per-link (position, orientation) weights.
    joint_limits: Keep the solution within the model's joint ranges.
    posture_cost: Weight of a posture task towards the model's first keyframe (the standing
        pose). Small: it only resolves the arms' redundancy (with a straight arm, shoulder yaw
        and wrist roll share an axis and would otherwise drift against each other); 0 disables.
    solver: A qpsolvers backend.
    """

    iterations: int = 3
    dt: float = 0.02
    damping: float = 1e-3
    costs: Sequence[tuple[float, float]] = DEFAULT_COSTS
    joint_limits: bool = True
    posture_cost: float = 0.01
    solver: str = "daqp"


class LinkIK:
    """IK from six link targets to a full configuration (free base + 29 joints).

    Args:
        model: A G1 model with a free base (mink moves the base too).
        cfg: Solver settings.
        q_init: Initial configuration (nq,); the model's first keyframe if None.
    """

    def __init__(self, model: mujoco.MjModel, cfg: IKCfg | None = None,
                 q_init: np.ndarray | None = None):
        self.cfg = cfg or IKCfg()
        self.model = model
        q0 = model.key_qpos[0].copy() if q_init is None and model.nkey else q_init
        self.configuration = mink.Configuration(model, q0)
        self.tasks = [
            mink.FrameTask(body, "body", position_cost=pos, orientation_cost=rot, lm_damping=1.0)
            for body, (pos, rot) in zip(g1.TRACKED_BODIES, self.cfg.costs, strict=True)
        ]
        if self.cfg.posture_cost > 0 and model.nkey:
            posture = mink.PostureTask(model, cost=self.cfg.posture_cost)
            posture.set_target(model.key_qpos[0])
            self.tasks.append(posture)
        self.limits = [mink.ConfigurationLimit(model)] if self.cfg.joint_limits else None
        hinge = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        self._joint_qpos = model.jnt_qposadr[hinge]

    def reset(self, q: np.ndarray) -> None:
        """Warm start from configuration q (nq,)."""
        self.configuration.update(q)

    def solve(self, positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
        """Joint angles (29,) [rad] that place the links at the targets.

        Args:
            positions: (6, 3) target positions [m], LINK_NAMES order.
            quats: (6, 4) target orientations (w, x, y, z).
        """
        for task, p, q in zip(self.tasks[:6], positions, quats, strict=True):
            task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3(q), p))
        cfg = self.cfg
        for _ in range(cfg.iterations):
            velocity = mink.solve_ik(self.configuration, self.tasks, cfg.dt, cfg.solver,
                                     damping=cfg.damping, limits=self.limits)
            self.configuration.integrate_inplace(velocity, cfg.dt)
        return self.configuration.q[self._joint_qpos].copy()

    @property
    def q(self) -> np.ndarray:
        """The full configuration (nq,) of the last solution."""
        return self.configuration.q.copy()
