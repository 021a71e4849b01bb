"""`bridge optitrack`: a unicast NatNet client for Motive's rigid bodies (sockets only; the bytes
are parsed in natnet_protocol.py and turned into wire bodies in messages.py).

Unicast NatNet: the client sends NAT_CONNECT to the server's command port and gets
NAT_SERVERINFO back; it then asks for the model definitions (the rigid bodies' names) and keeps
the stream alive with NAT_KEEPALIVE. Motive sends the frames of data to the address and port
the client's requests come from, so one UDP socket does everything.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass

from server.io.bases import BASIS_PRESETS
from server.io.body_map import DEFAULT_OPTITRACK_MAP, BodyMap
from server.io.ingest import load_body_maps
from server.operators.bridges import natnet_protocol as nn
from server.operators.bridges.common import (
    BridgeCfg,
    BridgeError,
    DeviceSample,
    parse_host_port,
    resolve_ipv4,
)
from server.operators.bridges.messages import optitrack_bodies

__all__ = ["NatNetReader", "OptiTrackCfg"]

_RECV_BYTES = 65536 * 4
_RETRY_S = 0.5  # connect and model-definition requests are repeated this often until answered


@dataclass(kw_only=True)
class OptiTrackCfg(BridgeCfg):
    """`bridge optitrack`: Motive's rigid bodies over unicast NatNet 3.0-4.x.

    Attributes:
        natnet: Motive's address and command port, HOST:PORT (Settings → Streaming: Local
            Interface, Command Port; 1510 by default).
        body_map: A body-map JSON file naming which rigid body feeds which link
            (docs/wire-format.md, *Body maps*); without it, Motive's default names Hip, Chest,
            LHand, RHand, LFoot, RFoot (or pelvis, torso, left_hand, ...) are used.
        basis: The axes Motive streams in: motive_yup (Up Axis Y, Motive's default) or zup.
        connect_timeout_s: Give up when Motive has not answered the connect request in this
            many seconds.
        keep_alive_s: Seconds between keep-alive requests.
    """

    natnet: str = "127.0.0.1:1510"
    body_map: str | None = None
    basis: str = "motive_yup"
    connect_timeout_s: float = 5.0
    keep_alive_s: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        parse_host_port(self.natnet, "--natnet")
        if self.basis not in BASIS_PRESETS:
            raise ValueError(f"basis {self.basis!r}; choose one of {', '.join(BASIS_PRESETS)}")
        if not self.connect_timeout_s > 0 or not self.keep_alive_s > 0:
            raise ValueError("connect_timeout_s and keep_alive_s must be positive")

    def load_body_map(self) -> BodyMap:
        """The bridge's body map: the file's, or the default OptiTrack map.

        Raises:
            BridgeError: the file is missing or not a body map.
        """
        if self.body_map is None:
            return DEFAULT_OPTITRACK_MAP
        try:
            return load_body_maps({self.source: self.body_map})[self.source]
        except ValueError as exc:
            raise BridgeError(str(exc)) from None


class NatNetReader:
    """Reads rigid-body frames from Motive.

    Args:
        cfg: The bridge's configuration.
        body_map: Which rigid body feeds which link.

    Attributes:
        server: The server's answer to the connect request, once connected.
        names: Rigid-body id -> name, from the model definitions.
        unmapped: Names of rigid bodies the body map does not know, seen so far.
    """

    kind = "optitrack"

    def __init__(self, cfg: OptiTrackCfg, body_map: BodyMap) -> None:
        self.cfg, self.body_map = cfg, body_map
        self.device = cfg.natnet
        self._host, self._port = parse_host_port(cfg.natnet, "--natnet")
        self._address: tuple[str, int] | None = None
        self._sock: socket.socket | None = None
        self.server: nn.ServerInfo | None = None
        self.names: dict[int, str] = {}
        self._have_names = False
        self.unmapped: set[str] = set()
        self.bad_packets = 0
        self._next_keep_alive = self._next_modeldef = 0.0

    # ------------------------------------------------------------------ connection
    def open(self) -> None:
        """Connect: NAT_CONNECT until NAT_SERVERINFO answers.

        Raises:
            BridgeError: the name does not resolve, nothing answers within connect_timeout_s,
                the server streams multicast or a NatNet version before 3.0.
        """
        self._address = resolve_ipv4(self._host, self._port, "--natnet")
        sock = self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _RECV_BYTES)
        sock.bind(("0.0.0.0", 0))
        deadline = time.monotonic() + self.cfg.connect_timeout_s
        while self.server is None:
            now = time.monotonic()
            if now >= deadline:
                self.close()
                raise BridgeError(
                    f"no answer from a NatNet server at {self.device} within "
                    f"{self.cfg.connect_timeout_s:g} s: is Motive running with streaming on "
                    "(Settings → Streaming: Enable, Transmission Type Unicast, this address as "
                    "Local Interface, this port as Command Port) and is UDP to it allowed?")
            self._send(nn.connect_request())
            for packet, _ in self._receive(min(_RETRY_S, deadline - now)):
                self._handle(packet)
        info = self.server
        if info.multicast:
            self.close()
            raise BridgeError(f"{info.app_name} at {self.device} streams multicast; set "
                              "Settings → Streaming → Transmission Type to Unicast")
        if info.natnet_version[0] < 3:
            self.close()
            raise BridgeError(f"{info.app_name} at {self.device} streams NatNet "
                              f"{'.'.join(map(str, info.natnet_version))}; 3.0 or later needed")
        # The model definitions are asked for by the first read, once the caller is ready for
        # frames (Motive answers that request at once and streams anyway).
        self._next_modeldef = 0.0
        self._next_keep_alive = time.monotonic() + self.cfg.keep_alive_s

    def describe(self) -> str:
        info = self.server
        if info is None:
            return self.device
        return (f"{info.app_name} {'.'.join(map(str, info.app_version))} at {self.device}, "
                f"NatNet {'.'.join(map(str, info.natnet_version))}")

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    def _send(self, packet: bytes) -> None:
        assert self._sock is not None and self._address is not None
        try:
            self._sock.sendto(packet, self._address)
        except OSError:
            pass  # no route yet, or an ICMP error from an earlier send: the next try repeats

    def _receive(self, timeout_s: float) -> list[tuple[bytes, int]]:
        """(datagram, arrival ns) from the server: waits up to timeout_s for the first, then
        drains what is queued."""
        sock, address = self._sock, self._address
        assert sock is not None and address is not None
        packets: list[tuple[bytes, int]] = []
        sock.settimeout(max(timeout_s, 0.0))
        while True:
            try:
                data, sender = sock.recvfrom(_RECV_BYTES)
            except (TimeoutError, BlockingIOError):
                return packets
            except (ConnectionRefusedError, ConnectionResetError):
                # ICMP port unreachable (Windows reports it as a reset): nobody there yet
                return packets
            if sender[0] == address[0]:  # anything else on this port is not Motive's
                packets.append((data, time.monotonic_ns()))
            sock.settimeout(0.0)

    def _handle(self, packet: bytes, receive_ns: int = 0) -> DeviceSample | None:
        try:
            message_id, payload = nn.split_packet(packet)
            if message_id == nn.NAT_SERVERINFO:
                self.server = self.server or nn.parse_server_info(payload)
            elif self.server is None:
                return None
            elif message_id == nn.NAT_MODELDEF:
                self.names.update(nn.parse_model_definitions(payload,
                                                             self.server.natnet_version))
                self._have_names = True
            elif message_id == nn.NAT_FRAMEOFDATA:
                return self._sample(nn.parse_frame(payload, self.server.natnet_version),
                                    receive_ns)
        except nn.NatNetFormatError:
            self.bad_packets += 1
        return None

    # ------------------------------------------------------------------ frames
    def _sample(self, frame: nn.FrameOfData, receive_ns: int) -> DeviceSample | None:
        now = time.monotonic()
        new_body = any(rb.id not in self.names for rb in frame.rigid_bodies)
        if (frame.models_changed or new_body or not self._have_names) and \
                now >= self._next_modeldef:
            self._send(nn.model_definitions_request())
            self._next_modeldef = now + _RETRY_S
        if not self._have_names:
            return None  # names first: a frame of ids alone would be refused as unknown bodies
        bodies, untracked, unmapped = optitrack_bodies(frame, self.names, self.body_map)
        self.unmapped.update(unmapped)
        info = self.server
        latency_ns = 0
        if info is not None and info.clock_hz > 0 and \
                0 < frame.mid_exposure_ticks <= frame.transmit_ticks:
            latency_ns = round((frame.transmit_ticks - frame.mid_exposure_ticks)
                               * 1e9 / info.clock_hz)
        return DeviceSample(frame_number=frame.frame_number, style="optitrack",
                            basis=self.cfg.basis, bodies=bodies, untracked=untracked,
                            receive_ns=receive_ns, device_latency_ns=latency_ns)

    def read(self, timeout_s: float) -> list[DeviceSample]:
        """The frames that arrived within timeout_s (at least one, or none on timeout)."""
        now = time.monotonic()
        if now >= self._next_keep_alive:
            self._send(nn.keep_alive_request())
            self._next_keep_alive = now + self.cfg.keep_alive_s
        if not self._have_names and now >= self._next_modeldef:
            self._send(nn.model_definitions_request())
            self._next_modeldef = now + _RETRY_S
        samples = []
        for packet, receive_ns in self._receive(timeout_s):
            sample = self._handle(packet, receive_ns)
            if sample is not None:
                samples.append(sample)
        return samples
