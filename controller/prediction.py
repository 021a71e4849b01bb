"""A constant-velocity predictor of the mapped link targets (an option, off by default).

Every causal stage of the stack delays the robot behind the operator: the closed loop H(s), the
hold at the policy rate, the newest sample's age. A prediction horizon h hands the policy the
targets extrapolated h ahead at the stream's own velocity (`controller.target_rate.link_rates`),
which cancels up to h of that delay on smooth motion and costs tracking accuracy where the
motion changes faster than the horizon (a reach that stops is overshot by about v·h).

For a sine ``A sin(ω t)`` the extrapolation ``x + h ẋ`` is ``A √(1 + (ω h)²) sin(ω t + φ)``
with ``φ = atan(ω h)``: a lead of ``atan(ω h) / ω`` (≈ h for ω h ≪ 1) and a gain above one
(:func:`prediction_lead`).
"""

from __future__ import annotations

import numpy as np

from controller.errors import ParameterError
from controller.quaternion import quat_from_rotvec, quat_mul, quat_normalize

__all__ = ["predict_links", "prediction_lead"]


def predict_links(positions, quats, linear, angular, horizon_s: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Link poses extrapolated ``horizon_s`` ahead at constant linear and angular velocity.

    ``p + v h`` and ``exp(ω h) q``: exact for a link moving at constant velocity.

    Args:
        positions: (k, 3) positions [m].
        quats: (k, 4) orientations (w, x, y, z).
        linear: (k, 3) linear velocities [m/s].
        angular: (k, 3) world-frame angular velocities [rad/s].
        horizon_s: How far ahead [s], >= 0 (0 returns copies of the poses).

    Returns:
        (k, 3) positions and (k, 4) unit quaternions.
    """
    if not horizon_s >= 0.0:
        raise ParameterError(f"horizon_s must be non-negative, got {horizon_s}")
    positions = np.asarray(positions, dtype=float)
    quats = np.asarray(quats, dtype=float)
    if horizon_s == 0.0:
        return positions.copy(), quats.copy()
    turn = quat_from_rotvec(np.asarray(angular, dtype=float) * horizon_s)
    return (positions + np.asarray(linear, dtype=float) * horizon_s,
            quat_normalize(quat_mul(turn, quats)))


def prediction_lead(omega, horizon_s) -> np.ndarray:
    """Phase lead [s] of the constant-velocity extrapolation of a sine at ``omega`` [rad/s]:
    ``atan(omega h) / omega`` (h at omega → 0)."""
    omega = np.asarray(omega, dtype=float)
    h = np.asarray(horizon_s, dtype=float)
    return np.where(omega > 0.0, np.arctan(omega * h) / np.where(omega > 0.0, omega, 1.0), h)
