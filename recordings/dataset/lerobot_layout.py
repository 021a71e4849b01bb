"""The LeRobot dataset v3.0 layout: feature schema, paths, and the parquet columns.

    meta/info.json                                   schema, fps, counts, path templates
    meta/stats.json                                  per feature: min/max/mean/std/count/q01..q99
    meta/tasks.parquet                               task text (index) -> task_index
    meta/episodes/chunk-000/file-000.parquet         one row per episode: ranges, tasks, stats,
                                                     recording/* (policy, gains, tuning, gaps...)
    meta/extremcontrol.json                          the same per episode, with the calibration,
                                                     events and joint names (`EXPORT_META_FILE`)
    data/chunk-{chunk:03d}/file-{file:03d}.parquet   the frames, many episodes per file
    videos/{key}/chunk-{chunk:03d}/file-{file:03d}.mp4   (with --video) one file per episode

Features, float32 (J joints; "model" naming `<joint>.pos`/`.vel` in model order, "lerobot_g1"
naming `kLeftHipPitch.q`/`.dq` in LeRobot's G1 motor order):
    observation.state               model: q (J), q̇ (J), pelvis position (3), quaternion
                                    (w, x, y, z), linear velocity (3, world), angular velocity
                                    (3, pelvis frame); lerobot_g1: q (29) only, as LeRobot's G1
    observation.environment_state   the operator's command: six mapped link targets (x, y, z,
                                    qw, qx, qy, qz each; the robot's own link poses where the tick
                                    had none), then their velocities (vx, vy, vz, wx, wy, wz each,
                                    world frame, backward differences over the true tick spacing)
    action                          joint targets q_t (J) [rad]
    complementary_info.target_velocity   feedforward velocity q̇_t (J) [rad/s]
    complementary_info.latency_ms        stage durations of the tick [ms], 0 where one did not run
    complementary_info.flags             targets_valid, new_frame, ticks_missing_before
    complementary_info.joint_velocity    (lerobot_g1 only) q̇ (29) [rad/s]
    complementary_info.pelvis            (lerobot_g1 only) the 13 pelvis values of the model state
    observation.objects_state       (scenes with objects only) per object (`scene/objects`
                                    order): x, y, z [m], qw, qx, qy, qz, vx, vy, vz (world)
                                    [m/s], wx, wy, wz (body frame) [rad/s]
    complementary_info.scene        (scenes with objects only) success (0/1), count
    timestamp, frame_index, episode_index, index, task_index   (LeRobot's own columns)
    observation.images.render       (with --video) the robot and the objects rendered from the
                                    recorded states, a third-person view following the pelvis
    observation.images.head         (with --video) the same seen from the head camera (the
                                    D435i's mount, sim/head_camera.py), 256 x 144

LeRobot feeds `observation.*` to policies (`observation.environment_state` as the environment
state ACT and Diffusion take) and `action` as the target; it carries `complementary_info.*`
without feeding it to any policy. LeRobot loads a feature of shape [1] as a scalar, so every
feature here but LeRobot's own index columns is a vector of the declared length.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from controller.links import LINK_NAMES
from recordings.dataset.g1_names import LEROBOT_G1_MOTORS
from server.loop.timing import STAGES

__all__ = ["CODEBASE_VERSION", "HEAD_VIDEO_KEY", "JOINT_NAMINGS", "OBJECTS_KEY", "SCENE_KEY",
           "VIDEO_KEY", "build_features", "to_arrow"]

CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "unitree_g1"
VIDEO_KEY = "observation.images.render"
HEAD_VIDEO_KEY = "observation.images.head"
OBJECTS_KEY = "observation.objects_state"
SCENE_KEY = "complementary_info.scene"
OBJECT_AXES = ("x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz")
"""Names of an object's 13 values, the order of the tick table's `objects` rows."""
SCENE_NAMES = ["success", "count"]
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EXPORT_META_FILE = "meta/extremcontrol.json"
JOINT_NAMINGS = ("model", "lerobot_g1")
FLAG_NAMES = ["targets_valid", "new_frame", "ticks_missing_before"]
PELVIS_NAMES = [f"pelvis.{a}" for a in ("x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz",
                                        "wx", "wy", "wz")]
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


def environment_state_names() -> list[str]:
    """Names of `observation.environment_state`: 42 pose values, then 36 velocity values."""
    pose = [f"{link}.{a}" for link in LINK_NAMES for a in ("x", "y", "z", "qw", "qx", "qy", "qz")]
    velocity = [f"{link}.{a}" for link in LINK_NAMES
                for a in ("vx", "vy", "vz", "wx", "wy", "wz")]
    return pose + velocity


def objects_state_names(objects: list[str]) -> list[str]:
    """Names of `observation.objects_state`: `<body>.x` ... `<body>.wz` per object."""
    return [f"{body}.{a}" for body in objects for a in OBJECT_AXES]


def feature_names(joint_names: list[str], joint_naming: str = "model",
                  objects: list[str] | None = None) -> dict[str, list[str]]:
    """Names of every vector feature, by key (the joints in the export's order); `objects`:
    the scene's movable bodies (none: no object features)."""
    if joint_naming == "lerobot_g1":
        joints = list(LEROBOT_G1_MOTORS)
        names = {"observation.state": [f"{m}.q" for m in joints],
                 "action": [f"{m}.q" for m in joints],
                 "complementary_info.target_velocity": [f"{m}.dq" for m in joints],
                 "complementary_info.joint_velocity": [f"{m}.dq" for m in joints],
                 "complementary_info.pelvis": list(PELVIS_NAMES)}
    else:
        names = {"observation.state": [f"{n}.pos" for n in joint_names]
                 + [f"{n}.vel" for n in joint_names] + PELVIS_NAMES,
                 "action": [f"{n}.pos" for n in joint_names],
                 "complementary_info.target_velocity": [f"{n}.vel" for n in joint_names]}
    names["observation.environment_state"] = environment_state_names()
    names["complementary_info.latency_ms"] = list(STAGES)
    names["complementary_info.flags"] = list(FLAG_NAMES)
    if objects:
        names[OBJECTS_KEY] = objects_state_names(objects)
        names[SCENE_KEY] = list(SCENE_NAMES)
    return names


def build_features(joint_names: list[str], video: tuple[int, int] | None = None,
                   joint_naming: str = "model", objects: list[str] | None = None,
                   head: tuple[int, int] | None = None) -> dict:
    """The `features` of info.json; `video` is (height, width) of the rendered third-person
    video, `head` that of the head camera's (None: no such video); `objects` the scene's
    movable bodies."""
    features = {key: {"dtype": "float32", "shape": [len(names)], "names": names}
                for key, names in feature_names(joint_names, joint_naming, objects).items()}
    for key, size in ((VIDEO_KEY, video), (HEAD_VIDEO_KEY, head)):
        if size is not None:
            height, width = size
            features[key] = {"dtype": "video", "shape": [height, width, 3],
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
