"""server: the real-time loop, zenoh ingestion and publishing, the wire format, stream health,
operator sources, the control API, the command line and headless runs.

Re-exported here: the input side (wire format v1, ingestion, sources, replay files).
"""

import os

# Offscreen rendering (the console's calibration picture, video export) on a machine without a
# display: EGL unless the user chose otherwise. MuJoCo reads this when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

from server.bases import BASIS_PRESETS, BasisError, basis_matrix
from server.bodymap import (
    DEFAULT_OPTITRACK_MAP,
    DEFAULT_STEAMVR_MAP,
    BodyMap,
    default_body_map,
    load_body_map,
)
from server.frames import PoseFrame
from server.health import StreamHealth
from server.ingest import REJECTION_CAUSES, FrameStore, ZenohIngest
from server.replay import ReplayWriter, read_replay, read_replay_header
from server.sources import ReplayStream, SyntheticStream, ZenohPublisherThread
from server.wire import WIRE_VERSION, WireError, WireFrame, decode, encode
from server.zenoh_cfg import INPUT_KEY_EXPR, KEY_PREFIX, STATE_KEY, ZenohCfg, input_key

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
    "ReplayStream",
    "ReplayWriter",
    "StreamHealth",
    "SyntheticStream",
    "WireError",
    "WireFrame",
    "ZenohCfg",
    "ZenohIngest",
    "ZenohPublisherThread",
    "basis_matrix",
    "decode",
    "default_body_map",
    "encode",
    "input_key",
    "load_body_map",
    "read_replay",
    "read_replay_header",
]
