"""Joint PD law with velocity feedforward (paper Sec. III-B).

``tau = clip(kp (q_t - q) - kd qd + eta kd qd_t, -limit, +limit)``. With ``eta = 0`` this is the
position-only PD of learning-based locomotion; ``eta = 1`` feeds the full target velocity through
the damping term, which removes the steady lag on constant-velocity targets.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controller.errors import ParameterError, ShapeError

__all__ = ["INDIRECT_DRIVE_KEYS", "FeedforwardPD", "default_eta", "pd_torque", "target_velocity"]

#: Joint-name fragments of the linkage-driven joints, where the paper turns feedforward off.
INDIRECT_DRIVE_KEYS = ("ankle", "waist_roll", "waist_pitch")


def pd_torque(q, qd, q_target, qd_target, kp, kd, eta, effort_limit) -> np.ndarray:
    """PD torque with velocity feedforward, clipped to the effort limits.

    All arguments broadcast; per joint arrays have shape (n,) (or (..., n) for batches).

    Args:
        q: Joint positions [rad].
        qd: Joint velocities [rad/s].
        q_target: Target positions [rad].
        qd_target: Target velocities [rad/s].
        kp: Stiffness [N m/rad].
        kd: Damping [N m s/rad].
        eta: Feedforward ratio in [0, 1].
        effort_limit: Symmetric torque limits [N m] (np.inf for none).

    Returns:
        Joint torques [N m].
    """
    tau = kp * (np.asarray(q_target) - q) - kd * (np.asarray(qd) - eta * np.asarray(qd_target))
    return np.clip(tau, -effort_limit, effort_limit)


def target_velocity(q_target, q_target_prev, period_s: float) -> np.ndarray:
    """Backward-difference target velocity ``(q_t - q_t_prev) / period_s`` [rad/s]."""
    if not period_s > 0.0:
        raise ParameterError(f"period_s must be positive, got {period_s}")
    return (np.asarray(q_target, dtype=float) - q_target_prev) / period_s


def default_eta(joint_names: Sequence[str], eta_direct: float) -> np.ndarray:
    """Per-joint feedforward ratios: 0 for indirect (linkage) drives, ``eta_direct`` elsewhere.

    The ankles and the waist roll/pitch are driven through linkages whose velocity feedforward
    the paper switches off.

    Args:
        joint_names: Joint names, in the order of the returned array.
        eta_direct: Ratio for the directly driven joints, in [0, 1].

    Returns:
        Ratios, shape (len(joint_names),).
    """
    if not 0.0 <= eta_direct <= 1.0:
        raise ParameterError(f"eta_direct must lie in [0, 1], got {eta_direct}")
    return np.array(
        [0.0 if any(k in name for k in INDIRECT_DRIVE_KEYS) else eta_direct for name in joint_names]
    )


class FeedforwardPD:
    """Holds the current target and its backward-difference velocity, and computes torques.

    Args:
        kp: Stiffness per joint, shape (n,), [N m/rad], non-negative.
        kd: Damping per joint, shape (n,), [N m s/rad], non-negative.
        eta: Feedforward ratio per joint (or a scalar), in [0, 1].
        effort_limit: Torque limit per joint (or a scalar), [N m], positive.
    """

    def __init__(self, kp, kd, eta, effort_limit) -> None:
        kp = np.array(kp, dtype=float)
        if kp.ndim != 1:
            raise ShapeError(f"kp must have shape (n,), got {kp.shape}")
        n = kp.shape[0]
        self.kp = kp
        self.kd = self._per_joint("kd", kd, n)
        self.effort_limit = self._per_joint("effort_limit", effort_limit, n)
        if np.any(kp < 0) or np.any(self.kd < 0) or np.any(~(self.effort_limit > 0)):
            raise ParameterError("kp and kd must be non-negative and effort_limit positive")
        self.eta = np.zeros(n)
        self.set_eta(eta)
        self.q_target: np.ndarray | None = None
        self.qd_target = np.zeros(n)

    @staticmethod
    def _per_joint(name: str, value, n: int) -> np.ndarray:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(arr) | np.isposinf(arr)):
            raise ParameterError(f"{name} must not be NaN")
        return arr

    @property
    def num_joints(self) -> int:
        return self.kp.shape[0]

    def set_eta(self, eta) -> None:
        """Change the feedforward ratios (scalar or (n,)), each in [0, 1]."""
        eta = self._per_joint("eta", eta, self.num_joints)
        if np.any(eta < 0.0) or np.any(eta > 1.0):
            raise ParameterError(f"eta must lie in [0, 1], got {eta}")
        self.eta = eta

    def set_target(self, q_target, period_s: float) -> None:
        """Take a new target; its velocity is the backward difference over ``period_s`` [s].

        The first target after construction or :meth:`reset` gets zero velocity.
        """
        q_target = np.array(q_target, dtype=float)
        if q_target.shape != (self.num_joints,):
            raise ShapeError(f"q_target must have shape ({self.num_joints},), got {q_target.shape}")
        if self.q_target is None:
            self.qd_target = np.zeros(self.num_joints)
        else:
            self.qd_target = target_velocity(q_target, self.q_target, period_s)
        self.q_target = q_target

    def reset(self) -> None:
        """Forget the target (the next one starts at zero velocity)."""
        self.q_target = None
        self.qd_target = np.zeros(self.num_joints)

    def torque(self, q, qd) -> np.ndarray:
        """Torques [N m] for joint positions ``q`` [rad] and velocities ``qd`` [rad/s], (n,)."""
        if self.q_target is None:
            raise ParameterError("no target set: call set_target first")
        return pd_torque(
            q, qd, self.q_target, self.qd_target, self.kp, self.kd, self.eta, self.effort_limit
        )
