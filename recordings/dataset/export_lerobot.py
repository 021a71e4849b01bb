"""Export recorded episodes as a LeRobot v3.0 dataset (pyarrow only; LeRobot not needed).

Streaming: every episode is read batch by batch, twice (moments and range, then histograms and
parquet rows); no step holds more than `row_group_rows` frames. The dataset is built in a hidden
folder next to OUT and renamed into place at the end, so an interrupted export leaves no
half-written dataset. The layout and features are in `recordings.dataset.lerobot_layout`.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from recordings.dataset.lerobot_layout import (
    CODEBASE_VERSION,
    DATA_PATH,
    EPISODES_PATH,
    ROBOT_TYPE,
    TICK_COLUMNS,
    VIDEO_KEY,
    VIDEO_PATH,
    arrow_schema,
    build_features,
    frames_from_arrays,
    next_file,
    to_arrow,
)
from recordings.dataset.stats import StreamingStats, aggregate_stats
from recordings.errors import EpisodeNotFoundError, RecordingError
from recordings.reader import EpisodeReader, open_episode
from recordings.storage import episode_dirs

__all__ = ["ExportCfg", "export_lerobot"]


@dataclass(kw_only=True)
class ExportCfg:
    """Attributes:
    out: The dataset folder to create.
    root: The data folder holding episodes/.
    episodes: Episode ids (or folders) in dataset order; None: every closed episode, oldest first.
    video: Render a video per episode (MuJoCo offscreen; needs PyAV).
    video_size: (width, height) of the video [px].
    vcodec: Video codec (LeRobot's default libsvtav1; "h264" also works).
    overwrite: Replace OUT if it exists.
    data_files_size_in_mb: Start a new data file past this size (LeRobot's default 100).
    chunks_size: Files per chunk folder (LeRobot's default 1000).
    row_group_rows: Frames per parquet row group (bounds the memory of the export).
    """

    out: Path
    root: Path = Path("data")
    episodes: list[str] | None = None
    video: bool = False
    video_size: tuple[int, int] = (320, 240)
    vcodec: str = "libsvtav1"
    overwrite: bool = False
    data_files_size_in_mb: int = 100
    chunks_size: int = 1000
    row_group_rows: int = 8192


def _select(cfg: ExportCfg) -> list[EpisodeReader]:
    if cfg.episodes:
        readers = [open_episode(cfg.root, e) for e in cfg.episodes]
        open_ = [r.id for r in readers if r.manifest is None]
        if open_:
            raise RecordingError(f"episodes {', '.join(open_)} are still open (recording, or not "
                                 "recovered: start the server once, or run Recorder.recover())")
        return readers
    readers, skipped = [], []
    for folder in episode_dirs(cfg.root):
        try:
            readers.append(EpisodeReader(folder))
        except EpisodeNotFoundError:  # a folder a crash left without its episode.json
            skipped.append(folder.name)
    skipped += [r.id for r in readers if r.manifest is None]
    if skipped:
        print(f"export: skipping open episodes {', '.join(skipped)}", file=sys.stderr)
    readers = [r for r in readers if r.manifest is not None and r.num_ticks > 0]
    if not readers:
        raise RecordingError(f"no closed episodes with ticks under {cfg.root}")
    return readers


def _fps(readers: list[EpisodeReader]) -> int:
    rates = {r.policy_hz for r in readers}
    if len(rates) != 1:
        raise RecordingError(f"episodes have different policy rates {sorted(rates)}: a LeRobot "
                             "dataset has one fps; export them separately")
    rate = rates.pop()
    if abs(rate - round(rate)) > 1e-9:
        raise RecordingError(f"policy rate {rate} Hz is not an integer; LeRobot needs an int fps")
    return int(round(rate))


def _chunks(reader: EpisodeReader, rows: int):
    """The episode's ticks as feature arrays, in pieces of about `rows` frames."""
    pending: list[dict] = []
    count = 0
    for a in reader.iter_arrays(TICK_COLUMNS):
        pending.append(frames_from_arrays(a))
        count += len(a["q"])
        if count >= rows:
            yield {k: np.concatenate([p[k] for p in pending]) for k in pending[0]}
            pending, count = [], 0
    if pending:
        yield {k: np.concatenate([p[k] for p in pending]) for k in pending[0]}


def _index_columns(start: int, n: int, fps: int, episode: int, task: int, offset: int) -> dict:
    frame = np.arange(start, start + n, dtype=np.int64)
    return {"frame_index": frame, "timestamp": (frame / fps).astype(np.float32),
            "episode_index": np.full(n, episode, np.int64), "index": frame + offset,
            "task_index": np.full(n, task, np.int64)}


class _DataFiles:
    """data/chunk-*/file-*.parquet, a new file at an episode boundary past the size limit."""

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


def export_lerobot(cfg: ExportCfg, progress: bool = True) -> dict:
    """Write the dataset; returns a summary (episodes, frames, out, seconds per stage)."""
    from tqdm import tqdm

    readers = _select(cfg)
    fps = _fps(readers)
    names = readers[0].joint_names
    for r in readers:
        if r.joint_names != names:
            raise RecordingError(f"episode {r.id} has other joint names than {readers[0].id}")
    out = Path(cfg.out)
    if (out.is_file() or (out.is_dir() and any(out.iterdir()))) and not cfg.overwrite:
        raise RecordingError(f"{out} exists and is not empty (use --overwrite)")
    width, height = cfg.video_size
    features = build_features(names, (height, width) if cfg.video else None)
    schema = arrow_schema(features)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        tasks: dict[str, int] = {}
        episode_rows, episode_stats = [], []
        data = _DataFiles(tmp, schema, cfg)
        total = sum(r.num_ticks for r in readers)
        bar = tqdm(total=total, unit="frame", desc="export", disable=not progress,
                   file=sys.stderr)
        offset = 0
        video_file = (0, 0)
        for index, reader in enumerate(readers):
            task = tasks.setdefault(reader.task, len(tasks))
            chunk, file = data.begin_episode()
            stats, length = _export_episode(reader, index, task, offset, fps, data, schema,
                                            features, cfg, bar)
            row = {"episode_index": index, "tasks": [reader.task], "length": length,
                   "data/chunk_index": chunk, "data/file_index": file,
                   "dataset_from_index": offset, "dataset_to_index": offset + length}
            if cfg.video:
                from recordings.dataset.video import render_episode_video

                path = tmp / VIDEO_PATH.format(video_key=VIDEO_KEY, chunk_index=video_file[0],
                                               file_index=video_file[1])
                video = render_episode_video(reader.folder, path, width=width, height=height,
                                             fps=fps, vcodec=cfg.vcodec, progress=progress)
                stats[VIDEO_KEY] = {k: np.asarray(v) for k, v in video["stats"].items()}
                features[VIDEO_KEY]["info"] = video["info"]
                row |= {f"videos/{VIDEO_KEY}/chunk_index": video_file[0],
                        f"videos/{VIDEO_KEY}/file_index": video_file[1],
                        f"videos/{VIDEO_KEY}/from_timestamp": 0.0,
                        f"videos/{VIDEO_KEY}/to_timestamp": video["frames"] / fps}
                video_file = next_file(*video_file, cfg.chunks_size)
            row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                    "recording/episode_id": reader.id, "recording/status": reader.status}
            row |= {f"stats/{k}/{s}": v.tolist() for k, st in stats.items() for s, v in st.items()}
            episode_rows.append(row)
            episode_stats.append(stats)
            offset += length
        bar.close()
        data.close()
        _write_meta(tmp, features, fps, tasks, episode_rows, episode_stats, offset, cfg)
        _move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"out": str(out), "episodes": len(readers), "frames": offset, "fps": fps,
            "tasks": len(tasks), "video": cfg.video}


def _export_episode(reader, index, task, offset, fps, data, schema, features, cfg, bar):
    keys = [k for k, ft in features.items() if ft["dtype"] != "video"]
    stats = {k: StreamingStats(features[k]["shape"][0]) for k in keys}
    length = 0
    for chunk in _chunks(reader, cfg.row_group_rows):  # pass 1: moments and ranges
        n = len(chunk["action"])
        chunk |= _index_columns(length, n, fps, index, task, offset)
        for k in keys:
            stats[k].update(chunk[k].reshape(n, -1))
        length += n
    start = 0
    for chunk in _chunks(reader, cfg.row_group_rows):  # pass 2: histograms and rows
        n = len(chunk["action"])
        chunk |= _index_columns(start, n, fps, index, task, offset)
        for k in keys:
            stats[k].update_histogram(chunk[k].reshape(n, -1))
        data.write(to_arrow(chunk, schema))
        start += n
        bar.update(n)
    return {k: s.result() for k, s in stats.items()}, length


def _write_meta(tmp: Path, features, fps, tasks, rows, stats, frames, cfg) -> None:
    import pandas as pd  # LeRobot reads tasks.parquet with pandas (task text as the index)

    meta = tmp / "meta"
    path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), path)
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


def _move_into_place(tmp: Path, out: Path) -> None:
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.rename(out, old)
        os.rename(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, out)
