"""Axis conventions of pose streams: a basis is the rotation from a stream's frame to ours.

Our world frame is Z up, X forward, right-handed (MuJoCo's). A stream declares its axes as a 3x3
rotation ``B`` with ``p_ours = B p_stream`` and ``R_ours = B R_stream B^T``: the tracked bodies'
local axes are re-expressed in our convention too, so a body at identity orientation in the stream
is at identity orientation here. ``B`` must be a proper rotation: a left-handed stream (Unity) has
to mirror itself into a right-handed frame before sending (docs/wire-format.md says how).
"""

from __future__ import annotations

import numpy as np

__all__ = ["BASIS_PRESETS", "BASIS_TOLERANCE", "BasisError", "basis_matrix"]

#: Named bases. Rows say which stream axis each of our axes is: row i gives ours_i = B[i] . p.
BASIS_PRESETS: dict[str, np.ndarray] = {
    # Ours already: Z up, X forward, Y left.
    "zup": np.eye(3),
    # OptiTrack Motive: Y up, Z forward, X left. ours.x = z, ours.y = x, ours.z = y.
    "motive_yup": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    # SteamVR / OpenVR: Y up, -Z forward, X right. ours.x = -z, ours.y = -x, ours.z = y.
    "steamvr": np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
}
for _b in BASIS_PRESETS.values():
    _b.setflags(write=False)

#: Largest entry of |B^T B - I| accepted for a declared matrix, and |det B - 1|.
BASIS_TOLERANCE = 1e-3

_CACHE: dict[tuple[float, ...], np.ndarray] = {}
_CACHE_LIMIT = 64


class BasisError(ValueError):
    """A basis is neither a known preset name nor a proper 3x3 rotation."""


def basis_matrix(basis) -> np.ndarray:
    """The rotation (3, 3) of a basis given by preset name or as nested rows.

    A declared matrix within BASIS_TOLERANCE of a rotation is projected onto the nearest one (SVD),
    so rounding in a streamer's source code does not shear poses.

    Args:
        basis: A name in BASIS_PRESETS, or a 3x3 array-like of rows.

    Returns:
        A read-only (3, 3) rotation matrix.

    Raises:
        BasisError: an unknown name, a wrong shape, non-finite entries or not a rotation.
    """
    if isinstance(basis, str):
        try:
            return BASIS_PRESETS[basis]
        except KeyError:
            raise BasisError(f"unknown basis {basis!r}; presets are "
                             f"{', '.join(BASIS_PRESETS)}, or give a 3x3 rotation") from None
    try:
        m = np.asarray(basis, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise BasisError("a basis matrix must be 3 rows of 3 numbers") from None
    if m.shape != (3, 3):
        raise BasisError(f"a basis matrix must be 3 rows of 3 numbers, got shape {m.shape}")
    key = tuple(m.ravel().tolist())
    cached = _CACHE.get(key)
    if cached is not None:
        return cached
    if not np.all(np.isfinite(m)):
        raise BasisError("a basis matrix must be finite")
    if np.abs(m.T @ m - np.eye(3)).max() > BASIS_TOLERANCE:
        raise BasisError("a basis matrix must be orthonormal (B^T B = I)")
    if abs(np.linalg.det(m) - 1.0) > BASIS_TOLERANCE:
        raise BasisError("a basis matrix must be a proper rotation (det +1); mirror a "
                         "left-handed frame before sending")
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    r.setflags(write=False)
    if len(_CACHE) < _CACHE_LIMIT:
        _CACHE[key] = r
    return r

