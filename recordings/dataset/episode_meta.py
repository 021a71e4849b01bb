"""What an exported episode was recorded with: the `recording/*` columns of the episodes table
and the episode's entry in meta/extremcontrol.json.

Both come from the episode's own files: episode.json (task, calibration, the loop's meta:
policy, base mode, timestep, tuning), manifest.json (status, dropped ticks), events.jsonl
(recalibrations, tuning and policy changes) and one pass over its ticks (`EpisodeSummary`:
the gains of the first tick, whether they stayed, the gaps, the task scene's success).
"""

from __future__ import annotations

import json

import pyarrow as pa

from recordings.dataset.frames import EpisodeSummary
from recordings.episode_writer import jsonable
from recordings.reader import EpisodeReader

__all__ = ["EPISODE_COLUMNS", "META_FORMAT", "episode_columns", "episode_record"]

META_FORMAT = "extremcontrol-lerobot-export"
META_VERSION = 1

EPISODE_COLUMNS: dict[str, pa.DataType] = {
    "recording/episode_id": pa.string(),
    "recording/status": pa.string(),
    "recording/policy": pa.string(),
    "recording/base_mode": pa.string(),
    "recording/source": pa.string(),
    "recording/timestep_s": pa.float64(),
    "recording/decimation": pa.int64(),
    "recording/omega_n": pa.float64(),
    "recording/zeta": pa.float64(),
    "recording/eta_bound": pa.float64(),
    "recording/tuning": pa.string(),
    "recording/kp": pa.list_(pa.float64()),
    "recording/kd": pa.list_(pa.float64()),
    "recording/eta": pa.list_(pa.float64()),
    "recording/gains_constant": pa.bool_(),
    "recording/calibration_name": pa.string(),
    "recording/calibration": pa.string(),
    "recording/first_tick": pa.int64(),
    "recording/gaps": pa.int64(),
    "recording/missing_ticks": pa.int64(),
    "recording/dropped_ticks": pa.int64(),
    "scene/name": pa.string(),
    "scene/objects": pa.list_(pa.string()),
    "scene/success": pa.bool_(),
    "scene/first_success_frame": pa.int64(),
}
"""The per-episode columns the export adds to LeRobot's episodes table, with their types."""


def _number(value, kind=float):
    return kind(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def _text(value) -> str | None:
    return None if value is None else str(value)


def scene_columns(reader: EpisodeReader, summary: EpisodeSummary) -> dict:
    """The `scene/*` values of one episode: its task scene, the bodies of
    `observation.objects_state` in order, whether a frame had the task's success and the first
    that had (null without objects: no task)."""
    return {"scene/name": reader.scene, "scene/objects": reader.scene_objects,
            "scene/success": summary.scene_success,
            "scene/first_success_frame": summary.first_success_frame}


def episode_columns(reader: EpisodeReader, summary: EpisodeSummary) -> dict:
    """The `recording/*` and `scene/*` values of one episode (keys and types as
    `EPISODE_COLUMNS`)."""
    meta = reader.meta
    tuning = meta.get("tuning") if isinstance(meta.get("tuning"), dict) else {}
    manifest = reader.manifest or {}
    calibration = reader.calibration
    return {
        "recording/episode_id": reader.id,
        "recording/status": reader.status,
        "recording/policy": _text(meta.get("policy")),
        "recording/base_mode": _text(meta.get("base_mode")),
        "recording/source": _text(meta.get("source")),
        "recording/timestep_s": _number(meta.get("timestep")),
        "recording/decimation": _number(meta.get("decimation"), int),
        "recording/omega_n": _number(tuning.get("omega_n")),
        "recording/zeta": _number(tuning.get("zeta")),
        "recording/eta_bound": _number(tuning.get("eta_bound")),
        "recording/tuning": json.dumps(tuning, sort_keys=True) if tuning else None,
        "recording/kp": summary.kp.tolist(),
        "recording/kd": summary.kd.tolist(),
        "recording/eta": summary.eta.tolist(),
        "recording/gains_constant": bool(summary.gains_constant),
        "recording/calibration_name": _text(meta.get("calibration_name")),
        "recording/calibration": (None if calibration is None
                                  else json.dumps(calibration, sort_keys=True)),
        "recording/first_tick": summary.first_tick,
        "recording/gaps": len(summary.gaps),
        "recording/missing_ticks": summary.missing_ticks,
        "recording/dropped_ticks": _number(manifest.get("dropped_ticks"), int),
        **scene_columns(reader, summary),
    }


def episode_record(index: int, reader: EpisodeReader, summary: EpisodeSummary,
                   joint_names: list[str]) -> dict:
    """The episode's entry in meta/extremcontrol.json.

    Args:
        index: Its episode_index in the dataset.
        reader: The episode.
        summary: What the export's pass over its ticks found.
        joint_names: The joint names in the export's order (the gains are given by name).
    """
    meta = {k: v for k, v in reader.meta.items() if k != "joint_names"}
    return jsonable({
        "episode_index": index, "episode_id": reader.id, "task": reader.task,
        "status": reader.status, "loop": meta, "calibration": reader.calibration,
        "gains": {"kp": dict(zip(joint_names, summary.kp.tolist(), strict=True)),
                  "kd": dict(zip(joint_names, summary.kd.tolist(), strict=True)),
                  "eta": dict(zip(joint_names, summary.eta.tolist(), strict=True)),
                  "constant": summary.gains_constant},
        "frames": summary.frames, "first_tick": summary.first_tick,
        "last_tick": summary.last_tick, "gaps": [list(g) for g in summary.gaps],
        "missing_ticks": summary.missing_ticks,
        "dropped_ticks": (reader.manifest or {}).get("dropped_ticks"),
        "scene": {k.removeprefix("scene/"): v for k, v in scene_columns(reader, summary).items()},
        "events": reader.events(),
    })


def export_meta(joint_naming: str, joint_names: list[str], model_joint_names: list[str],
                fps: int, episodes: list[dict]) -> dict:
    """The content of meta/extremcontrol.json."""
    return {"format": META_FORMAT, "version": META_VERSION, "fps": fps,
            "joint_naming": joint_naming, "joint_names": list(joint_names),
            "model_joint_names": list(model_joint_names), "episodes": episodes}
