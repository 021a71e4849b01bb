"""The Cartesian-space mapping operator M of paper Sec. II-B ("Per-frame Mapping").

Given a calibration (:mod:`controller.calibration`), a human frame of six link poses in the world
frame maps to six robot link targets:

* every pose is first expressed in the calibration frame C: ``p' = R_C^T (p - o_C)``,
  ``q' = q_C^-1 * q``;
* orientations, all links: ``q^r_i = q'_i * off_i``;
* pelvis ``p^r = s p'``; feet ``p^r = s p' + delta``;
* torso ``p^r_torso = p^r_pelvis + R^r_pelvis p_diff`` (the captured torso position is unused);
* hands, in the frame F at the pelvis with the mapped torso rotation ``R^r_torso``:
  ``h = R^r_torso^T (p'_hand - p'_pelvis)`` and
  ``p^r_hand = p^r_pelvis + R^r_torso (sh_r + (l_r / l_h) (h - sh_h))``.

:func:`map_reference` evaluates these equations literally. :class:`CartesianMapping` computes the
same thing with everything constant folded into a few matrices (see its docstring).
"""

from __future__ import annotations

import numpy as np

from controller.calibration import MappingCalibration
from controller.errors import ShapeError
from controller.links import LEFT_FOOT, LEFT_HAND, NUM_LINKS, PELVIS, RIGHT_FOOT, RIGHT_HAND, TORSO
from controller.quaternion import (
    quat_align_vectors,
    quat_apply,
    quat_conjugate,
    quat_left_matrix,
    quat_mul,
    quat_right_matrix,
    quat_to_matrix,
)
from controller.se3 import Pose

__all__ = ["CartesianMapping", "map_reference", "torso_quat_from_headset"]

_HANDS = (LEFT_HAND, RIGHT_HAND)
_FEET = (LEFT_FOOT, RIGHT_FOOT)


def _check_frame(positions: np.ndarray, quats: np.ndarray) -> None:
    if positions.shape[-2:] != (NUM_LINKS, 3) or quats.shape[-2:] != (NUM_LINKS, 4):
        raise ShapeError(
            f"expected positions (..., 6, 3) and quats (..., 6, 4), got {positions.shape} and "
            f"{quats.shape}"
        )
    if positions.shape[:-2] != quats.shape[:-2]:
        raise ShapeError(
            f"positions {positions.shape} and quats {quats.shape} have different batch shapes"
        )


def map_reference(calibration: MappingCalibration, positions, quats):
    """Map human link poses by evaluating the paper's equations one by one.

    Slow but literal; :class:`CartesianMapping` must agree with it.

    Args:
        calibration: The mapping parameters.
        positions: Human link positions in the world frame, shape (..., 6, 3), in [m].
        quats: Human link orientations (w, x, y, z), unit, shape (..., 6, 4).

    Returns:
        Robot link target positions (..., 6, 3) [m] and orientations (..., 6, 4).
    """
    cal = calibration
    positions = np.asarray(positions, dtype=float)
    quats = np.asarray(quats, dtype=float)
    _check_frame(positions, quats)
    frame_inv = quat_conjugate(cal.frame_quat)
    local_p = quat_apply(frame_inv, positions - cal.origin)
    local_q = quat_mul(frame_inv, quats)

    out_q = quat_mul(local_q, cal.offsets)
    out_p = np.empty_like(local_p)
    out_p[..., PELVIS, :] = cal.scale * local_p[..., PELVIS, :]
    for k, foot in enumerate(_FEET):
        out_p[..., foot, :] = cal.scale * local_p[..., foot, :] + cal.foot_deltas[k]
    out_p[..., TORSO, :] = out_p[..., PELVIS, :] + quat_apply(
        out_q[..., PELVIS, :], cal.pelvis_to_torso
    )
    torso_q = out_q[..., TORSO, :]
    for k, hand in enumerate(_HANDS):
        h = quat_apply(quat_conjugate(torso_q), local_p[..., hand, :] - local_p[..., PELVIS, :])
        ratio = cal.robot_arm_lengths[k] / cal.human_arm_lengths[k]
        in_frame = cal.robot_shoulders[k] + ratio * (h - cal.human_shoulders[k])
        out_p[..., hand, :] = out_p[..., PELVIS, :] + quat_apply(torso_q, in_frame)
    return out_p, out_q


def _quadratic_rotation_form() -> np.ndarray:
    """K (4, 4, 3, 3) with ``R(q) = sum_ab q_a q_b K[a, b]`` for unit q.

    Uses the homogeneous form of R (every entry a quadratic in q) and polarisation, so the
    coefficients are exact small numbers.
    """

    def hom(q: np.ndarray) -> np.ndarray:
        w, x, y, z = q
        return np.array(
            [
                [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
            ]
        )

    e = np.eye(4)
    k = np.empty((4, 4, 3, 3))
    for a in range(4):
        for b in range(4):
            k[a, b] = 0.5 * (hom(e[a] + e[b]) - hom(e[a]) - hom(e[b])) if a != b else hom(e[a])
    return k


class CartesianMapping:
    """The mapping M with every constant folded in at construction.

    Per frame the work is three matrix products on flattened rows:

    * quaternions: ``q^r_i = q_C^-1 * q_i * off_i = L(q_C^-1) R(off_i) q_i`` is linear in the
      input, so all six are one (24, 24) block-diagonal product;
    * positions: with ``R^r_torso h = p'_hand - p'_pelvis`` the hand equation becomes
      ``p^r_hand = s p'_pelvis + k (p'_hand - p'_pelvis) + R^r_torso (sh_r - k sh_h)``,
      ``k = l_r / l_h``. So every output position is an affine function of the input positions
      (one (18, 18) product plus a constant) plus rotated constant vectors, ``R^r_pelvis p_diff``
      and ``R^r_torso (sh_r - k sh_h)``;
    * a rotated constant vector ``R(q) v`` is quadratic in q, so those terms are one (64, 18)
      product with the outer product of the mapped pelvis and torso quaternions.

    Inputs are assumed validated upstream (finite, unit quaternions), as the ingestion does;
    only the shapes are checked here.

    Args:
        calibration: The mapping parameters.
    """

    def __init__(self, calibration: MappingCalibration) -> None:
        self.calibration = cal = calibration
        frame_rot = quat_to_matrix(cal.frame_quat)
        frame_inv = quat_left_matrix(quat_conjugate(cal.frame_quat))

        quat_map = np.zeros((4 * NUM_LINKS, 4 * NUM_LINKS))
        for i in range(NUM_LINKS):
            block = frame_inv @ quat_right_matrix(cal.offsets[i])
            quat_map[4 * i : 4 * i + 4, 4 * i : 4 * i + 4] = block.T  # rows multiply on the left

        s = cal.scale
        ratios = cal.arm_scales
        mix = np.zeros((NUM_LINKS, NUM_LINKS))  # out_i = sum_j mix[i, j] p'_j
        mix[[PELVIS, TORSO, LEFT_FOOT, RIGHT_FOOT], [PELVIS, PELVIS, LEFT_FOOT, RIGHT_FOOT]] = s
        for k, hand in enumerate(_HANDS):
            mix[hand, PELVIS] = s - ratios[k]
            mix[hand, hand] = ratios[k]
        offset = np.zeros((NUM_LINKS, 3))
        offset[list(_FEET)] = cal.foot_deltas
        # p'_j = (p_j - o_C) @ R_C as rows, so sum_j mix_ij p'_j = p @ (mix^T kron R_C) - ...
        pos_map = np.kron(mix.T, frame_rot)
        pos_const = offset - mix.sum(axis=1, keepdims=True) * (cal.origin @ frame_rot)

        form = _quadratic_rotation_form()
        rot_map = np.zeros((8, 8, NUM_LINKS, 3))
        rot_map[:4, :4, TORSO] = form @ cal.pelvis_to_torso
        for k, hand in enumerate(_HANDS):
            anchor = cal.robot_shoulders[k] - ratios[k] * cal.human_shoulders[k]
            rot_map[4:, 4:, hand] = form @ anchor

        self._quat_map = quat_map
        self._pos_map = pos_map
        self._pos_const = pos_const.reshape(3 * NUM_LINKS)
        self._rot_map = rot_map.reshape(64, 3 * NUM_LINKS)
        for arr in (self._quat_map, self._pos_map, self._pos_const, self._rot_map):
            arr.flags.writeable = False

    def __call__(self, positions, quats) -> tuple[np.ndarray, np.ndarray]:
        """Map human link poses to robot link targets.

        Args:
            positions: Human link positions in the world frame, shape (..., 6, 3), in [m].
            quats: Human link orientations (w, x, y, z), unit, shape (..., 6, 4).

        Returns:
            Robot link target positions (..., 6, 3) [m] and orientations (..., 6, 4), new arrays.

        Raises:
            ShapeError: If the shapes do not match.
        """
        positions = np.asarray(positions, dtype=float)
        quats = np.asarray(quats, dtype=float)
        lead = positions.shape[:-2]
        if positions.shape[-2:] != (6, 3) or quats.shape != lead + (6, 4):
            _check_frame(positions, quats)
        out_q = quats.reshape(lead + (24,)) @ self._quat_map
        pt = out_q[..., :8]  # mapped pelvis and torso quaternions
        outer = (pt[..., :, None] * pt[..., None, :]).reshape(lead + (64,))
        out_p = positions.reshape(lead + (18,)) @ self._pos_map
        out_p += outer @ self._rot_map
        out_p += self._pos_const
        return out_p.reshape(lead + (6, 3)), out_q.reshape(lead + (6, 4))

    def map_pose(self, pose: Pose) -> Pose:
        """Map a :class:`Pose` of batch shape (..., 6) to the robot targets, same shape."""
        return Pose(*self(pose.position, pose.quat))


def torso_quat_from_headset(pelvis_pos, pelvis_quat, headset_pos) -> np.ndarray:
    """Torso orientation estimated from the headset position, for VR (paper Sec. V, VR System).

    The torso is the pelvis turned by the minimal rotation that aligns the pelvis z axis with
    the pelvis-to-headset direction ``v = R_pelvis^T (p_headset - p_pelvis)``, i.e. about the
    axis orthogonal to z and v. The headset's own orientation is deliberately ignored so the
    operator can look around freely. Substitute the result for the torso quaternion before
    calibrating and mapping.

    Args:
        pelvis_pos: Pelvis positions, shape (..., 3), in [m].
        pelvis_quat: Pelvis orientations (w, x, y, z), shape (..., 4).
        headset_pos: Headset positions, shape (..., 3), in [m].

    Returns:
        Torso orientations, shape (..., 4).
    """
    pelvis_quat = np.asarray(pelvis_quat, dtype=float)
    rel = np.asarray(headset_pos, dtype=float) - np.asarray(pelvis_pos, dtype=float)
    v = quat_apply(quat_conjugate(pelvis_quat), rel)
    return quat_mul(pelvis_quat, quat_align_vectors(np.array([0.0, 0.0, 1.0]), v))
