"""Tracking errors of robot link poses against their targets, as the paper's tables define them.

* ``E_pos``: mean global link position error [m];
* ``E_l_pos``: mean link position error in the pelvis frame [m], each pose set expressed in its
  own pelvis (robot links in the robot pelvis, targets in the target pelvis);
* ``E_l_rot``: mean geodesic link rotation error in the pelvis frame [rad].

The pelvis is in the global mean but not in the local ones: in its own frame it is the identity
for robot and target alike, so it would only dilute them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from controller.errors import ParameterError, ShapeError
from controller.links import LINK_NAMES, NUM_LINKS, PELVIS
from controller.quaternion import (
    quat_angle_between,
    quat_conjugate,
    quat_left_matrix,
    quat_to_matrix,
)

__all__ = ["TrackingErrors", "link_errors", "tracking_errors"]


@dataclass(frozen=True)
class TrackingErrors:
    """Mean tracking errors over frames and the selected links.

    Attributes:
        E_pos: Global link position error [m].
        E_l_pos: Link position error in the pelvis frame [m] (pelvis excluded).
        E_l_rot: Link rotation error in the pelvis frame [rad] (pelvis excluded).
    """

    E_pos: float
    E_l_pos: float
    E_l_rot: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _local(positions: np.ndarray, quats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Links in their own pelvis frame: R^T (p - p_pelvis) and q_pelvis^-1 * q.

    One rotation matrix and one left-multiplication matrix per frame, so a single frame (the
    loop computes this every tick) costs a few array operations instead of a dozen.
    """
    pelvis = quats[..., PELVIS, :]
    rel = positions - positions[..., PELVIS : PELVIS + 1, :]
    local_p = rel @ quat_to_matrix(pelvis)
    local_q = quats @ np.swapaxes(quat_left_matrix(quat_conjugate(pelvis)), -1, -2)
    return local_p, local_q


def link_errors(robot_positions, robot_quats, target_positions, target_quats):
    """Per-frame, per-link errors.

    Args:
        robot_positions: Robot link positions, shape (..., 6, 3), in [m].
        robot_quats: Robot link orientations (w, x, y, z), shape (..., 6, 4).
        target_positions: Target link positions, same shape as ``robot_positions``.
        target_quats: Target link orientations, same shape as ``robot_quats``.

    Returns:
        ``(pos, local_pos, local_rot)``, each of shape (..., 6): global position error [m],
        position error in the pelvis frame [m], rotation error in the pelvis frame [rad].
    """
    arrays = [
        np.asarray(a, dtype=float)
        for a in (robot_positions, robot_quats, target_positions, target_quats)
    ]
    rp, rq, tp, tq = arrays
    if (
        rp.shape[-2:] != (NUM_LINKS, 3)
        or rq.shape[-2:] != (NUM_LINKS, 4)
        or rp.shape != tp.shape
        or rq.shape != tq.shape
        or rp.shape[:-1] != rq.shape[:-1]
    ):
        raise ShapeError(
            "expected positions (..., 6, 3) and quats (..., 6, 4), equal for robot and target; "
            f"got {rp.shape}, {rq.shape}, {tp.shape}, {tq.shape}"
        )
    pos = np.linalg.norm(rp - tp, axis=-1)
    rp_l, rq_l = _local(rp, rq)
    tp_l, tq_l = _local(tp, tq)
    return pos, np.linalg.norm(rp_l - tp_l, axis=-1), quat_angle_between(rq_l, tq_l)


def tracking_errors(
    robot_positions,
    robot_quats,
    target_positions,
    target_quats,
    links: Sequence[int | str] | None = None,
) -> TrackingErrors:
    """Mean tracking errors over all frames and the selected links.

    Args:
        robot_positions: Robot link positions, shape (..., 6, 3), in [m].
        robot_quats: Robot link orientations (w, x, y, z), shape (..., 6, 4).
        target_positions: Target link positions, same shape.
        target_quats: Target link orientations, same shape.
        links: Links to include, as indices or names of ``LINK_NAMES``; default all six. The
            pelvis never enters the local means; if it is the only link, they are 0.

    Returns:
        The three mean errors.
    """
    if links is None:
        selected = list(range(NUM_LINKS))
    else:
        try:
            selected = sorted(
                {LINK_NAMES.index(k) if isinstance(k, str) else int(k) for k in links}
            )
        except ValueError as exc:
            raise ParameterError(f"unknown link in {links}; choose from {LINK_NAMES}") from exc
        if not selected or not all(0 <= i < NUM_LINKS for i in selected):
            raise ParameterError(f"links must name some of {LINK_NAMES}, got {links}")
    pos, local_pos, local_rot = link_errors(
        robot_positions, robot_quats, target_positions, target_quats
    )
    local = [i for i in selected if i != PELVIS]
    return TrackingErrors(
        E_pos=float(np.mean(pos[..., selected])),
        E_l_pos=float(np.mean(local_pos[..., local])) if local else 0.0,
        E_l_rot=float(np.mean(local_rot[..., local])) if local else 0.0,
    )
