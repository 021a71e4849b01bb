"""Reading episodes back: metadata, the tick table batch by batch, arrays reshaped.

Reading never writes: an open episode (being recorded, or left by a crash and not recovered
yet) reads up to its last complete batch. An episode recorded before a nullable column existed
(the task scene's `objects`, `scene`, `scene_success`, `scene_count`) reads it as null.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.ipc as ipc

from recordings.errors import EpisodeNotFoundError, RecordingError
from recordings.schema import COLUMNS, OBJECT_STATE_SIZE, column_shape
from recordings.storage import (
    EPISODE_FILE,
    EVENTS_FILE,
    MANIFEST_FILE,
    RAW_FILE,
    TICKS_FILE,
    episode_dirs,
    read_json,
)

__all__ = ["EpisodeReader", "count_ticks_and_times", "iter_tick_batches", "open_episode"]

_KINDS = {c.name: c for c in COLUMNS}


def _absent(schema: pa.Schema, columns: list[str]) -> set[str]:
    """The nullable tick columns among `columns` that a file written before they existed lacks
    (read as null); a missing column that is not one of them is left to `select()` to name."""
    return {c for c in columns if schema.get_field_index(c) == -1
            and c in _KINDS and _KINDS[c].nullable}


def _with_nulls(batch: pa.RecordBatch, columns: list[str], absent: set[str]) -> pa.RecordBatch:
    if not absent:
        return batch.select(columns)
    n = batch.num_rows
    return pa.RecordBatch.from_arrays(
        [pa.nulls(n) if c in absent else batch.column(c) for c in columns], names=columns)


def iter_tick_batches(path: Path, columns: list[str] | None = None
                      ) -> Iterator[pa.RecordBatch]:
    """The record batches of a ticks file, streaming, up to the last complete one; with
    `columns`, only those (in that order), and only their buffers are read and decompressed. A
    nullable column the file lacks (an older episode) comes as a null column (type null)."""
    if not path.is_file() or path.stat().st_size == 0:
        return
    absent: set[str] = set()
    with pa.memory_map(str(path)) as source:
        try:
            reader = ipc.open_stream(source)
            if columns is not None:
                absent = _absent(reader.schema, columns)
                fields = [reader.schema.get_field_index(c) for c in columns if c not in absent]
                if -1 not in fields and fields:  # else select() below names the missing column
                    source.seek(0)
                    reader = ipc.open_stream(source, options=ipc.IpcReadOptions(
                        included_fields=sorted(set(fields))))
        except (pa.ArrowInvalid, OSError, EOFError):
            return
        while True:
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                return
            except (pa.ArrowInvalid, OSError, EOFError):
                return  # a truncated last batch: what a crash leaves
            yield _with_nulls(batch, columns, absent) if columns is not None else batch


def count_ticks_and_times(path: Path) -> tuple[int, float | None, float | None]:
    """(rows, first time_s, last time_s) of a ticks file."""
    rows, first, last = 0, None, None
    for batch in iter_tick_batches(path, ["time_s"]):
        if batch.num_rows:
            t = batch.column(0)
            first = t[0].as_py() if first is None else first
            last = t[batch.num_rows - 1].as_py()
            rows += batch.num_rows
    return rows, first, last


def _objects_to_numpy(array: pa.Array, num_objects: int | None) -> np.ndarray:
    """The `objects` column as (rows, objects, 13), NaN where null; `num_objects` None takes the
    count from the first row that has objects (0 if none has)."""
    n = len(array)
    if pa.types.is_null(array.type):
        return np.full((n, num_objects or 0, OBJECT_STATE_SIZE), np.nan)
    valid = ~np.asarray(array.is_null(), bool)
    lengths = np.asarray(pc.fill_null(pc.list_value_length(array), 0), np.int64)
    if num_objects is None:
        num_objects = int(lengths[valid][0]) // OBJECT_STATE_SIZE if valid.any() else 0
    size = num_objects * OBJECT_STATE_SIZE
    wrong = valid & (lengths != size)
    if wrong.any():
        i = int(np.argmax(wrong))
        raise RecordingError(f"objects: row {i} has {lengths[i]} values, not {num_objects} "
                             f"objects × {OBJECT_STATE_SIZE} (did the scene change mid-episode?)")
    out = np.full((n, size), np.nan)
    out[valid] = array.flatten().to_numpy(zero_copy_only=False).reshape(-1, size)
    return out.reshape(n, num_objects, OBJECT_STATE_SIZE)


def column_to_numpy(array: pa.Array, name: str, num_joints: int,
                    num_objects: int | None = None) -> np.ndarray:
    """A tick-table column as numpy: vectors reshaped to (rows, *shape) with NaN where null,
    nullable ints with -1 where null, strings as an object array (None where null), `objects`
    as (rows, num_objects, 13) with NaN where null, the observation as an object array of
    (size,) arrays (None where null). A null column (an older episode lacks it) reads the same
    as all nulls.

    Raises:
        RecordingError: an `objects` row whose length is not `num_objects` × 13.
    """
    column = _KINDS.get(name)
    kind = column.kind if column else None
    if name == "objects":
        return _objects_to_numpy(array, num_objects)
    if pa.types.is_null(array.type):
        return _null_column(column, len(array), num_joints)
    if kind == "vector":
        shape = column_shape(column, num_joints)
        size = array.type.list_size
        values = array.values.slice(array.offset * size, len(array) * size)
        flat = values.to_numpy(zero_copy_only=False).reshape(len(array), size).copy()
        if array.null_count:
            flat[np.asarray(array.is_null())] = np.nan
        return flat.reshape(len(array), *shape)
    if kind == "int64":
        # fill_null costs a compute kernel call per batch; most int columns have no nulls.
        return (pc.fill_null(array, -1) if array.null_count else array).to_numpy()
    if kind == "list":
        out = np.empty(len(array), dtype=object)
        for i, v in enumerate(array.to_pylist()):
            out[i] = None if v is None else np.asarray(v, float)
        return out
    return array.to_numpy(zero_copy_only=False)


def _null_column(column, rows: int, num_joints: int) -> np.ndarray:
    """What `column_to_numpy` gives for a column of `rows` nulls."""
    kind = column.kind if column else None
    if kind == "vector":
        return np.full((rows, *column_shape(column, num_joints)), np.nan)
    if kind == "int64":
        return np.full(rows, -1, np.int64)
    if kind == "float64":
        return np.full(rows, np.nan)
    return np.full(rows, None, dtype=object)


def _arrays(batches: list[pa.RecordBatch], columns: list[str], num_joints: int,
            num_objects: int | None = None) -> dict[str, np.ndarray]:
    def joined(name: str) -> pa.Array:
        if len(batches) == 1:
            return batches[0].column(name)
        return pa.concat_arrays([b.column(name) for b in batches])

    return {name: column_to_numpy(joined(name), name, num_joints, num_objects)
            for name in columns}


class EpisodeReader:
    """One episode folder.

    Args:
        folder: The episode's folder.

    Attributes:
        info: episode.json (task, calibration, meta, joint names, columns).
        manifest: manifest.json, or None while open (recording, or not recovered).
    """

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        info = read_json(self.folder / EPISODE_FILE)
        if info is None:
            raise EpisodeNotFoundError(f"{self.folder} is not an episode (no readable "
                                       f"{EPISODE_FILE})")
        self.info = info
        self.manifest = read_json(self.folder / MANIFEST_FILE)

    @property
    def id(self) -> str:
        return self.folder.name

    @property
    def status(self) -> str:
        return self.manifest["status"] if self.manifest else "open"

    @property
    def task(self) -> str:
        return self.info.get("task", "")

    @property
    def meta(self) -> dict:
        return self.info.get("meta") or {}

    @property
    def joint_names(self) -> list[str]:
        return list(self.info["joint_names"])

    @property
    def calibration(self) -> dict | None:
        return self.info.get("calibration")

    @property
    def scene(self) -> str:
        """The task scene the episode started in ("none" when its meta names none: older)."""
        return str(self.meta.get("scene") or "none")

    @property
    def scene_objects(self) -> list[str]:
        """Body names of the scene's movable objects, the rows of the `objects` column."""
        return [str(o) for o in self.meta.get("scene_objects") or []]

    @property
    def policy_hz(self) -> float:
        return float(self.meta["policy_hz"])

    @property
    def num_ticks(self) -> int:
        if self.manifest is not None:
            return int(self.manifest["ticks"])
        return count_ticks_and_times(self.folder / TICKS_FILE)[0]

    @property
    def raw_path(self) -> Path:
        return self.folder / RAW_FILE

    def batches(self, columns: list[str] | None = None) -> Iterator[pa.RecordBatch]:
        return iter_tick_batches(self.folder / TICKS_FILE, columns)

    def iter_arrays(self, columns: list[str], min_rows: int = 0
                    ) -> Iterator[dict[str, np.ndarray]]:
        """{column: numpy array} (see `column_to_numpy`) per record batch, or per run of
        consecutive batches holding at least `min_rows` rows (fewer, larger pieces: the
        per-piece cost of a reader's numpy work is paid less often; the last may be shorter).
        `objects` has `len(scene_objects)` rows per tick (taken from the data where the meta
        does not say)."""
        n = len(self.joint_names)
        objects = len(self.scene_objects) if "scene_objects" in self.meta else None
        pending: list[pa.RecordBatch] = []
        rows = 0
        for batch in self.batches(columns):
            pending.append(batch)
            rows += batch.num_rows
            if rows >= min_rows:
                yield _arrays(pending, columns, n, objects)
                pending, rows = [], 0
        if pending:
            yield _arrays(pending, columns, n, objects)

    def arrays(self, columns: list[str]) -> dict[str, np.ndarray]:
        """Whole columns (loads them entirely: for tests, reports and short episodes)."""
        parts = list(self.iter_arrays(columns))
        if not parts:
            raise RecordingError(f"episode {self.id} has no ticks")
        return {c: np.concatenate([p[c] for p in parts]) for c in columns}

    def events(self) -> list[dict]:
        path = self.folder / EVENTS_FILE
        if not path.is_file():
            return []
        out = []
        for line in path.read_bytes().splitlines(keepends=True):
            if line.endswith(b"\n"):
                try:
                    out.append(json.loads(line))
                except ValueError:
                    break
        return out


def open_episode(root: str | Path, episode: str) -> EpisodeReader:
    """An episode by id under ROOT (or by folder path)."""
    path = Path(episode)
    if (path / EPISODE_FILE).is_file():
        return EpisodeReader(path)
    folder = Path(root) / "episodes" / episode
    if not folder.is_dir():
        known = ", ".join(p.name for p in episode_dirs(Path(root))) or "none"
        raise EpisodeNotFoundError(f"no episode {episode!r} under {root} (known: {known})")
    return EpisodeReader(folder)
