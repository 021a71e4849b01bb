"""The per-tick table of an episode: its columns, and the builder that turns TickRecords into
Arrow record batches.

Every policy tick is one row. Arrays are stored flattened in fixed-size lists of float64 (row
major, so `(6, 3)` link positions are 18 values: link 0 x, y, z, link 1 x, ...); the shape of
each column is in `COLUMNS` and in the Arrow schema's metadata, and `recordings.reader` gives
them back reshaped. A column that a tick has no value for (no new operator frame, no targets
before calibration, no observation) is null.

A task scene's movable objects (sim/scenes.py) are one variable-length column, `objects`: the
(objects, 13) rows of `SceneRuntime.object_state` flattened (object 0's x, y, z, qw, qx, qy, qz,
vx, vy, vz, wx, wy, wz, then object 1's, ...), null in the empty scene; episode.json's meta
names the scene and its objects (`scene`, `scene_objects`), so a reader knows the layout.
Episodes recorded before a column existed lack it: `recordings.reader` reads a missing nullable
column as null.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from controller.links import NUM_LINKS
from server.loop.timing import STAGES

__all__ = ["COLUMNS", "Column", "TickBatchBuilder", "tick_schema"]

TICK_SCHEMA_VERSION = 2
"""2: the task scene's columns (`objects`, `scene`, `scene_success`, `scene_count`)."""


@dataclass(frozen=True)
class Column:
    """One column of the tick table.

    Attributes:
        name: Column name.
        kind: "int64", "float64", "string", "vector" (fixed-size float64 list, `shape` gives its
            unflattened shape; a leading "J" is the number of joints) or "list" (variable length
            float64: the observation, the objects).
        shape: Unflattened shape of a vector column ("J" for the joint count), or of a list
            column's rows when they have one ("O" for the scene's object count).
        nullable: Whether a tick may lack it.
        unit: Unit or meaning, for the docs.
    """

    name: str
    kind: str
    shape: tuple = ()
    nullable: bool = False
    unit: str = ""


L = NUM_LINKS
COLUMNS: tuple[Column, ...] = (
    Column("tick", "int64", unit="tick index since the loop started"),
    Column("time_s", "float64", unit="simulated time at the start of the tick [s]"),
    Column("wall_ns", "int64", unit="loop clock at the tick start [ns]"),
    Column("frame_source", "string", nullable=True, unit="source id of the tick's new frame"),
    Column("frame_seq", "int64", nullable=True, unit="its sequence number"),
    Column("frame_capture_ns", "int64", nullable=True, unit="capture stamp (source clock) [ns]"),
    Column("frame_receive_ns", "int64", nullable=True, unit="its receive time (loop clock) [ns]"),
    Column("frame_style", "string", nullable=True, unit="'optitrack' or 'steamvr'"),
    Column("frame_positions", "vector", (L, 3), True, "operator links as received, our frame [m]"),
    Column("frame_quats", "vector", (L, 4), True, "operator links as received (w, x, y, z)"),
    Column("target_positions", "vector", (L, 3), True, "mapped link targets [m]"),
    Column("target_quats", "vector", (L, 4), True, "mapped link targets (w, x, y, z)"),
    Column("observation", "list", (), True, "the policy's observation, flattened"),
    Column("action", "vector", ("J",), False, "joint targets q_t installed [rad]"),
    Column("target_velocity", "vector", ("J",), False, "feedforward velocity q̇_t [rad/s]"),
    Column("q", "vector", ("J",), False, "joint angles at the tick start [rad]"),
    Column("qd", "vector", ("J",), False, "joint velocities at the tick start [rad/s]"),
    Column("torque", "vector", ("J",), False, "torque of the tick's last physics step [N m]"),
    Column("kp", "vector", ("J",), False, "stiffness in force [N m/rad]"),
    Column("kd", "vector", ("J",), False, "damping in force [N m s/rad]"),
    Column("eta", "vector", ("J",), False, "feedforward ratio in force"),
    Column("link_positions", "vector", (L, 3), False, "robot links at the tick start [m]"),
    Column("link_quats", "vector", (L, 4), False, "robot links at the tick start (w, x, y, z)"),
    Column("pelvis_linear_velocity", "vector", (3,), False, "world frame [m/s]"),
    Column("pelvis_angular_velocity", "vector", (3,), False, "pelvis frame [rad/s]"),
    Column("foot_forces", "vector", (2,), True, "vertical contact force, left/right foot [N]"),
    *(Column(f"stage_ms.{s}", "float64", unit=f"duration of stage {s} [ms], NaN if it did not "
             "run") for s in STAGES),
    Column("errors", "vector", (3, L), True, "rows E_pos, E_l_pos, E_l_rot per link [m, m, rad]"),
    Column("safety", "string", unit="'waiting', 'running', 'hold' or 'damped'"),
    Column("objects", "list", ("O", 13), True, "the scene's movable objects at the tick start, "
           "per object x, y, z [m], qw, qx, qy, qz, vx, vy, vz (world) [m/s], wx, wy, wz (body "
           "frame) [rad/s]"),
    Column("scene", "string", nullable=True, unit="the task scene's name; null in 'none'"),
    Column("scene_success", "int64", nullable=True, unit="1 once the task succeeded since the "
           "scene's last reset, else 0"),
    Column("scene_count", "int64", nullable=True, unit="the scene's tally (lifts, bounces in a "
           "row, touched throws, kicks) since its last reset"),
)
OBJECT_STATE_SIZE = 13
"""Values per object in the `objects` column (as `sim.scenes.OBJECT_STATE_SIZE`)."""


def column_shape(column: Column, num_joints: int) -> tuple:
    """The column's shape with "J" replaced by `num_joints` ("O", the object count, stays)."""
    return tuple(num_joints if d == "J" else d for d in column.shape)


def tick_schema(num_joints: int) -> pa.Schema:
    """The Arrow schema of the tick table; its metadata holds every column's shape."""
    fields = []
    shapes = {}
    for c in COLUMNS:
        if c.kind == "vector":
            shape = column_shape(c, num_joints)
            shapes[c.name] = list(shape)
            dtype = pa.list_(pa.float64(), int(np.prod(shape)))
        elif c.kind == "list":
            dtype = pa.list_(pa.float64())
        else:
            dtype = {"int64": pa.int64(), "float64": pa.float64(), "string": pa.string()}[c.kind]
        fields.append(pa.field(c.name, dtype, nullable=c.nullable))
    meta = {"extremcontrol.tick_schema": json.dumps({"version": TICK_SCHEMA_VERSION,
                                                     "shapes": shapes})}
    return pa.schema(fields, metadata=meta)


class TickBatchBuilder:
    """Collects TickRecords into preallocated columns and emits them as one RecordBatch.

    Runs on the recorder's writer thread, never on the loop's.

    Args:
        num_joints: Length of the joint arrays.
        capacity: Most rows held before `batch()` must be called.
    """

    def __init__(self, num_joints: int, capacity: int = 256):
        self.num_joints = num_joints
        self.capacity = capacity
        self.schema = tick_schema(num_joints)
        self._vectors = {c.name: column_shape(c, num_joints) for c in COLUMNS
                         if c.kind == "vector"}
        self._reset()

    def _reset(self) -> None:
        n = self.capacity
        self.rows = 0
        self._vec = {name: np.full((n, int(np.prod(shape))), np.nan)
                     for name, shape in self._vectors.items()}
        self._valid = {name: np.ones(n, bool) for name in self._vectors}
        self._int = {c.name: np.zeros(n, np.int64) for c in COLUMNS if c.kind == "int64"}
        self._int_valid = {name: np.ones(n, bool) for name in self._int}
        self._float = {c.name: np.full(n, np.nan) for c in COLUMNS if c.kind == "float64"}
        self._str: dict[str, list] = {c.name: [] for c in COLUMNS if c.kind == "string"}
        self._lists: dict[str, list[np.ndarray | None]] = {c.name: [] for c in COLUMNS
                                                           if c.kind == "list"}

    def _put(self, name: str, i: int, value) -> None:
        if value is None:
            self._valid[name][i] = False
        else:
            # A scalar (one η for all joints) broadcasts; a wrong size raises here, off the loop.
            self._vec[name][i] = np.asarray(value, float).reshape(-1) if np.ndim(value) else value

    def add(self, record) -> None:
        """Append one TickRecord (server.loop.tick_record.TickRecord)."""
        i = self.rows
        if i >= self.capacity:
            raise IndexError("TickBatchBuilder is full: call batch() first")
        ints, floats, strs = self._int, self._float, self._str
        ints["tick"][i] = record.tick
        ints["wall_ns"][i] = record.wall_ns
        floats["time_s"][i] = record.time_s
        frame = record.frame
        for key in ("frame_seq", "frame_capture_ns", "frame_receive_ns"):
            if frame is None:
                self._int_valid[key][i] = False
            else:
                ints[key][i] = getattr(frame, key.removeprefix("frame_"))
        strs["frame_source"].append(None if frame is None else str(frame.source))
        strs["frame_style"].append(None if frame is None else str(frame.style))
        self._put("frame_positions", i, None if frame is None else frame.positions)
        self._put("frame_quats", i, None if frame is None else frame.quats)
        for name in ("target_positions", "target_quats", "action", "target_velocity", "q", "qd",
                     "torque", "kp", "kd", "eta", "link_positions", "link_quats",
                     "pelvis_linear_velocity", "pelvis_angular_velocity", "errors",
                     "foot_forces"):
            self._put(name, i, getattr(record, name))
        stage = record.stage_ms or {}
        for s in STAGES:
            value = stage.get(s)
            floats[f"stage_ms.{s}"][i] = np.nan if value is None else value
        for name in ("observation", "objects"):
            value = getattr(record, name, None)
            self._lists[name].append(None if value is None
                                     else np.asarray(value, float).reshape(-1))
        strs["safety"].append(str(record.safety))
        scene = getattr(record, "scene", None)
        strs["scene"].append(None if scene is None else str(scene.scene))
        for key, value in (("scene_success", None if scene is None else int(bool(scene.success))),
                           ("scene_count", None if scene is None else int(scene.count))):
            if value is None:
                self._int_valid[key][i] = False
            else:
                ints[key][i] = value
        self.rows = i + 1

    @property
    def full(self) -> bool:
        return self.rows >= self.capacity

    def batch(self) -> pa.RecordBatch | None:
        """The rows added since the last call as a RecordBatch (None if there are none)."""
        n = self.rows
        if n == 0:
            return None
        arrays = []
        for c in COLUMNS:
            if c.kind == "vector":
                valid = self._valid[c.name][:n]
                flat = self._vec[c.name][:n]
                arrays.append(pa.FixedSizeListArray.from_arrays(
                    pa.array(flat.reshape(-1)), flat.shape[1],
                    mask=None if valid.all() else pa.array(~valid)))
            elif c.kind == "int64":
                valid = self._int_valid[c.name][:n]
                arrays.append(pa.array(self._int[c.name][:n],
                                       mask=None if valid.all() else ~valid))
            elif c.kind == "float64":
                arrays.append(pa.array(self._float[c.name][:n]))
            elif c.kind == "string":
                arrays.append(pa.array(self._str[c.name], pa.string()))
            else:
                arrays.append(_list_array(self._lists[c.name]))
        batch = pa.RecordBatch.from_arrays(arrays, schema=self.schema)
        self._reset()
        return batch


def _list_array(items: list[np.ndarray | None]) -> pa.Array:
    lengths = np.array([0 if a is None else a.size for a in items], np.int32)
    offsets = np.zeros(len(items) + 1, np.int32)
    np.cumsum(lengths, out=offsets[1:])
    present = [a for a in items if a is not None]
    values = np.concatenate(present) if present else np.zeros(0)
    mask = np.array([a is None for a in items])
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(values, pa.float64()),
                                    mask=pa.array(mask) if mask.any() else None)
