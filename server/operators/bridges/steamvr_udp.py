"""`bridge steamvr-udp`: receives the paper's SteamVR streamer's UDP packets (socket only; the
text is parsed in steamvr_protocol.py and turned into wire bodies in messages.py).

The streamer broadcasts to 255.255.255.255:5005 by default (or sends to one address), so the
bridge binds HOST:PORT (0.0.0.0:5005 takes both) and waits; it never sends anything back.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass

from server.operators.bridges.common import (
    BridgeCfg,
    BridgeError,
    DeviceSample,
    parse_host_port,
    resolve_ipv4,
)
from server.operators.bridges.messages import steamvr_bodies
from server.operators.bridges.steamvr_protocol import (
    MAX_PACKET_BYTES,
    SteamVRFormatError,
    parse_packet,
)

__all__ = ["SteamVRUdpCfg", "SteamVRUdpReader"]


@dataclass(kw_only=True)
class SteamVRUdpCfg(BridgeCfg):
    """`bridge steamvr-udp`: the SteamVR streamer's UDP text packets.

    Attributes:
        udp: The address and port to receive on, HOST:PORT (0.0.0.0:5005 receives the
            streamer's default broadcast; 127.0.0.1:5005 only packets from this machine).
    """

    source: str = "vr"
    udp: str = "0.0.0.0:5005"

    def __post_init__(self) -> None:
        super().__post_init__()
        parse_host_port(self.udp, "--udp")


class SteamVRUdpReader:
    """Reads the streamer's packets from a bound UDP socket.

    Args:
        cfg: The bridge's configuration.
    """

    kind = "steamvr-udp"

    def __init__(self, cfg: SteamVRUdpCfg) -> None:
        self.cfg = cfg
        self.device = cfg.udp
        self._sock: socket.socket | None = None
        self.bad_packets = 0
        self.last_error: str | None = None
        self.unmapped: set[str] = set()  # roles are fixed: nothing is ever unmapped

    def open(self) -> None:
        """Bind the socket.

        Raises:
            BridgeError: the address does not resolve or cannot be bound (in use, not local).
        """
        address = resolve_ipv4(*parse_host_port(self.cfg.udp, "--udp"), "--udp")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        try:
            sock.bind(address)
        except OSError as exc:
            sock.close()
            raise BridgeError(f"--udp {self.cfg.udp}: cannot receive there ({exc.strerror or exc}"
                              "): another program holds the port, or the address is not one "
                              "of this machine's") from None
        self._sock = sock

    def describe(self) -> str:
        return f"UDP {self.device}"

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    def read(self, timeout_s: float) -> list[DeviceSample]:
        """The packets that arrived within timeout_s (waits for the first, then drains)."""
        sock = self._sock
        assert sock is not None
        samples: list[DeviceSample] = []
        sock.settimeout(max(timeout_s, 0.0))
        while True:
            try:
                data = sock.recv(MAX_PACKET_BYTES + 1)
            except (TimeoutError, BlockingIOError):
                return samples
            receive_ns = time.monotonic_ns()
            sock.settimeout(0.0)
            try:
                packet = parse_packet(data)
            except SteamVRFormatError as exc:
                self.bad_packets += 1
                self.last_error = str(exc)
                continue
            bodies, untracked = steamvr_bodies(packet.poses)
            # The streamer sends no capture time: the arrival is the best stamp there is.
            samples.append(DeviceSample(frame_number=packet.frame_id, style="steamvr",
                                        basis="steamvr", bodies=bodies, untracked=untracked,
                                        receive_ns=receive_ns,
                                        extra={"buttons": packet.buttons}))
