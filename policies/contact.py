"""Foot-contact terms of the paper's appendix ("Policy Learning Details").

* contact probability from a foot's height and planar speed,
  ``P = 1 - min(1, (z - 0.2) / 0.2 + (|v_xy| - 0.2) / 0.2)``, clamped to [0, 1] here: as
  printed it exceeds 1 for a grounded, still foot (z = 0.05 m, v = 0 gives 2.75);
* contact-force share ``F_k^t = P_k^t / E[P_left^{t-15:t+15} + P_right^{t-15:t+15}]`` with E a
  weighted mean under a quadratic window that vanishes at both ends. It looks 15 frames ahead,
  so it exists only for offline (recorded or generated) sequences: a training-only term.
"""

from __future__ import annotations

import numpy as np

from policies.errors import ObservationError

__all__ = ["CONTACT_WINDOW", "contact_force_share", "contact_probability", "measured_force_share"]

#: Half-width of the force-share window, in frames.
CONTACT_WINDOW = 15
_HEIGHT_M = 0.2
_SPEED_MPS = 0.2
_GRAVITY = 9.81


def contact_probability(foot_height_m, foot_speed_xy_mps) -> np.ndarray:
    """Contact probability of feet, the appendix's formula clamped to [0, 1].

    Args:
        foot_height_m: Foot link heights above the floor, shape (...), [m].
        foot_speed_xy_mps: Their planar speeds, same shape, [m/s].
    """
    z = np.asarray(foot_height_m, dtype=float)
    v = np.asarray(foot_speed_xy_mps, dtype=float)
    raw = 1.0 - np.minimum(1.0, (z - _HEIGHT_M) / _HEIGHT_M + (v - _SPEED_MPS) / _SPEED_MPS)
    return np.clip(raw, 0.0, 1.0)


def _window(half_width: int) -> np.ndarray:
    offsets = np.arange(-half_width, half_width + 1)
    weights = 1.0 - (offsets / half_width) ** 2  # zero at both ends
    return weights / weights.sum()


def contact_force_share(probability, half_width: int = CONTACT_WINDOW) -> np.ndarray:
    """Share of the body weight on each foot over an offline sequence.

    Frames beyond the sequence repeat its first or last frame. Where neither foot has any
    contact probability in the whole window, the share is 0.

    Args:
        probability: (T, 2) contact probabilities of the left and right foot per frame.
        half_width: Window half-width in frames (the paper: 15).

    Returns:
        (T, 2) force shares.
    """
    p = np.asarray(probability, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ObservationError(f"contact probabilities must have shape (T, 2), got {p.shape}")
    total = np.pad(p.sum(axis=1), half_width, mode="edge")
    expected = np.convolve(total, _window(half_width), mode="valid")
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(expected[:, None] > 1e-9, p / expected[:, None], 0.0)
    return share


def measured_force_share(foot_forces_n, mass_kg: float) -> np.ndarray:
    """Measured share of the body weight on each foot: normal force / (m g), shape (..., 2)."""
    if not mass_kg > 0:
        raise ObservationError(f"mass_kg must be positive, got {mass_kg}")
    return np.asarray(foot_forces_n, dtype=float) / (mass_kg * _GRAVITY)
