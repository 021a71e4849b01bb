"""Export recorded episodes as a LeRobot v3.0 dataset (pyarrow only; LeRobot not needed).

Streaming: every episode is read batch by batch, twice (moments and range, then histograms and
parquet rows); no step holds more than `row_group_rows` frames. The dataset is built in a hidden
folder next to OUT and renamed into place at the end, so an interrupted export leaves no
half-written dataset. The layout and features are in `recordings.dataset.lerobot_layout`.

Time is never compressed: a frame's timestamp is its tick's distance from the episode's first
tick over the policy rate, so an episode whose recording lacks ticks (the recorder dropped them
when the disk fell behind) keeps its true timestamps, says so per frame
(`complementary_info.flags`: ticks_missing_before) and per episode (`recording/gaps`,
`recording/missing_ticks`), and the export warns on stderr.

A dataset holds one task scene: its objects' state is one feature of one layout
(`observation.objects_state`), so episodes of different scenes are refused together.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from recordings.dataset.dataset_files import DataFiles, move_into_place, write_meta
from recordings.dataset.episode_meta import (
    episode_columns,
    episode_record,
    export_meta,
)
from recordings.dataset.frames import EpisodeFrames, EpisodeSummary
from recordings.dataset.g1_names import LEROBOT_G1_MOTORS, lerobot_g1_order
from recordings.dataset.lerobot_layout import (
    EXPORT_META_FILE,
    HEAD_VIDEO_KEY,
    JOINT_NAMINGS,
    VIDEO_KEY,
    VIDEO_PATH,
    arrow_schema,
    build_features,
    next_file,
    to_arrow,
)
from recordings.dataset.stats import StreamingStats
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
    joint_naming: "model": joints named `<joint>.pos`/`.vel` in the model's order, state = q, q̇
        and the pelvis (2J+13); "lerobot_g1": LeRobot's G1 names (`kLeftHipPitch.q`) in its
        motor order, state = the 29 q as LeRobot's `unitree_g1` robot has it.
    video: Render videos per episode (MuJoCo offscreen; needs PyAV): the third-person view,
        and the head camera's with `head_video`.
    video_size: (width, height) of the third-person video [px].
    head_video: With `video`, also the head camera's video (`observation.images.head`,
        `sim.head_camera.HEAD_IMAGE_SIZE`).
    vcodec: Video codec (LeRobot's default libsvtav1; "h264" also works).
    overwrite: Replace OUT if it exists.
    data_files_size_in_mb: Start a new data file past this size (LeRobot's default 100).
    chunks_size: Files per chunk folder (LeRobot's default 1000).
    row_group_rows: Frames per parquet row group (bounds the memory of the export).
    """

    out: Path
    root: Path = Path("data")
    episodes: list[str] | None = None
    joint_naming: Literal["model", "lerobot_g1"] = "model"
    video: bool = False
    video_size: tuple[int, int] = (320, 240)
    head_video: bool = True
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


def _scene(readers: list[EpisodeReader]) -> tuple[str, list[str]]:
    """The task scene and object bodies the episodes share, or RecordingError naming which
    episodes are in which scene."""
    groups: dict[tuple[str, tuple[str, ...]], list[str]] = {}
    for r in readers:
        groups.setdefault((r.scene, tuple(r.scene_objects)), []).append(r.id)
    if len(groups) > 1:
        parts = []
        for (scene, objects), ids in groups.items():
            shown = ", ".join(ids[:3]) + (f" and {len(ids) - 3} more" if len(ids) > 3 else "")
            parts.append(f"{scene!r}" + (f" [{', '.join(objects)}]" if objects else "")
                         + f" ({shown})")
        raise RecordingError("episodes of different task scenes cannot share a dataset (one "
                             "objects layout): " + "; ".join(parts)
                             + "; export each scene separately")
    ((scene, objects),) = groups
    return scene, list(objects)


def _video_scene(scene: str, objects: list[str]) -> None:
    """Refuse a scene this version cannot build for the video, or whose bodies differ."""
    from sim.errors import SimError
    from sim.scenes import scene_spec

    try:
        spec = scene_spec(scene)
    except SimError as exc:
        raise RecordingError(f"cannot render the video: {exc}") from None
    if list(spec.objects) != objects:
        raise RecordingError(f"cannot render the video: scene {scene!r} now has the objects "
                             f"{list(spec.objects)}, the episodes were recorded with {objects}")


def _chunks(reader: EpisodeReader, frames: EpisodeFrames, rows: int):
    """The episode's frames as feature arrays, in pieces of about `rows` frames."""
    for a in reader.iter_arrays(frames.columns, min_rows=rows):
        yield frames(a)


def _index_columns(start: int, timestamps: np.ndarray, episode: int, task: int,
                   offset: int) -> dict:
    n = len(timestamps)
    frame = np.arange(start, start + n, dtype=np.int64)
    return {"frame_index": frame, "timestamp": timestamps.astype(np.float32),
            "episode_index": np.full(n, episode, np.int64), "index": frame + offset,
            "task_index": np.full(n, task, np.int64)}


def export_lerobot(cfg: ExportCfg, progress: bool = True,
                   on_progress: Callable[[dict], None] | None = None) -> dict:
    """Write the dataset; returns a summary (out, episodes, frames, fps, tasks, video, videos
    (the video keys), joint_naming, scene, and `gaps`: {episode id: ticks missing} for the
    episodes with gaps).

    `progress` shows a bar on stderr; `on_progress` (e.g. the server's status) is called with
    {"episode" (1-based), "episodes", "stage" ("writing data" or "rendering video"),
    "frames_done", "frames_total"} as the export goes."""
    from tqdm import tqdm

    if cfg.joint_naming not in JOINT_NAMINGS:
        raise RecordingError(f"unknown joint naming {cfg.joint_naming!r} (choose "
                             f"{' or '.join(JOINT_NAMINGS)})")
    readers = _select(cfg)
    fps = _fps(readers)
    names = readers[0].joint_names
    for r in readers:
        if r.joint_names != names:
            raise RecordingError(f"episode {r.id} has other joint names than {readers[0].id}")
    scene, objects = _scene(readers)
    order = lerobot_g1_order(names) if cfg.joint_naming == "lerobot_g1" else None
    export_names = list(LEROBOT_G1_MOTORS) if order is not None else list(names)
    out = Path(cfg.out)
    if (out.is_file() or (out.is_dir() and any(out.iterdir()))) and not cfg.overwrite:
        raise RecordingError(f"{out} exists and is not empty (use --overwrite)")
    width, height = cfg.video_size
    head = None
    if cfg.video:
        _video_scene(scene, objects)
        if cfg.head_video:
            from sim.head_camera import HEAD_IMAGE_SIZE

            head = HEAD_IMAGE_SIZE[::-1]  # (height, width)
    features = build_features(names, (height, width) if cfg.video else None, cfg.joint_naming,
                              objects, head)
    video_keys = [k for k in (VIDEO_KEY, HEAD_VIDEO_KEY) if k in features]
    schema = arrow_schema(features)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    gaps: dict[str, int] = {}
    try:
        tasks: dict[str, int] = {}
        episode_rows, episode_stats, records = [], [], []
        data = DataFiles(tmp, schema, cfg)
        total = sum(r.num_ticks for r in readers)
        bar = _Progress(tqdm(total=total, unit="frame", desc="export", disable=not progress,
                             file=sys.stderr), on_progress, episodes=len(readers), total=total)
        offset = 0
        video_file = (0, 0)
        for index, reader in enumerate(readers):
            bar.stage(index + 1, "writing data")
            task = tasks.setdefault(reader.task, len(tasks))
            chunk, file = data.begin_episode()
            stats, summary = _export_episode(reader, index, task, offset, fps, order, data,
                                             schema, features, cfg, bar, scene, len(objects))
            length = summary.frames
            if summary.gaps:
                gaps[reader.id] = summary.missing_ticks
            row = {"episode_index": index, "tasks": [reader.task], "length": length,
                   "data/chunk_index": chunk, "data/file_index": file,
                   "dataset_from_index": offset, "dataset_to_index": offset + length}
            if cfg.video:
                from recordings.dataset.video import render_episode_videos

                paths = {key: tmp / VIDEO_PATH.format(video_key=key, chunk_index=video_file[0],
                                                      file_index=video_file[1])
                         for key in video_keys}
                bar.stage(index + 1, "rendering video")
                videos = render_episode_videos(reader.folder, paths, size=(width, height),
                                               fps=fps, vcodec=cfg.vcodec, progress=progress)
                for key, video in videos.items():
                    stats[key] = {k: np.asarray(v) for k, v in video["stats"].items()}
                    features[key]["info"] = video["info"]
                    row |= {f"videos/{key}/chunk_index": video_file[0],
                            f"videos/{key}/file_index": video_file[1],
                            f"videos/{key}/from_timestamp": 0.0,
                            f"videos/{key}/to_timestamp": video["duration_s"]}
                video_file = next_file(*video_file, cfg.chunks_size)
            row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
            row |= episode_columns(reader, summary)
            row |= {f"stats/{k}/{s}": v.tolist() for k, st in stats.items() for s, v in st.items()}
            episode_rows.append(row)
            episode_stats.append(stats)
            records.append(episode_record(index, reader, summary, export_names))
            offset += length
        bar.close()
        data.close()
        for episode, missing in gaps.items():
            print(f"export: episode {episode} lacks {missing} ticks (dropped while recording); "
                  "its frames keep their true timestamps and complementary_info.flags marks "
                  "them", file=sys.stderr)
        (tmp / "meta").mkdir(parents=True, exist_ok=True)
        (tmp / EXPORT_META_FILE).write_text(json.dumps(
            export_meta(cfg.joint_naming, export_names, names, fps, records), indent=1))
        write_meta(tmp, features, fps, tasks, episode_rows, episode_stats, offset, cfg)
        move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"out": str(out), "episodes": len(readers), "frames": offset, "fps": fps,
            "tasks": len(tasks), "video": cfg.video, "videos": video_keys if cfg.video else [],
            "joint_naming": cfg.joint_naming, "scene": scene, "gaps": gaps}


def _export_episode(reader, index, task, offset, fps, order, data, schema, features, cfg,
                    bar, scene, objects) -> tuple[dict, EpisodeSummary]:
    keys = [k for k, ft in features.items() if ft["dtype"] != "video"]
    stats = {k: StreamingStats(features[k]["shape"][0]) for k in keys}
    first = EpisodeFrames(fps, order, reader.id, gains=True, scene=scene, objects=objects)
    length = 0
    for chunk in _chunks(reader, first, cfg.row_group_rows):  # pass 1: moments and ranges
        n = len(chunk["action"])
        chunk |= _index_columns(length, chunk["timestamp"], index, task, offset)
        for k in keys:
            stats[k].update(chunk[k].reshape(n, -1))
        length += n
    start = 0
    second = EpisodeFrames(fps, order, reader.id, scene=scene, objects=objects)
    for chunk in _chunks(reader, second, cfg.row_group_rows):  # pass 2: histograms and rows
        n = len(chunk["action"])
        chunk |= _index_columns(start, chunk["timestamp"], index, task, offset)
        for k in keys:
            stats[k].update_histogram(chunk[k].reshape(n, -1))
        data.write(to_arrow(chunk, schema))
        start += n
        bar.update(n)
    if start != length:
        raise RecordingError(f"episode {reader.id} changed while it was exported")
    return {k: s.result() for k, s in stats.items()}, first.summary


class _Progress:
    """The export's tqdm bar that also tells `on_progress` (a status reader) how far it is."""

    def __init__(self, bar, on_progress: Callable[[dict], None] | None, *, episodes: int,
                 total: int) -> None:
        self.bar, self.on_progress = bar, on_progress
        self.state = {"episode": 0, "episodes": episodes, "stage": "writing data",
                      "frames_done": 0, "frames_total": total}

    def stage(self, episode: int, stage: str) -> None:
        self.state.update(episode=episode, stage=stage)
        self._tell()

    def update(self, n: int) -> None:
        self.bar.update(n)
        self.state["frames_done"] += n
        self._tell()

    def close(self) -> None:
        self.bar.close()

    def _tell(self) -> None:
        if self.on_progress is not None:
            self.on_progress(dict(self.state))
