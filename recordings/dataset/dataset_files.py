"""The files of a dataset being exported: the data parquet files, written as the frames come, and
the metadata written at the end (episodes table, tasks, stats, info.json last), then the move
of the finished folder into place. Paths and features are in `recordings.dataset.lerobot_layout`.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.parquet as pq

from recordings.dataset.episode_meta import EPISODE_COLUMNS
from recordings.dataset.lerobot_layout import (
    CODEBASE_VERSION,
    DATA_PATH,
    EPISODES_PATH,
    ROBOT_TYPE,
    VIDEO_PATH,
    next_file,
)
from recordings.dataset.stats import aggregate_stats

if TYPE_CHECKING:
    from recordings.dataset.export_lerobot import ExportCfg

__all__ = ["DataFiles", "move_into_place", "write_meta"]


class DataFiles:
    """data/chunk-*/file-*.parquet, a new file at an episode boundary past the size limit
    (`cfg.data_files_size_in_mb`)."""

    def __init__(self, out: Path, schema: pa.Schema, cfg: ExportCfg):
        self.out, self.schema, self.cfg = out, schema, cfg
        self.chunk, self.file = 0, 0
        self.writer: pq.ParquetWriter | None = None
        self.path: Path | None = None

    def begin_episode(self) -> tuple[int, int]:
        if self.writer is not None and self.path.stat().st_size > (
                self.cfg.data_files_size_in_mb * 2**20):
            self.writer.close()
            self.writer = None
            self.chunk, self.file = next_file(self.chunk, self.file, self.cfg.chunks_size)
        if self.writer is None:
            self.path = self.out / DATA_PATH.format(chunk_index=self.chunk, file_index=self.file)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = pq.ParquetWriter(self.path, self.schema, compression="snappy")
        return self.chunk, self.file

    def write(self, table: pa.Table) -> None:
        self.writer.write_table(table)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _episodes_schema(rows: list[dict]) -> pa.Schema:
    """The episodes table's columns: LeRobot's (types inferred) and ours (`EPISODE_COLUMNS`)."""
    inferred = pa.Table.from_pylist([{k: v for k, v in r.items() if k not in EPISODE_COLUMNS}
                                     for r in rows]).schema
    fields = {f.name: f for f in inferred}
    fields |= {name: pa.field(name, dtype) for name, dtype in EPISODE_COLUMNS.items()}
    return pa.schema([fields[k] for k in rows[0]])


def write_meta(tmp: Path, features, fps, tasks, rows, stats, frames, cfg) -> None:
    """meta/: the episodes table (`rows`), tasks.parquet, stats.json (`stats` of the episodes
    combined) and info.json, last: a dataset folder with it is complete."""
    import pandas as pd  # LeRobot reads tasks.parquet with pandas (task text as the index)

    meta = tmp / "meta"
    path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows, schema=_episodes_schema(rows)), path)
    frame = pd.DataFrame({"task_index": list(tasks.values())},
                         index=pd.Index(list(tasks), name="task"))
    frame.to_parquet(meta / "tasks.parquet")
    overall = aggregate_stats(stats)
    (meta / "stats.json").write_text(json.dumps(
        {k: {s: v.tolist() for s, v in st.items()} for k, st in sorted(overall.items())},
        indent=2))
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE, "fps": fps,
        "total_episodes": len(rows), "total_frames": frames, "total_tasks": len(tasks),
        "chunks_size": cfg.chunks_size, "data_files_size_in_mb": cfg.data_files_size_in_mb,
        "video_files_size_in_mb": 200, "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if cfg.video else None, "features": features,
        "splits": {"train": f"0:{len(rows)}"},
    }
    # info.json last: a dataset folder with it is complete.
    (meta / "info.json").write_text(json.dumps(info, indent=2))


def move_into_place(tmp: Path, out: Path) -> None:
    """Rename the finished folder `tmp` to `out` (a previous `out` is renamed away first)."""
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.rename(out, old)
        os.rename(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, out)
