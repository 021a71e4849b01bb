"""Rigid transforms (SE(3)) as position + unit quaternion, batched over leading dimensions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.errors import ShapeError
from controller.quaternion import (
    matrix_to_quat,
    quat_apply,
    quat_conjugate,
    quat_mul,
    quat_to_matrix,
)

__all__ = ["Pose"]


@dataclass(frozen=True, eq=False)
class Pose:
    """A batch of rigid transforms from a child frame to a parent frame.

    Parameter order (x, y, z) and (qw, qx, qy, qz): ``position`` is the child origin in the
    parent frame [m], ``quat`` the child's orientation. A point ``p`` in the child frame is
    ``R(quat) @ p + position`` in the parent frame.

    Attributes:
        position: Translations, shape (..., 3), in [m].
        quat: Unit quaternions (w, x, y, z), shape (..., 4). Not normalised here.
    """

    position: np.ndarray
    quat: np.ndarray

    def __post_init__(self) -> None:
        position = np.asarray(self.position, dtype=float)
        quat = np.asarray(self.quat, dtype=float)
        if position.shape[-1:] != (3,) or quat.shape[-1:] != (4,):
            raise ShapeError(
                f"Pose needs position (..., 3) and quat (..., 4), got {position.shape} and "
                f"{quat.shape}"
            )
        try:
            lead = np.broadcast_shapes(position.shape[:-1], quat.shape[:-1])
        except ValueError as exc:
            raise ShapeError(
                f"position {position.shape} and quat {quat.shape} have incompatible batch shapes"
            ) from exc
        # Copies, made read-only, so a Pose is a value that no caller can mutate behind our back.
        position = np.array(np.broadcast_to(position, lead + (3,)))
        quat = np.array(np.broadcast_to(quat, lead + (4,)))
        position.flags.writeable = False
        quat.flags.writeable = False
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "quat", quat)

    @classmethod
    def identity(cls, shape: tuple[int, ...] | int = ()) -> Pose:
        """Identity transforms with batch shape ``shape``."""
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        quat = np.zeros(shape + (4,))
        quat[..., 0] = 1.0
        return cls(np.zeros(shape + (3,)), quat)

    @classmethod
    def from_matrix(cls, matrix) -> Pose:
        """Transforms from homogeneous matrices, shape (..., 4, 4)."""
        matrix = np.asarray(matrix, dtype=float)
        if matrix.shape[-2:] != (4, 4):
            raise ShapeError(f"expected matrices of shape (..., 4, 4), got {matrix.shape}")
        return cls(matrix[..., :3, 3], matrix_to_quat(matrix[..., :3, :3]))

    @property
    def shape(self) -> tuple[int, ...]:
        """Batch shape (the leading dimensions)."""
        return self.position.shape[:-1]

    def __len__(self) -> int:
        if not self.shape:
            raise TypeError("a single Pose has no length")
        return self.shape[0]

    def __getitem__(self, index) -> Pose:
        """Index the batch dimensions only; the component axes are kept whole."""
        key = index if isinstance(index, tuple) else (index,)
        key = key + (slice(None),)
        return Pose(self.position[key], self.quat[key])

    def compose(self, other: Pose) -> Pose:
        """``self * other``: apply ``other`` first, then ``self``; batches broadcast."""
        return Pose(
            quat_apply(self.quat, other.position) + self.position,
            quat_mul(self.quat, other.quat),
        )

    def __matmul__(self, other: Pose) -> Pose:
        return self.compose(other)

    def inverse(self) -> Pose:
        """The inverse transforms (parent to child)."""
        conj = quat_conjugate(self.quat)
        return Pose(-quat_apply(conj, self.position), conj)

    def relative_to(self, frame: Pose) -> Pose:
        """``frame^-1 * self``: these poses expressed in ``frame``."""
        conj = quat_conjugate(frame.quat)
        return Pose(quat_apply(conj, self.position - frame.position), quat_mul(conj, self.quat))

    def apply(self, points) -> np.ndarray:
        """Map points from the child frame to the parent frame, shape (..., 3) -> (..., 3)."""
        return quat_apply(self.quat, np.asarray(points, dtype=float)) + self.position

    def as_matrix(self) -> np.ndarray:
        """Homogeneous matrices, shape (..., 4, 4)."""
        out = np.zeros(self.shape + (4, 4))
        out[..., :3, :3] = quat_to_matrix(self.quat)
        out[..., :3, 3] = self.position
        out[..., 3, 3] = 1.0
        return out
