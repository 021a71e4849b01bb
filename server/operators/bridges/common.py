"""What every bridge shares: its configuration, its error, the sample a device reader hands over,
and the parsing of HOST:PORT."""

from __future__ import annotations

import socket
from dataclasses import dataclass, field

from server.errors import ServerError
from server.io.wire import SOURCE_PATTERN
from server.io.zenoh_config import DEFAULT_ENDPOINT, ZenohCfg

__all__ = ["BridgeCfg", "BridgeError", "DeviceSample", "parse_host_port", "resolve_ipv4"]


class BridgeError(ServerError):
    """A bridge cannot start or run (bad address, unreachable device, bad body map); the
    message says what to fix."""


@dataclass(kw_only=True)
class BridgeCfg:
    """Where a bridge publishes (zenoh) and how it reports.

    Attributes:
        source: Source id: the key is extremcontrol/g1/input/<source>.
        connect: zenoh endpoints to connect to (the server's listen endpoint, or a router).
        listen: zenoh endpoints to listen on (none by default).
        zenoh_config: A zenoh JSON5 file replacing connect/listen.
        wait_s: Wait this long for the server's subscriber before reading the device, in [s].
        status_interval_s: Seconds between status lines.
        quiet: No status lines, the final summary only.
    """

    source: str = "mocap"
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    listen: list[str] = field(default_factory=list)
    zenoh_config: str | None = None
    wait_s: float = 5.0
    status_interval_s: float = 1.0
    quiet: bool = False

    def __post_init__(self) -> None:
        if not SOURCE_PATTERN.fullmatch(self.source):
            raise ValueError(f"source id {self.source!r} must match "
                             "[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
        if not self.wait_s >= 0:
            raise ValueError(f"wait_s must be >= 0, got {self.wait_s}")
        if not self.status_interval_s > 0:
            raise ValueError(f"status_interval_s must be positive, got {self.status_interval_s}")
        self.zenoh_cfg()  # endpoints checked now, before any device is touched

    def zenoh_cfg(self) -> ZenohCfg:
        return ZenohCfg(listen=list(self.listen), connect=list(self.connect),
                        config_file=self.zenoh_config)


@dataclass(frozen=True)
class DeviceSample:
    """One device frame, ready to publish.

    Attributes:
        frame_number: The device's frame counter (gaps are dropped frames), or None.
        style: Wire style, "optitrack" or "steamvr".
        basis: The wire basis the bodies are written in (a preset name).
        bodies: Wire-format body objects (docs/wire-format.md), untracked ones with
            "tracked": false.
        untracked: Names (or roles) of the bodies feeding a link that are untracked this frame.
        receive_ns: `time.monotonic_ns()` when the datagram arrived.
        device_latency_ns: Latency inside the device before sending (exposure to transmit) when
            the device reports it, else 0, in [ns].
        extra: Further top-level message fields (ignored by the server).
    """

    frame_number: int | None
    style: str
    basis: str
    bodies: list[dict]
    untracked: tuple[str, ...]
    receive_ns: int
    device_latency_ns: int = 0
    extra: dict = field(default_factory=dict)


def parse_host_port(text: str, what: str) -> tuple[str, int]:
    """("host", port) from "HOST:PORT" ("[v6]:PORT" allowed).

    Raises:
        ValueError: no port, a port outside 1..65535, an empty host; the message names `what`.
    """
    host, sep, port_text = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise ValueError(f"{what} {text!r} must be HOST:PORT with a port in 1..65535, "
                         "for example 127.0.0.1:1510")
    return host, int(port_text)


def resolve_ipv4(host: str, port: int, what: str) -> tuple[str, int]:
    """The IPv4 socket address of host:port.

    Raises:
        BridgeError: the name does not resolve to an IPv4 address.
    """
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise BridgeError(f"{what} {host}:{port}: cannot resolve {host!r} ({exc})") from None
    address = infos[0][4]
    return str(address[0]), int(address[1])
