"""Zenoh session configuration and the key expressions of the console.

Keys (all under KEY_PREFIX):
    extremcontrol/g1/input/<source>   pose messages of one source (wire format v1)
    extremcontrol/g1/state            robot state and mapped targets (published by the loop)

The default session is a peer that listens on tcp/127.0.0.1:7447 with multicast scouting off:
on loopback-only machines scouting finds nobody, and explicit endpoints connect at once.
Publishers connect to the server's listen endpoint instead (`ZenohCfg.publisher`). A user's zenoh
JSON5 file (`config_file`) replaces these defaults, for router mode or remote peers.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass, field

__all__ = [
    "DEFAULT_ENDPOINT",
    "INPUT_KEY_EXPR",
    "KEY_PREFIX",
    "STATE_KEY",
    "ZenohCfg",
    "free_tcp_endpoint",
    "input_key",
    "source_of_key",
]

KEY_PREFIX = "extremcontrol/g1"
INPUT_KEY_EXPR = f"{KEY_PREFIX}/input/*"
STATE_KEY = f"{KEY_PREFIX}/state"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_MODES = ("peer", "client", "router")


def free_tcp_endpoint() -> str:
    """A loopback TCP endpoint on a port that was free a moment ago (for tests and benchmarks)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def input_key(source: str) -> str:
    """The key a source publishes its pose messages on."""
    return f"{KEY_PREFIX}/input/{source}"


def source_of_key(key: str) -> str:
    """The source id that an input key names (its last chunk)."""
    return key.rsplit("/", 1)[-1]


@dataclass(kw_only=True)
class ZenohCfg:
    """Attributes:
    mode: "peer", "client" or "router".
    listen: Endpoints to listen on, e.g. "tcp/127.0.0.1:7447".
    connect: Endpoints to connect to (a server's listen endpoint, or a router).
    config_file: A zenoh JSON5 configuration file; when given it replaces everything above.
    multicast_scouting: Leave off on loopback-only machines.
    """

    mode: str = "peer"
    listen: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    connect: list[str] = field(default_factory=list)
    config_file: str | None = None
    multicast_scouting: bool = False

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ValueError(f"zenoh mode {self.mode!r}; choose one of {', '.join(_MODES)}")
        for endpoint in [*self.listen, *self.connect]:
            if not isinstance(endpoint, str) or "/" not in endpoint:
                raise ValueError(f"zenoh endpoint {endpoint!r} must look like "
                                 "tcp/127.0.0.1:7447")

    @classmethod
    def publisher(cls, connect: str | list[str] = DEFAULT_ENDPOINT) -> ZenohCfg:
        """A peer that listens nowhere and connects to the server's endpoint(s)."""
        return cls(listen=[], connect=[connect] if isinstance(connect, str) else list(connect))

    def to_config(self):
        """The `zenoh.Config` this describes."""
        import zenoh

        if self.config_file is not None:
            if not os.path.isfile(self.config_file):
                raise FileNotFoundError(f"zenoh config file {self.config_file} does not exist")
            try:
                return zenoh.Config.from_file(self.config_file)
            except zenoh.ZError as exc:
                raise ValueError(f"zenoh config file {self.config_file}: {exc}") from None
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        if self.mode != "client":
            config.insert_json5("listen/endpoints", json.dumps(self.listen))
        config.insert_json5("connect/endpoints", json.dumps(self.connect))
        config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        return config

    def open(self):
        """Open a `zenoh.Session`; a port in use or a bad endpoint raises ValueError."""
        import zenoh

        config = self.to_config()
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            where = self.config_file or f"listen {self.listen}, connect {self.connect}"
            raise ValueError(f"cannot open a zenoh session ({where}): {exc}") from None
