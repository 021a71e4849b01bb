"""The LeRobot dataset v3.0 layout: feature schema, paths, and the frames of a tick batch.

    meta/info.json                                   schema, fps, counts, path templates
    meta/stats.json                                  per feature: min/max/mean/std/count/q01..q99
    meta/tasks.parquet                               task text (index) -> task_index
    meta/episodes/chunk-000/file-000.parquet         one row per episode: ranges, tasks, stats
    data/chunk-{chunk:03d}/file-{file:03d}.parquet   the frames, many episodes per file
    videos/{key}/chunk-{chunk:03d}/file-{file:03d}.mp4   (with --video) one file per episode

Features (float32 unless said):
    observation.state          q (J), q̇ (J), pelvis position (3), quaternion (w, x, y, z),
                               linear velocity (3, world), angular velocity (3, pelvis frame)
    action                     joint targets q_t (J) [rad]
    observation.link_targets   the six mapped link targets, per link x, y, z, qw, qx, qy, qz;
                               where a tick had none (not running) the robot's own link poses
    observation.targets_valid  1 where the tick had mapped targets, else 0
    observation.latency_ms     per-stage durations of the tick [ms], 0 where a stage did not run
    timestamp, frame_index, episode_index, index, task_index   (LeRobot's own columns)
    observation.images.render  (with --video) the robot rendered from the recorded states
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from controller.links import LINK_NAMES
from server.loop.timing import STAGES

__all__ = ["CODEBASE_VERSION", "VIDEO_KEY", "build_features", "frames_from_arrays"]

CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "unitree_g1"
VIDEO_KEY = "observation.images.render"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
TICK_COLUMNS = ["q", "qd", "link_positions", "link_quats", "pelvis_linear_velocity",
                "pelvis_angular_velocity", "action", "target_positions", "target_quats",
                *(f"stage_ms.{s}" for s in STAGES)]
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


def state_names(joint_names: list[str]) -> list[str]:
    pelvis = [f"pelvis.{a}" for a in ("x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz",
                                     "wx", "wy", "wz")]
    return [f"{n}.pos" for n in joint_names] + [f"{n}.vel" for n in joint_names] + pelvis


def link_target_names() -> list[str]:
    return [f"{link}.{a}" for link in LINK_NAMES for a in ("x", "y", "z", "qw", "qx", "qy", "qz")]


def build_features(joint_names: list[str], video: tuple[int, int] | None = None) -> dict:
    """The `features` of info.json; `video` is (height, width) of the rendered video."""
    vector = {
        "observation.state": state_names(joint_names),
        "action": [f"{n}.pos" for n in joint_names],
        "observation.link_targets": link_target_names(),
        "observation.latency_ms": list(STAGES),
    }
    features = {key: {"dtype": "float32", "shape": [len(names)], "names": names}
                for key, names in vector.items()}
    features["observation.targets_valid"] = {"dtype": "float32", "shape": [1],
                                             "names": ["targets_valid"]}
    if video is not None:
        height, width = video
        features[VIDEO_KEY] = {"dtype": "video", "shape": [height, width, 3],
                               "names": ["height", "width", "channels"], "info": None}
    return {**features, **DEFAULT_FEATURES}


def arrow_schema(features: dict) -> pa.Schema:
    """Parquet columns of the data files (what HF `datasets` makes of the features)."""
    fields = []
    for key, ft in features.items():
        if ft["dtype"] == "video":
            continue
        dtype = pa.float32() if ft["dtype"] == "float32" else pa.int64()
        if ft["shape"] != [1]:
            dtype = pa.list_(dtype, ft["shape"][0])
        fields.append(pa.field(key, dtype))
    return pa.schema(fields)


def frames_from_arrays(a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The vector features of a batch of ticks (numpy from `EpisodeReader.iter_arrays`)."""
    n = len(a["q"])
    state = np.concatenate([a["q"], a["qd"], a["link_positions"][:, 0], a["link_quats"][:, 0],
                            a["pelvis_linear_velocity"], a["pelvis_angular_velocity"]], axis=1)
    valid = ~np.isnan(a["target_positions"]).any(axis=(1, 2))
    own = np.concatenate([a["link_positions"], a["link_quats"]], axis=2)
    targets = np.concatenate([a["target_positions"], a["target_quats"]], axis=2)
    targets = np.where(valid[:, None, None], targets, own).reshape(n, -1)
    latency = np.nan_to_num(np.stack([a[f"stage_ms.{s}"] for s in STAGES], axis=1), nan=0.0)
    return {"observation.state": state.astype(np.float32),
            "action": a["action"].astype(np.float32),
            "observation.link_targets": targets.astype(np.float32),
            "observation.latency_ms": latency.astype(np.float32),
            "observation.targets_valid": valid.astype(np.float32)}


def next_file(chunk: int, file: int, chunks_size: int) -> tuple[int, int]:
    """LeRobot's file numbering: files 0..chunks_size-1 in a chunk, then the next chunk."""
    return (chunk + 1, 0) if file == chunks_size - 1 else (chunk, file + 1)


def to_arrow(columns: dict[str, np.ndarray], schema: pa.Schema) -> pa.Table:
    arrays = []
    for field in schema:
        values = columns[field.name]
        if pa.types.is_fixed_size_list(field.type):
            arrays.append(pa.FixedSizeListArray.from_arrays(
                pa.array(values.reshape(-1), field.type.value_type), field.type.list_size))
        else:
            arrays.append(pa.array(values.reshape(-1), field.type))
    return pa.Table.from_arrays(arrays, schema=schema)
