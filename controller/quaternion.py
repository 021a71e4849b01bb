"""Unit quaternions in (w, x, y, z) order, batched over leading dimensions.

A quaternion ``q`` represents the rotation ``R(q)``; ``quat_mul(a, b)`` is the rotation ``a`` after
``b`` (``R(a) @ R(b)``), and ``quat_apply(q, v) == R(q) @ v``. Functions that take rotations assume
unit quaternions unless they say otherwise; they broadcast over leading dimensions like numpy.
"""

from __future__ import annotations

import numpy as np

from controller.errors import ParameterError

__all__ = [
    "quat_align_vectors",
    "quat_angle_between",
    "quat_apply",
    "quat_conjugate",
    "quat_from_axis_angle",
    "quat_from_rotvec",
    "quat_from_xyzw",
    "quat_from_yaw",
    "quat_inverse",
    "quat_left_matrix",
    "quat_mul",
    "quat_normalize",
    "quat_right_matrix",
    "quat_to_axis_angle",
    "quat_to_matrix",
    "quat_to_rot6d",
    "quat_to_rotvec",
    "quat_to_xyzw",
    "matrix_to_quat",
    "yaw_of",
]

_EPS = 1e-12


def _as_quat(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ParameterError(f"expected quaternions of shape (..., 4), got {q.shape}")
    return q


def _as_vec(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape[-1:] != (3,):
        raise ParameterError(f"expected vectors of shape (..., 3), got {v.shape}")
    return v


def _hamilton(a, b) -> list:
    """The Hamilton product written out once; every tensor below is derived from it."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]


_BASIS = np.eye(4)
# _MUL[i, j] = e_i * e_j, so a * b = sum_ij a_i b_j _MUL[i, j]: one einsum instead of a dozen
# small array operations (which dominate the cost for the few quaternions of one frame).
_MUL = np.array([[_hamilton(_BASIS[i], _BASIS[j]) for j in range(4)] for i in range(4)])
_LEFT = np.einsum("ijk->ikj", _MUL)   # L(q)[k, j] = sum_i q_i _MUL[i, j, k]
_RIGHT = np.einsum("ijk->jki", _MUL)  # R(q)[k, i] = sum_j q_j _MUL[i, j, k]


def quat_mul(a, b) -> np.ndarray:
    """Hamilton product ``a * b``.

    Args:
        a: Quaternions, shape (..., 4).
        b: Quaternions, shape (..., 4), broadcastable against ``a``.

    Returns:
        The products, shape (..., 4).
    """
    return np.einsum("...i,...j,ijk->...k", _as_quat(a), _as_quat(b), _MUL)


def quat_left_matrix(q) -> np.ndarray:
    """Matrix ``L(q)`` with ``quat_mul(q, p) == L(q) @ p``, shape (..., 4, 4)."""
    return np.einsum("...i,ikj->...kj", _as_quat(q), _LEFT)


def quat_right_matrix(q) -> np.ndarray:
    """Matrix ``R(q)`` with ``quat_mul(p, q) == R(q) @ p``, shape (..., 4, 4)."""
    return np.einsum("...j,jki->...ki", _as_quat(q), _RIGHT)


def quat_conjugate(q) -> np.ndarray:
    """Conjugate (w, -x, -y, -z), shape (..., 4); the inverse of a unit quaternion."""
    q = _as_quat(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_inverse(q) -> np.ndarray:
    """Multiplicative inverse ``conj(q) / |q|^2``, valid for any non-zero quaternion, (..., 4)."""
    q = _as_quat(q)
    return quat_conjugate(q) / np.sum(q * q, axis=-1, keepdims=True)


def quat_normalize(q) -> np.ndarray:
    """Scale quaternions to unit norm, shape (..., 4).

    Raises:
        ParameterError: If a quaternion has (near) zero norm and so names no rotation.
    """
    q = _as_quat(q)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(~(norm > _EPS)):
        raise ParameterError("cannot normalise a zero (or non-finite) quaternion")
    return q / norm


def quat_apply(q, v) -> np.ndarray:
    """Rotate vectors: ``R(q) @ v``.

    Args:
        q: Unit quaternions, shape (..., 4).
        v: Vectors, shape (..., 3), broadcastable against ``q``'s leading dims.

    Returns:
        Rotated vectors, shape (..., 3).
    """
    q = _as_quat(q)
    v = _as_vec(v)
    u = q[..., 1:]
    # v' = v + 2w (u x v) + 2 u x (u x v), two cross products instead of a 3x3 matrix.
    t = 2.0 * _cross(u, v)
    return v + q[..., :1] * t + _cross(u, t)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` over the last axis of (..., 3) arrays, written out: np.cross moves axes
    on every call, several times the cost of the arithmetic for the few vectors a tick
    rotates."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _unnormalised_matrix(w, x, y, z) -> np.ndarray:
    """|q|^2 R(q): the rotation matrix of q times its squared norm, a quadratic form in q."""
    return np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ])


# Polarisation of the quadratic form: |q|^2 R(q) = sum_ij q_i q_j _ROT[i, j].
_ROT = np.array([[(_unnormalised_matrix(*(_BASIS[i] + _BASIS[j]))
                   - _unnormalised_matrix(*_BASIS[i]) - _unnormalised_matrix(*_BASIS[j])) / 2
                  if i != j else _unnormalised_matrix(*_BASIS[i]) for j in range(4)]
                 for i in range(4)])


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrices of quaternions, shape (..., 3, 3).

    Dividing by ``|q|^2`` makes the result a proper rotation for any non-zero quaternion, so a
    slightly denormalised input does not shear vectors.
    """
    q = _as_quat(q)
    return (np.einsum("...i,...j,ijkl->...kl", q, q, _ROT)
            / np.einsum("...i,...i->...", q, q)[..., None, None])


def matrix_to_quat(m) -> np.ndarray:
    """Quaternions of rotation matrices (Shepperd's method), canonicalised to ``w >= 0``.

    All four candidate formulas are evaluated and, per matrix, the one whose divisor
    (4w^2, 4x^2, 4y^2 or 4z^2) is largest is kept, so the result stays accurate near 180 degrees
    where the trace-based formula loses every digit.

    Args:
        m: Rotation matrices, shape (..., 3, 3).

    Returns:
        Unit quaternions, shape (..., 4), with ``w >= 0``.
    """
    m = np.asarray(m, dtype=float)
    if m.shape[-2:] != (3, 3):
        raise ParameterError(f"expected matrices of shape (..., 3, 3), got {m.shape}")
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    # Each row is 4*q_k*q for k = w, x, y, z; its k-th entry is 4*q_k^2.
    candidates = np.stack(
        [
            np.stack([1.0 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], axis=-1),
            np.stack([m21 - m12, 1.0 + m00 - m11 - m22, m10 + m01, m02 + m20], axis=-1),
            np.stack([m02 - m20, m10 + m01, 1.0 - m00 + m11 - m22, m21 + m12], axis=-1),
            np.stack([m10 - m01, m02 + m20, m21 + m12, 1.0 - m00 - m11 + m22], axis=-1),
        ],
        axis=-2,
    )
    diagonal = np.diagonal(candidates, axis1=-2, axis2=-1)
    best = np.argmax(diagonal, axis=-1)[..., None, None]
    q = np.take_along_axis(candidates, best, axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_from_axis_angle(axis, angle) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` (rad) about ``axis`` (normalised here).

    Args:
        axis: Rotation axes, shape (..., 3), non-zero.
        angle: Angles in [rad], shape (...), broadcastable.

    Returns:
        Unit quaternions, shape (..., 4).
    """
    axis = _as_vec(axis)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(~(norm > _EPS)):
        raise ParameterError("rotation axis must be a non-zero vector")
    half = 0.5 * np.asarray(angle, dtype=float)[..., None]
    vec = np.sin(half) * (axis / norm)
    return np.concatenate([np.broadcast_to(np.cos(half), vec.shape[:-1] + (1,)), vec], axis=-1)


def quat_to_axis_angle(q) -> tuple[np.ndarray, np.ndarray]:
    """Log map as (axis, angle): ``q == quat_from_axis_angle(axis, angle)`` up to sign.

    The sign of ``q`` is chosen with ``w >= 0`` so that the angle lies in [0, pi]. For the
    identity the axis is undefined and (1, 0, 0) is returned.

    Args:
        q: Unit quaternions, shape (..., 4).

    Returns:
        Unit axes, shape (..., 3), and angles in [rad], shape (...).
    """
    q = _as_quat(q)
    q = np.where(q[..., :1] < 0.0, -q, q)
    v = q[..., 1:]
    sin_half = np.linalg.norm(v, axis=-1)
    # atan2 keeps full precision for both tiny and near-pi angles, unlike arccos(w).
    angle = 2.0 * np.arctan2(sin_half, q[..., 0])
    safe = sin_half > _EPS
    axis = np.where(safe[..., None], v / np.where(safe, sin_half, 1.0)[..., None], [1.0, 0, 0])
    return axis, angle


def quat_from_rotvec(rotvec) -> np.ndarray:
    """Quaternion of a rotation vector (axis times angle in rad), shape (..., 3) -> (..., 4)."""
    rotvec = _as_vec(rotvec)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a/2)/a tends to 1/2 - a^2/48; the series avoids 0/0 at the identity.
    small = angle < 1e-6
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([np.cos(half), k * rotvec], axis=-1)


def quat_to_rotvec(q) -> np.ndarray:
    """Rotation vector (axis times angle in [0, pi], rad) of unit quaternions, (..., 3)."""
    axis, angle = quat_to_axis_angle(q)
    return axis * angle[..., None]


def quat_from_yaw(yaw) -> np.ndarray:
    """Quaternion of a rotation by ``yaw`` (rad) about +z, shape (...) -> (..., 4)."""
    half = 0.5 * np.asarray(yaw, dtype=float)
    zero = np.zeros_like(half)
    return np.stack([np.cos(half), zero, zero, np.sin(half)], axis=-1)


def yaw_of(q) -> np.ndarray:
    """Heading (rad, in (-pi, pi]) of the rotated x axis projected on the horizontal plane.

    Undefined when the rotated x axis is vertical; 0 is returned then.

    Args:
        q: Unit quaternions, shape (..., 4).

    Returns:
        Yaw angles, shape (...).
    """
    w, x, y, z = np.moveaxis(_as_quat(q), -1, 0)
    # atan2(R[1, 0], R[0, 0]): the x axis's horizontal components.
    return np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def quat_angle_between(a, b) -> np.ndarray:
    """Geodesic angle (rad, in [0, pi]) between rotations; ``q`` and ``-q`` count as equal.

    Args:
        a: Unit quaternions, shape (..., 4).
        b: Unit quaternions, shape (..., 4), broadcastable.

    Returns:
        Angles, shape (...).
    """
    d = quat_mul(quat_conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))


def quat_align_vectors(a, b) -> np.ndarray:
    """Minimal rotation taking direction ``a`` to direction ``b``.

    The rotation turns about ``a x b``; for antiparallel inputs, where that axis vanishes, it
    turns by pi about an axis orthogonal to ``a`` (any is minimal; a fixed choice is made).

    Args:
        a: Source directions, shape (..., 3), non-zero (normalised here).
        b: Target directions, shape (..., 3), non-zero, broadcastable.

    Returns:
        Unit quaternions, shape (..., 4), with ``quat_apply(q, a) ∥ b``.
    """
    a, b = np.broadcast_arrays(_as_vec(a), _as_vec(b))
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    if np.any(~(na > _EPS)) or np.any(~(nb > _EPS)):
        raise ParameterError("cannot align zero (or non-finite) vectors")
    a = a / na
    b = b / nb
    cos = np.sum(a * b, axis=-1, keepdims=True)
    # (1 + a.b, a x b) is twice cos(t/2) times the half-angle quaternion.
    q = np.concatenate([1.0 + cos, np.cross(a, b)], axis=-1)
    antiparallel = (1.0 + cos[..., 0]) < 1e-12
    if np.any(antiparallel):
        # Cross a with the basis axis it is least aligned with to get a stable orthogonal axis.
        basis = np.eye(3)[np.argmin(np.abs(a), axis=-1)]
        ortho = np.cross(a, basis)
        ortho = ortho / np.linalg.norm(ortho, axis=-1, keepdims=True)
        flip = np.concatenate([np.zeros_like(cos), ortho], axis=-1)
        q = np.where(antiparallel[..., None], flip, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_rot6d(q) -> np.ndarray:
    """First two columns of ``R(q)``, column-major: (R00, R10, R20, R01, R11, R21), (..., 6)."""
    m = quat_to_matrix(q)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def quat_from_xyzw(q) -> np.ndarray:
    """Reorder (x, y, z, w) quaternions (OptiTrack's and most VR SDKs' order) to (w, x, y, z)."""
    return np.roll(_as_quat(q), 1, axis=-1)


def quat_to_xyzw(q) -> np.ndarray:
    """Reorder (w, x, y, z) quaternions to (x, y, z, w)."""
    return np.roll(_as_quat(q), -1, axis=-1)
