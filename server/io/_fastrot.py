"""Scalar rotation helpers for the ingest path, where frames carry six bodies.

numpy's per-call overhead dominates at that size (controller.matrix_to_quat takes ~60 us for six
matrices, torso_quat_from_headset ~100 us); these give the same results in plain Python floats
in a few microseconds. tests/server/test_server_wire.py checks them against the controller's
functions, which stay the reference.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["matrices_to_quats", "torso_from_headset"]


def _matrix_to_quat(m) -> tuple[float, float, float, float]:
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    # Shepperd: use the largest of 4w^2, 4x^2, 4y^2, 4z^2 as divisor (controller.matrix_to_quat).
    dw, dx = 1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22
    dy, dz = 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22
    if dw >= dx and dw >= dy and dw >= dz:  # ties go to the first, as numpy's argmax does
        q = (dw, m21 - m12, m02 - m20, m10 - m01)
    elif dx >= dy and dx >= dz:
        q = (m21 - m12, dx, m10 + m01, m02 + m20)
    elif dy >= dz:
        q = (m02 - m20, m10 + m01, dy, m21 + m12)
    else:
        q = (m10 - m01, m02 + m20, m21 + m12, dz)
    s = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        s = -s
    return q[0] * s, q[1] * s, q[2] * s, q[3] * s


def matrices_to_quats(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), w >= 0, of rotation matrices (n, 3, 3); shape (n, 4)."""
    return np.array([_matrix_to_quat(m) for m in rotations.tolist()], dtype=float).reshape(-1, 4)


def torso_from_headset(pelvis_pos, pelvis_quat, headset_pos) -> tuple[float, float, float, float]:
    """controller.mapping.torso_quat_from_headset for one pose, in plain floats.

    The pelvis turned by the minimal rotation taking its z axis onto the pelvis-to-headset
    direction (expressed in the pelvis frame). Returns (w, x, y, z).

    Raises:
        ValueError: the headset coincides with the pelvis.
    """
    w, x, y, z = np.asarray(pelvis_quat, dtype=float).tolist()
    (hx, hy, hz), (px, py, pz) = (np.asarray(v, dtype=float).tolist()
                                  for v in (headset_pos, pelvis_pos))
    rx, ry, rz = hx - px, hy - py, hz - pz
    # v = R(q)^T r, with R^T's rows written out.
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    vx = (1 - 2 * (yy + zz)) * rx + 2 * (xy + wz) * ry + 2 * (xz - wy) * rz
    vy = 2 * (xy - wz) * rx + (1 - 2 * (xx + zz)) * ry + 2 * (yz + wx) * rz
    vz = 2 * (xz + wy) * rx + 2 * (yz - wx) * ry + (1 - 2 * (xx + yy)) * rz
    n = math.sqrt(vx * vx + vy * vy + vz * vz)
    if not n > 1e-12:
        raise ValueError("the headset coincides with the pelvis")
    vx, vy, vz = vx / n, vy / n, vz / n
    # Align z = (0, 0, 1) with v: (1 + z.v, z x v) normalised; antiparallel turns by pi about
    # z x e_x = (0, 1, 0), the fixed choice of controller.quat_align_vectors.
    if 1.0 + vz < 1e-12:
        aw, ax, ay, az = 0.0, 0.0, 1.0, 0.0
    else:
        aw, ax, ay, az = 1.0 + vz, -vy, vx, 0.0
        s = 1.0 / math.sqrt(aw * aw + ax * ax + ay * ay)
        aw, ax, ay = aw * s, ax * s, ay * s
    return (w * aw - x * ax - y * ay - z * az,
            w * ax + x * aw + y * az - z * ay,
            w * ay - x * az + y * aw + z * ax,
            w * az + x * ay - y * ax + z * aw)
