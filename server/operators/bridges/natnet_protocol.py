"""NatNet (OptiTrack Motive) packets, client side: bytes in, values out; no sockets.

Written from NaturalPoint's description of the protocol (the packet layout of `NatNetTypes.h` and
the NatNet SDK's direct-depacketization notes), for the parts a rigid-body bridge needs: the
connect / keep-alive / model-definition requests, the server-info answer, the model definitions
(rigid-body names) and the frame of data (frame number, rigid bodies with their tracking-valid
flag, the frame's timestamps). Versions 3.0 to 4.x are read; 2.x is refused.

Why not a package (all three looked at, 2025): `natnet` 0.3.0 (MIT, pure Python) polls its
non-blocking sockets in a busy loop that sends one keep-alive per poll in unicast mode (one core
at 100 % and a flood of keep-alives to Motive) and prints warnings to stdout; `natnetsdk` 4.1.1 is
an unofficial re-upload of OptiTrack's sample program (Apache-2.0), which prints every frame and
has no library API; `motioncapture` 1.1 (MIT, C++ binding, works on Linux without the vendor SDK)
exposes only name, position and rotation per rigid body: no tracking-valid flag and no frame
number, so neither untracked bodies nor dropped frames could be counted. The subset needed here
is a few hundred lines and has no dependency.

Layout, little-endian throughout: a packet is ``uint16 message id, uint16 payload bytes,
payload``. Strings are NUL-terminated UTF-8. Since 4.1 every data section of a frame and every
dataset of the model definitions is preceded by its size in bytes, which lets a reader skip what
it does not use; before 4.1 the skipped parts are walked field by field.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

__all__ = [
    "NAT_CONNECT",
    "NAT_FRAMEOFDATA",
    "NAT_KEEPALIVE",
    "NAT_MODELDEF",
    "NAT_REQUEST_MODELDEF",
    "NAT_SERVERINFO",
    "FrameOfData",
    "NatNetFormatError",
    "RigidBody",
    "ServerInfo",
    "connect_request",
    "keep_alive_request",
    "model_definitions_request",
    "parse_frame",
    "parse_model_definitions",
    "parse_server_info",
    "split_packet",
]

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100

#: The NatNet version this client asks for in its connect request.
CLIENT_NATNET_VERSION = (4, 1, 0, 0)
_NAME_BYTES = 256  # sSender.szName
_DATASET_RIGID_BODY, _DATASET_MARKER_SET, _DATASET_SKELETON = 1, 0, 2
_RIGID_BODY_FRAME = struct.Struct("<i3f4ffh")  # id, x y z, qx qy qz qw, mean error, params


class NatNetFormatError(ValueError):
    """A packet that does not parse (truncated, inconsistent size, unsupported version)."""


@dataclass(frozen=True)
class ServerInfo:
    """The server's answer to a connect request (NAT_SERVERINFO, sSender_Server).

    Attributes:
        app_name: The server application ("Motive").
        app_version: Its version (major, minor, build, revision).
        natnet_version: The NatNet protocol version it streams (major, minor, build, revision).
        clock_hz: Frequency of the server's high-resolution clock in [Hz] (0 when not sent).
        data_port: The server's data port.
        multicast: True when the server streams by multicast.
    """

    app_name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_hz: int = 0
    data_port: int = 0
    multicast: bool = False


@dataclass(frozen=True)
class RigidBody:
    """One rigid body of a frame, in the stream's own axes.

    Attributes:
        id: Motive's streaming id.
        position: (x, y, z) in the stream's units (metres by default).
        quat_xyzw: Orientation (qx, qy, qz, qw).
        tracked: The tracking-valid flag (bit 0 of the body's params).
        error: Mean marker error in [m].
    """

    id: int
    position: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    tracked: bool
    error: float


@dataclass(frozen=True)
class FrameOfData:
    """The parts of a NAT_FRAMEOFDATA packet a rigid-body bridge uses.

    Attributes:
        frame_number: Motive's frame counter (+1 per camera frame).
        rigid_bodies: The frame's rigid bodies.
        timestamp_s: Seconds since the server's capture start; None if the suffix was cut.
        mid_exposure_ticks: Server clock at the cameras' mid-exposure; 0 when unknown.
        transmit_ticks: Server clock when the frame was sent; 0 when unknown.
        models_changed: The server's list of tracked models changed (names may be new).
    """

    frame_number: int
    rigid_bodies: tuple[RigidBody, ...]
    timestamp_s: float | None = None
    mid_exposure_ticks: int = 0
    transmit_ticks: int = 0
    models_changed: bool = False


class _Reader:
    def __init__(self, data: bytes, offset: int = 0) -> None:
        self.data, self.offset = data, offset

    def unpack(self, fmt: str | struct.Struct) -> tuple:
        s = fmt if isinstance(fmt, struct.Struct) else struct.Struct("<" + fmt)
        try:
            values = s.unpack_from(self.data, self.offset)
        except struct.error:
            raise NatNetFormatError(f"packet truncated at byte {self.offset}") from None
        self.offset += s.size
        return values

    def int32(self) -> int:
        return self.unpack("i")[0]

    def count(self, what: str) -> int:
        n = self.int32()
        if n < 0 or n > len(self.data):
            raise NatNetFormatError(f"impossible {what} count {n}")
        return n

    def skip(self, n: int) -> None:
        if n < 0 or self.offset + n > len(self.data):
            raise NatNetFormatError(f"packet truncated at byte {self.offset} (skipping {n})")
        self.offset += n

    def string(self) -> str:
        end = self.data.find(b"\0", self.offset)
        if end < 0:
            raise NatNetFormatError(f"unterminated string at byte {self.offset}")
        text = self.data[self.offset:end].decode("utf-8", errors="replace")
        self.offset = end + 1
        return text


def _request(message_id: int, payload: bytes = b"") -> bytes:
    return struct.pack("<HH", message_id, len(payload)) + payload


def connect_request(app_name: str = "ExtremControl bridge",
                    natnet_version: tuple[int, int, int, int] = CLIENT_NATNET_VERSION) -> bytes:
    """NAT_CONNECT with an sSender payload: the client's name, its version, the NatNet version
    it asks for."""
    name = app_name.encode("utf-8")[:_NAME_BYTES - 1].ljust(_NAME_BYTES, b"\0")
    return _request(NAT_CONNECT, name + bytes((1, 0, 0, 0)) + bytes(natnet_version))


def keep_alive_request() -> bytes:
    """NAT_KEEPALIVE: a unicast client sends it periodically so the server keeps streaming."""
    return _request(NAT_KEEPALIVE)


def model_definitions_request() -> bytes:
    """NAT_REQUEST_MODELDEF: ask for the data descriptions (rigid-body names)."""
    return _request(NAT_REQUEST_MODELDEF)


def split_packet(packet: bytes) -> tuple[int, bytes]:
    """(message id, payload) of a packet whose header size matches its length.

    Raises:
        NatNetFormatError: shorter than its header, or a size that disagrees with the datagram.
    """
    if len(packet) < 4:
        raise NatNetFormatError(f"a packet of {len(packet)} bytes has no header")
    message_id, size = struct.unpack_from("<HH", packet)
    # The size field is 16 bits; a frame of data can exceed 64 KiB only with a huge marker
    # count, and then the field wraps: accept a datagram longer by a multiple of 65536.
    if len(packet) - 4 < size or (len(packet) - 4 - size) % 65536:
        raise NatNetFormatError(f"header says {size} payload bytes, datagram has "
                                f"{len(packet) - 4}")
    return message_id, packet[4:]


def parse_server_info(payload: bytes) -> ServerInfo:
    """The NAT_SERVERINFO payload (sSender, then clock frequency, data port, multicast flag)."""
    r = _Reader(payload)
    name = r.unpack(f"{_NAME_BYTES}s")[0].split(b"\0", 1)[0].decode("utf-8", errors="replace")
    app = r.unpack("4B")
    natnet = r.unpack("4B")
    clock_hz = data_port = 0
    multicast = False
    if len(payload) >= r.offset + 11:  # the connection info NatNet 3.0 added
        clock_hz, data_port, multicast_byte = r.unpack("QHB")
        multicast = bool(multicast_byte)
    return ServerInfo(app_name=name, app_version=app, natnet_version=natnet, clock_hz=clock_hz,
                      data_port=data_port, multicast=multicast)


def _check_version(version: tuple[int, ...]) -> tuple[int, int]:
    major, minor = version[0], version[1]
    if major < 3:
        raise NatNetFormatError(f"NatNet {major}.{minor} is not supported; Motive 2.x or later "
                                "streams NatNet 3.0 or later")
    return major, minor


def _rigid_body_description(r: _Reader, version: tuple[int, int]) -> tuple[int, str]:
    name = r.string()
    ident, _parent = r.unpack("ii")
    r.skip(12)  # offset from the parent
    markers = r.count("marker")
    r.skip(16 * markers)  # marker offsets (3 floats) and required active labels (int)
    if version >= (4, 0):
        for _ in range(markers):
            r.string()  # marker names
    return ident, name


def parse_model_definitions(payload: bytes, version: tuple[int, ...]) -> dict[int, str]:
    """Rigid-body id -> name from a NAT_MODELDEF payload (other datasets are skipped).

    Args:
        payload: The packet's payload.
        version: The server's NatNet version (ServerInfo.natnet_version).

    Raises:
        NatNetFormatError: the payload does not parse.
    """
    v = _check_version(version)
    r = _Reader(payload)
    names: dict[int, str] = {}
    for _ in range(r.count("dataset")):
        kind = r.int32()
        if v >= (4, 1):
            size = r.count("dataset byte")
            end = r.offset + size
            if kind == _DATASET_RIGID_BODY:
                ident, name = _rigid_body_description(r, v)
                names[ident] = name
            r.offset = end
            if end > len(payload):
                raise NatNetFormatError("dataset runs past the packet")
            continue
        if kind == _DATASET_RIGID_BODY:
            ident, name = _rigid_body_description(r, v)
            names[ident] = name
        elif kind == _DATASET_MARKER_SET:
            r.string()
            for _ in range(r.count("marker")):
                r.string()
        elif kind == _DATASET_SKELETON:
            r.string()
            r.int32()
            for _ in range(r.count("bone")):
                _rigid_body_description(r, v)
        else:
            # Force plates, devices and cameras come after the rigid bodies in Motive's order,
            # and before 4.1 their size is not given: stop here with what was read.
            break
    return names


def _skip_sized(r: _Reader, v: tuple[int, int], walk) -> int:
    """A counted section: skip it by its byte size (4.1+) or by walking it; returns the count."""
    n = r.count("section")
    if v >= (4, 1):
        r.skip(r.count("section byte"))
    else:
        walk(r, n)
    return n


def _walk_marker_sets(r: _Reader, n: int) -> None:
    for _ in range(n):
        r.string()
        r.skip(12 * r.count("marker"))


def _walk_skeletons(r: _Reader, n: int) -> None:
    for _ in range(n):
        r.int32()
        r.skip(_RIGID_BODY_FRAME.size * r.count("bone"))


def _walk_channels(r: _Reader, n: int) -> None:  # force plates and devices
    for _ in range(n):
        r.int32()
        for _ in range(r.count("channel")):
            r.skip(4 * r.count("sample"))


def parse_frame(payload: bytes, version: tuple[int, ...]) -> FrameOfData:
    """The frame number, rigid bodies and timestamps of a NAT_FRAMEOFDATA payload.

    Args:
        payload: The packet's payload.
        version: The server's NatNet version (ServerInfo.natnet_version).

    Raises:
        NatNetFormatError: the payload does not parse up to the rigid bodies. A frame cut after
            them keeps its bodies and has no timestamps.
    """
    v = _check_version(version)
    r = _Reader(payload)
    frame_number = r.int32()
    _skip_sized(r, v, _walk_marker_sets)
    _skip_sized(r, v, lambda r, n: r.skip(12 * n))  # unlabeled markers
    n_bodies = r.count("rigid body")
    if v >= (4, 1):
        r.int32()  # the section's size: the bodies are read one by one anyway
    bodies = []
    for _ in range(n_bodies):
        ident, x, y, z, qx, qy, qz, qw, error, params = r.unpack(_RIGID_BODY_FRAME)
        # Garbage floats (a version mismatch, a corrupt datagram) make the body untracked, not
        # a NaN on the wire.
        finite = all(math.isfinite(v) for v in (x, y, z, qx, qy, qz, qw))
        bodies.append(RigidBody(id=ident, position=(x, y, z), quat_xyzw=(qx, qy, qz, qw),
                                tracked=bool(params & 0x01) and finite, error=error))
    frame = FrameOfData(frame_number=frame_number, rigid_bodies=tuple(bodies))
    try:
        _skip_sized(r, v, _walk_skeletons)
        if v >= (4, 1):
            _skip_sized(r, v, lambda r, n: None)  # assets (4.1+, always sized)
        _skip_sized(r, v, lambda r, n: r.skip(26 * n))  # labeled markers: id, xyz, size,
        # params, residual
        _skip_sized(r, v, _walk_channels)  # force plates
        _skip_sized(r, v, _walk_channels)  # devices
        r.skip(8)  # timecode, timecode sub-frame
        (timestamp_s,) = r.unpack("d")
        mid_exposure, _received, transmit = r.unpack("QQQ")
        if v >= (4, 1):
            r.skip(8)  # precision timestamp: seconds, fraction
        (params,) = r.unpack("h")
    except NatNetFormatError:
        return frame
    return FrameOfData(frame_number=frame_number, rigid_bodies=frame.rigid_bodies,
                       timestamp_s=timestamp_s, mid_exposure_ticks=mid_exposure,
                       transmit_ticks=transmit, models_changed=bool(params & 0x02))
