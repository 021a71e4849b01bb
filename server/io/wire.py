"""Wire format v1 of pose streams: one JSON message per capture frame (docs/wire-format.md).

`decode` parses and validates a message and converts every tracked body into our world frame
(Z up, X forward; quaternions (w, x, y, z)); `encode` is its inverse, used by the reference
publisher. Which body feeds which tracked link is the body map's job (server/io/body_map.py).

A message that fails a check raises `WireError` with one cause of `WIRE_CAUSES`; the checks run
in the order the docs list them, so each bad message gets exactly one cause.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import TypeGuard

import numpy as np

from controller.quaternion import quat_to_matrix
from server.io._fastrot import matrices_to_quats
from server.io.bases import BasisError, basis_matrix

__all__ = [
    "MAX_BODIES",
    "MAX_PAYLOAD_BYTES",
    "ROTATION_TOLERANCE",
    "SOURCE_PATTERN",
    "STEAMVR_ROLES",
    "STYLES",
    "WIRE_CAUSES",
    "WIRE_VERSION",
    "WireError",
    "WireFrame",
    "decode",
    "encode",
    "encode_message",
]

WIRE_VERSION = 1
STYLES: tuple[str, ...] = ("optitrack", "steamvr")
#: The device roles of the SteamVR style that the default body map knows.
STEAMVR_ROLES: tuple[str, ...] = ("hmd", "left_controller", "right_controller", "waist",
                                  "left_foot", "right_foot")
MAX_PAYLOAD_BYTES = 65536
MAX_BODIES = 64
#: Largest accepted | |q| - 1 |, and largest entry of |R^T R - I| or |det R - 1| of a 3x4 pose.
ROTATION_TOLERANCE = 1e-3
#: A source id is one zenoh key chunk: letters, digits, '_', '-', '.'; at most 64 characters.
SOURCE_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.\-]{0,63}")
#: Causes `decode` can give; the body map adds unknown_body, duplicate_body and missing_body.
WIRE_CAUSES: tuple[str, ...] = ("malformed", "unknown_version", "bad_basis", "non_finite",
                                "out_of_range", "non_unit_quaternion")
#: No tracked body is this far from the capture origin [m]; beyond it a number is garbage (and
#: would make the IK diverge), even though it is finite.
MAX_POSITION_M = 1000.0

_INT64 = 2**63
_EYE = np.eye(3)
_NAME_MAX = 128


class WireError(ValueError):
    """A message is rejected.

    Attributes:
        cause: The rejection cause (a name in server.io.ingest.REJECTION_CAUSES).
        detail: One sentence for a streamer's developer: what was wrong.
        source: The message's source id when it could be read, else None.
    """

    def __init__(self, cause: str, detail: str, source: str | None = None) -> None:
        super().__init__(f"{cause}: {detail}")
        self.cause, self.detail, self.source = cause, detail, source


@dataclass(frozen=True)
class WireFrame:
    """A decoded, validated message with its tracked bodies in our world frame.

    Untracked bodies (``"tracked": false``) are left out of every array.

    Attributes:
        source: Source id.
        seq: Sequence number.
        capture_ns: The source's capture timestamp in [ns] (its own clock).
        style: "optitrack" or "steamvr".
        basis: (3, 3) rotation from the stream's frame to ours.
        names: Per body: the rigid body's name or the device role; None for an id-only body.
        ids: Per body: the rigid body's integer id, or None.
        positions: (n, 3) in [m], our frame.
        quats: (n, 4) unit quaternions (w, x, y, z), our frame.
    """

    source: str
    seq: int
    capture_ns: int
    style: str
    basis: np.ndarray
    names: tuple[str | None, ...]
    ids: tuple[int | None, ...]
    positions: np.ndarray
    quats: np.ndarray


_NUMBER_TYPES = frozenset((int, float))  # bool is not a number on the wire


def _numbers(value: object, n: int) -> TypeGuard[list[float]]:
    return type(value) is list and len(value) == n and {*map(type, value)} <= _NUMBER_TYPES


def _nonneg_int(value: object) -> TypeGuard[int]:
    return type(value) is int and 0 <= value < _INT64


def _parse(payload) -> dict:
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise WireError("malformed", f"payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise WireError("malformed", f"payload of {len(payload)} bytes exceeds "
                                     f"{MAX_PAYLOAD_BYTES}")
    try:
        msg = json.loads(bytes(payload).decode("utf-8"))
    except UnicodeDecodeError:
        raise WireError("malformed", "payload is not UTF-8") from None
    except (ValueError, RecursionError):
        raise WireError("malformed", "payload is not JSON") from None
    if type(msg) is not dict:
        raise WireError("malformed", "a message must be a JSON object")
    return msg


def _header(msg: dict) -> tuple[str, int, int, str]:
    # The source first, so that every later refusal is counted under it when it is readable.
    source = msg.get("source")
    readable = source if type(source) is str and SOURCE_PATTERN.fullmatch(source) else None
    if "version" not in msg:
        raise WireError("malformed", "no 'version'", readable)
    version = msg["version"]
    if type(version) is not int:
        raise WireError("malformed", "'version' must be an integer", readable)
    if version != WIRE_VERSION:
        raise WireError("unknown_version",
                        f"version {version} is not known; this build reads {WIRE_VERSION}",
                        readable)
    if readable is None:
        raise WireError("malformed", "'source' must match [A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
    seq, capture_ns, style = msg.get("seq"), msg.get("capture_ns"), msg.get("style")
    if not _nonneg_int(seq):
        raise WireError("malformed", "'seq' must be an integer in [0, 2^63)", source)
    if not _nonneg_int(capture_ns):
        raise WireError("malformed", "'capture_ns' must be an integer in [0, 2^63)", source)
    if style not in STYLES:
        raise WireError("malformed", f"'style' must be one of {', '.join(STYLES)}", source)
    return readable, seq, capture_ns, style


def _basis(msg: dict, source: str) -> np.ndarray:
    if "basis" not in msg:
        raise WireError("malformed", "no 'basis'", source)
    basis = msg["basis"]
    if type(basis) is list:
        if len(basis) != 3 or not all(_numbers(row, 3) for row in basis):
            raise WireError("bad_basis", "a basis matrix must be 3 rows of 3 numbers", source)
        try:
            finite = bool(np.all(np.isfinite(np.array(basis, dtype=float))))
        except OverflowError:
            finite = False
        if not finite:
            raise WireError("non_finite", "the basis matrix has a NaN or infinite entry", source)
    elif type(basis) is not str:
        raise WireError("bad_basis", "'basis' must be a preset name or 3 rows of 3 numbers",
                        source)
    try:
        return basis_matrix(basis)
    except BasisError as exc:
        raise WireError("bad_basis", str(exc), source) from None


def _body_key(body: dict, style: str, i: int, source: str) -> tuple[str | None, int | None]:
    if style == "steamvr":
        role = body.get("role")
        if type(role) is not str or not 0 < len(role) <= _NAME_MAX:
            raise WireError("malformed", f"body {i}: 'role' must be a non-empty string", source)
        return role, None
    name, ident = body.get("name"), body.get("id")
    if name is not None and (type(name) is not str or not 0 < len(name) <= _NAME_MAX):
        raise WireError("malformed", f"body {i}: 'name' must be a non-empty string", source)
    if ident is not None and not _nonneg_int(ident):
        raise WireError("malformed", f"body {i}: 'id' must be a non-negative integer", source)
    if name is None and ident is None:
        raise WireError("malformed", f"body {i}: needs a 'name' or an 'id'", source)
    return name, ident


def _bodies(msg: dict, style: str, source: str):
    bodies = msg.get("bodies")
    if type(bodies) is not list:
        raise WireError("malformed", "'bodies' must be a list", source)
    if len(bodies) > MAX_BODIES:
        raise WireError("malformed", f"more than {MAX_BODIES} bodies", source)
    names, ids, poses = [], [], []
    pose_field = "matrix_3x4" if style == "steamvr" else "position"
    for i, body in enumerate(bodies):
        if type(body) is not dict:
            raise WireError("malformed", f"body {i} must be an object", source)
        name, ident = _body_key(body, style, i, source)
        tracked = body.get("tracked", True)
        if type(tracked) is not bool:
            raise WireError("malformed", f"body {i}: 'tracked' must be true or false", source)
        if not tracked:
            continue
        if style == "steamvr":
            m = body.get("matrix_3x4")
            if type(m) is not list or len(m) != 3 or not all(_numbers(r, 4) for r in m):
                raise WireError("malformed", f"body {i}: 'matrix_3x4' must be 3 rows of 4 "
                                             "numbers", source)
            poses.append(m)
        else:
            p, q = body.get("position"), body.get("quat_xyzw")
            if not _numbers(p, 3):
                raise WireError("malformed", f"body {i}: '{pose_field}' must be 3 numbers",
                                source)
            if not _numbers(q, 4):
                raise WireError("malformed", f"body {i}: 'quat_xyzw' must be 4 numbers", source)
            poses.append(p + q)
        names.append(name)
        ids.append(ident)
    return names, ids, poses


def _to_array(poses: list, shape: tuple[int, ...], source: str) -> np.ndarray:
    try:
        a = np.array(poses, dtype=float).reshape(shape)
    except OverflowError:  # an integer beyond float range: as good as infinite
        raise WireError("non_finite", "a number is out of float range", source) from None
    if not np.isfinite(a).all():
        raise WireError("non_finite", "a pose has a NaN or infinite number", source)
    # Rotation parts are within [-1, 1], so any larger number is a position. (No pose at all:
    # every body untracked, a full occlusion, which the body map refuses as missing_body.)
    if a.size and np.abs(a).max() > MAX_POSITION_M:
        raise WireError("out_of_range", f"a position is more than {MAX_POSITION_M:g} m from "
                        "the origin: check the stream's units (metres)", source)
    return a


_OPTITRACK_MAPS: dict[bytes, np.ndarray] = {}


def _optitrack_map(basis: np.ndarray) -> np.ndarray:
    """T (7, 7) with [p_ours, w, v_ours] = [p, v, w] @ T for rows (x, y, z, qx, qy, qz, qw).

    Conjugating a rotation by B (R -> B R B^T) keeps its angle and turns its axis by B, so the
    quaternion's vector part turns like a position and w stays.
    """
    key = basis.tobytes()
    t = _OPTITRACK_MAPS.get(key)
    if t is None:
        t = np.zeros((7, 7))
        t[:3, :3] = basis.T
        t[3:6, 4:7] = basis.T
        t[6, 3] = 1.0
        if len(_OPTITRACK_MAPS) < 64:
            _OPTITRACK_MAPS[key] = t
    return t


def _convert_optitrack(a: np.ndarray, basis: np.ndarray, source: str):
    # Six bodies: plain floats beat numpy's per-call overhead for the norms.
    norms = [math.sqrt(x * x + y * y + z * z + w * w) for x, y, z, w in a[:, 3:].tolist()]
    for i, norm in enumerate(norms):
        if abs(norm - 1.0) > ROTATION_TOLERANCE:
            raise WireError("non_unit_quaternion", f"body {i}: |q| = {norm:.6g}", source)
    out = a @ _optitrack_map(basis)
    quats = out[:, 3:]
    quats /= np.array(norms)[:, None]
    return out[:, :3], quats


def _convert_steamvr(a: np.ndarray, basis: np.ndarray, source: str):
    rot, t = a[:, :, :3], a[:, :, 3]
    err = np.abs(np.swapaxes(rot, 1, 2) @ rot - _EYE).max(axis=(1, 2))
    det_err = np.abs(np.linalg.det(rot) - 1.0)
    bad = np.flatnonzero((err > ROTATION_TOLERANCE) | (det_err > ROTATION_TOLERANCE))
    if len(bad):
        raise WireError("non_unit_quaternion", f"body {int(bad[0])}: the 3x3 part of "
                                               "'matrix_3x4' is not a rotation", source)
    return t @ basis.T, matrices_to_quats(basis @ rot @ basis.T)


def decode(payload: bytes, *, expect_source: str | None = None) -> WireFrame:
    """Parse, validate and convert one message.

    Args:
        payload: The message bytes (UTF-8 JSON).
        expect_source: The source id the message must carry (its zenoh key's last chunk).

    Returns:
        The frame, bodies in our world frame.

    Raises:
        WireError: the message is rejected; `cause` says why (one of WIRE_CAUSES).
    """
    msg = _parse(payload)
    source, seq, capture_ns, style = _header(msg)
    if expect_source is not None and source != expect_source:
        raise WireError("malformed", f"source {source!r} arrived on the key of "
                                     f"{expect_source!r}", source)
    names, ids, poses = _bodies(msg, style, source)
    basis = _basis(msg, source)
    n = len(poses)
    if style == "steamvr":
        positions, quats = _convert_steamvr(_to_array(poses, (n, 3, 4), source), basis, source)
    else:
        positions, quats = _convert_optitrack(_to_array(poses, (n, 7), source), basis, source)
    return WireFrame(source=source, seq=seq, capture_ns=capture_ns, style=style, basis=basis,
                     names=tuple(names), ids=tuple(ids), positions=positions, quats=quats)


def encode_message(message: dict) -> bytes:
    """A message dict as compact UTF-8 JSON; NaN or infinity raise ValueError."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode("utf-8")


def encode(*, source: str, seq: int, capture_ns: int, style: str, names, positions, quats,
           basis="zup", ids=None) -> bytes:
    """Encode bodies given in OUR world frame as a v1 message in the stream's `basis`.

    Args:
        source: Source id (SOURCE_PATTERN).
        seq: Sequence number, >= 0.
        capture_ns: Capture timestamp in [ns], >= 0.
        style: "optitrack" (names are rigid-body names) or "steamvr" (names are roles).
        names: n body names or roles.
        positions: (n, 3) in [m], our frame.
        quats: (n, 4) unit quaternions (w, x, y, z), our frame.
        basis: Preset name or (3, 3) rotation, written into the message as given.
        ids: Optional n rigid-body ids (optitrack only).

    Returns:
        The message bytes.
    """
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; choose one of {', '.join(STYLES)}")
    if not SOURCE_PATTERN.fullmatch(source):
        raise ValueError(f"source id {source!r} must match [A-Za-z0-9_][A-Za-z0-9_.-]{{0,63}}")
    b = basis_matrix(basis)
    positions = np.asarray(positions, dtype=float) @ b  # p_stream = B^T p_ours, row-wise
    quats = np.asarray(quats, dtype=float)
    if style == "steamvr":
        rot = b.T @ quat_to_matrix(quats) @ b
        bodies = [{"role": r, "matrix_3x4": np.concatenate([m, p[:, None]], axis=1).tolist()}
                  for r, m, p in zip(names, rot, positions, strict=True)]
    else:
        vec = quats[:, 1:] @ b
        xyzw = np.concatenate([vec, quats[:, :1]], axis=1)
        bodies = [{"name": n, "position": p.tolist(), "quat_xyzw": q.tolist()}
                  for n, p, q in zip(names, positions, xyzw, strict=True)]
        if ids is not None:
            for body, ident in zip(bodies, ids, strict=True):
                body["id"] = int(ident)
    wire_basis = basis if isinstance(basis, str) else np.asarray(basis, float).tolist()
    return encode_message({"version": WIRE_VERSION, "source": source, "seq": int(seq),
                           "capture_ns": int(capture_ns), "style": style, "basis": wire_basis,
                           "bodies": bodies})
