"""The input side: wire format v1, stream bases, body maps, ingestion, stream health, zenoh
configuration and the replay file format. Nothing here knows the loop."""

from server.io.bases import BASIS_PRESETS, BasisError, basis_matrix
from server.io.body_map import (
    DEFAULT_OPTITRACK_MAP,
    DEFAULT_STEAMVR_MAP,
    BodyMap,
    default_body_map,
    load_body_map,
)
from server.io.frames import PoseFrame
from server.io.ingest import REJECTION_CAUSES, FrameStore, ZenohIngest
from server.io.replay_format import ReplayWriter, read_replay, read_replay_header
from server.io.stream_health import StreamHealth
from server.io.wire import WIRE_VERSION, WireError, WireFrame, decode, encode
from server.io.zenoh_config import INPUT_KEY_EXPR, KEY_PREFIX, STATE_KEY, ZenohCfg, input_key

__all__ = [
    "BASIS_PRESETS",
    "DEFAULT_OPTITRACK_MAP",
    "DEFAULT_STEAMVR_MAP",
    "INPUT_KEY_EXPR",
    "KEY_PREFIX",
    "REJECTION_CAUSES",
    "STATE_KEY",
    "WIRE_VERSION",
    "BasisError",
    "BodyMap",
    "FrameStore",
    "PoseFrame",
    "ReplayWriter",
    "StreamHealth",
    "WireError",
    "WireFrame",
    "ZenohCfg",
    "ZenohIngest",
    "basis_matrix",
    "decode",
    "default_body_map",
    "encode",
    "input_key",
    "load_body_map",
    "read_replay",
    "read_replay_header",
]
