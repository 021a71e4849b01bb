"""A NatNet server simulator that stands in for Motive, for the bridge tests.

Written from the protocol description (NaturalPoint's packet layout: `NatNetTypes.h`, the SDK's
direct-depacketization notes), not from the bridge's client: every packet is packed here with
`struct`, field by field. Unicast: the simulator answers on its command port and sends frames to
the address the client's requests came from.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass

NAT_CONNECT, NAT_SERVERINFO, NAT_REQUEST_MODELDEF, NAT_MODELDEF = 0, 1, 4, 5
NAT_FRAMEOFDATA, NAT_KEEPALIVE = 7, 10
CLOCK_HZ = 10_000_000  # Motive's high-resolution clock ticks per second (the sim's choice)


@dataclass
class SimBody:
    """A rigid body: Motive id, name, pose in Motive's Y-up axes, tracking-valid flag."""

    id: int
    name: str
    position: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    tracked: bool = True


def packet(message_id: int, payload: bytes) -> bytes:
    return struct.pack("<HH", message_id, len(payload)) + payload


def cstr(text: str) -> bytes:
    return text.encode() + b"\0"


def server_info(version=(4, 1, 0, 0), multicast=False) -> bytes:
    sender = b"Motive".ljust(256, b"\0") + bytes((3, 1, 0, 0)) + bytes(version)
    return packet(NAT_SERVERINFO, sender + struct.pack("<QHB4B", CLOCK_HZ, 1511,
                                                       int(multicast), 239, 255, 42, 99))


def _sized(v, blob: bytes) -> bytes:
    return struct.pack("<i", len(blob)) + blob if v >= (4, 1) else blob


def model_definitions(bodies, version=(4, 1, 0, 0)) -> bytes:
    """A marker set dataset, then one rigid-body dataset per body (markers with names, 4.0+)."""
    v = tuple(version[:2])
    datasets = []
    ms = cstr("all") + struct.pack("<i", 2) + cstr("m1") + cstr("m2")
    datasets.append(struct.pack("<i", 0) + _sized(v, ms))
    for b in bodies:
        desc = cstr(b.name) + struct.pack("<ii3f", b.id, -1, 0.0, 0.0, 0.0)
        desc += struct.pack("<i", 3) + struct.pack("<9f", *[0.01 * i for i in range(9)])
        desc += struct.pack("<3i", 0, 0, 0)
        if v >= (4, 0):
            desc += cstr("Marker1") + cstr("Marker2") + cstr("Marker3")
        datasets.append(struct.pack("<i", 1) + _sized(v, desc))
    return packet(NAT_MODELDEF, struct.pack("<i", len(datasets)) + b"".join(datasets))


def _section(v, count: int, blob: bytes) -> bytes:
    head = struct.pack("<i", count)
    return head + (struct.pack("<i", len(blob)) if v >= (4, 1) else b"") + blob


def frame_of_data(frame_number: int, bodies, version=(4, 1, 0, 0), mid_exposure=0,
                  transmit=0, models_changed=False) -> bytes:
    """A full frame: marker sets, unlabeled markers, rigid bodies, skeletons, (assets),
    labeled markers, force plates, devices, suffix; every section non-empty but the assets'."""
    v = tuple(version[:2])
    out = struct.pack("<i", frame_number)
    out += _section(v, 1, cstr("all") + struct.pack("<i", 2) + struct.pack("<6f", *range(6)))
    out += _section(v, 1, struct.pack("<3f", 1.0, 2.0, 3.0))
    rbs = b"".join(struct.pack("<i3f4ffh", b.id, *b.position, *b.quat_xyzw, 0.0005,
                               1 if b.tracked else 0) for b in bodies)
    out += _section(v, len(bodies), rbs)
    bone = struct.pack("<i3f4ffh", (1 << 16) | 1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0, 0.0, 1)
    out += _section(v, 1, struct.pack("<ii", 1, 1) + bone)
    if v >= (4, 1):
        out += _section(v, 0, b"")  # assets
    out += _section(v, 1, struct.pack("<i3ffhf", 7, 0.5, 0.5, 0.5, 0.014, 0, 0.0001))
    plate = struct.pack("<ii", 1, 1) + struct.pack("<i", 2) + struct.pack("<2f", 9.8, 9.7)
    out += _section(v, 1, plate)  # force plates
    out += _section(v, 1, plate)  # devices
    out += struct.pack("<II", 0, 0) + struct.pack("<d", frame_number / 120.0)
    out += struct.pack("<QQQ", mid_exposure, mid_exposure + 1000, transmit)
    if v >= (4, 1):
        out += struct.pack("<II", 0, 0)
    out += struct.pack("<h", 0x02 if models_changed else 0) + struct.pack("<i", 0)
    return packet(NAT_FRAMEOFDATA, out)


class NatNetSimulator:
    """Motive on loopback: answers connect and model-definition requests; `stream` sends frames.

    Attributes:
        port: The command port (bound on 127.0.0.1).
        client: The client's address, once it connected.
        keep_alives, modeldef_requests: Requests seen.
    """

    def __init__(self, bodies, version=(4, 1, 0, 0)) -> None:
        self.bodies, self.version = bodies, version
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.client: tuple[str, int] | None = None
        self.keep_alives = self.modeldef_requests = 0
        self.modeldef_requested = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, sender = self.sock.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            message_id, size = struct.unpack_from("<HH", data)
            assert size == len(data) - 4
            if message_id == NAT_CONNECT:
                self.client = sender
                self.sock.sendto(server_info(self.version), sender)
            elif message_id == NAT_REQUEST_MODELDEF:
                self.modeldef_requests += 1
                self.sock.sendto(model_definitions(self.bodies, self.version), sender)
                self.modeldef_requested.set()
            elif message_id == NAT_KEEPALIVE:
                self.keep_alives += 1

    def send_frame(self, frame_number: int, bodies=None, latency_ticks: int = 0) -> None:
        assert self.client is not None
        mid = 1_000_000 + frame_number * CLOCK_HZ // 120
        self.sock.sendto(frame_of_data(frame_number, self.bodies if bodies is None else bodies,
                                       self.version, mid, mid + latency_ticks), self.client)

    def stream(self, frames, rate_hz: float = 120.0) -> None:
        """Send (frame_number, bodies) pairs on absolute deadlines."""
        start = time.monotonic()
        for i, (number, bodies) in enumerate(frames):
            delay = start + i / rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.send_frame(number, bodies, latency_ticks=CLOCK_HZ // 250)  # 4 ms inside

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sock.close()
