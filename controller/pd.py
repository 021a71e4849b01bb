"""Joint PD law with velocity feedforward (paper Sec. III-B).

``tau = clip(kp (q_t - q) - kd qd + eta kd qd_t, -limit, +limit)``. With ``eta = 0`` this is the
position-only PD of learning-based locomotion; ``eta = 1`` feeds the full target velocity through
the damping term, which removes the steady lag on constant-velocity targets. The target velocity
is the backward difference of consecutive targets (:func:`target_velocity`). Model-based torques
(gravity, inertial coupling) enter through :func:`pd_torque`'s ``bias`` and ``coupling`` before
the clip.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controller.errors import ParameterError

__all__ = ["INDIRECT_DRIVE_KEYS", "default_eta", "pd_torque", "target_velocity"]

#: Joint-name fragments of the linkage-driven joints, where the paper turns feedforward off.
INDIRECT_DRIVE_KEYS = ("ankle", "waist_roll", "waist_pitch")


def pd_torque(q, qd, q_target, qd_target, kp, kd, eta, effort_limit, *, bias=None,
              coupling=None) -> np.ndarray:
    """PD torque with velocity feedforward, plus optional model-based torques, clipped.

    ``tau = clip(pd + bias + coupling @ pd, -effort_limit, effort_limit)`` with the PD term
    ``pd = kp (q_target - q) - kd qd + eta kd qd_target``. This is the only implementation of
    the law: the server's loop calls it every physics step, the offline rollouts and experiments
    too. The clip comes last, so the effort limits bound the torque the motors are asked for,
    compensation included.

    All per-joint arguments broadcast; they have shape (n,) (or (..., n) for batches).

    Args:
        q: Joint positions [rad].
        qd: Joint velocities [rad/s].
        q_target: Target positions [rad].
        qd_target: Target velocities [rad/s] (see :func:`target_velocity`).
        kp: Stiffness [N m/rad].
        kd: Damping [N m s/rad].
        eta: Feedforward ratio in [0, 1]; 0 is position-only PD.
        effort_limit: Symmetric torque limits [N m] (np.inf for none).
        bias: Torque added to the PD term before clipping [N m], e.g. the model's gravity
            compensation; broadcasts like the others. None adds nothing.
        coupling: (n, n) dimensionless matrix applied to the unclipped PD term and added before
            clipping: with ``(M - diag M_eff) / M_eff`` (columns divided by the effective
            inertias) it adds the off-diagonal inertial torque of the accelerations ``pd / M_eff``
            the PD term commands. None adds nothing.

    Returns:
        Joint torques [N m], the broadcast shape of the arguments.
    """
    pd = kp * (np.asarray(q_target) - q) - kd * (np.asarray(qd) - eta * np.asarray(qd_target))
    tau = pd
    if bias is not None:
        tau = tau + bias
    if coupling is not None:
        # A matrix-vector product for one robot; batches of (..., n) as stacked column vectors.
        coupled = coupling @ pd if pd.ndim == 1 else (coupling @ pd[..., None])[..., 0]
        tau = tau + coupled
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
