"""Export → read back → compare.

LeRobot itself does not install beside this project (lerobot 0.4.4 pins torch < 2.11 and
huggingface-hub < 0.36), so the data is read the way LeRobot's loader reads it: HF `datasets`
over the data parquet files with the features built from info.json (LeRobot's
`get_hf_features_from_features`, re-implemented here), the task table with pandas and the
episodes table as parquet. Expected values are recomputed from `synthetic_tick(k)` and the
statistics from numpy over the read-back frames, independently of the exporter.
"""

from __future__ import annotations

import json

import datasets
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from recordings import ExportCfg, Recorder, RecordingError, export_lerobot
from recordings.synthetic_ticks import synthetic_tick
from server.loop.timing import STAGES

EPISODES = [(120, "pick the red cube", 10), (75, "wave", 0), (90, "pick the red cube", 30)]


def hf_features(info: dict) -> datasets.Features:
    """LeRobot's mapping of its features to HF datasets features (for non-image features)."""
    out = {}
    for key, ft in info["features"].items():
        if ft["dtype"] in ("video", "image"):
            continue
        if tuple(ft["shape"]) == (1,):
            out[key] = datasets.Value(ft["dtype"])
        else:
            out[key] = datasets.Sequence(length=ft["shape"][0],
                                         feature=datasets.Value(ft["dtype"]))
    return datasets.Features(out)


def load_frames(out, tmp_path) -> tuple[dict, datasets.Dataset]:
    info = json.loads((out / "meta" / "info.json").read_text())
    files = sorted(str(p) for p in (out / "data").glob("*/*.parquet"))
    frames = datasets.Dataset.from_parquet(files, features=hf_features(info),
                                           cache_dir=str(tmp_path / "hf-cache"))
    return info, frames.with_format("numpy")


def expected_frame(k: int, calibrated_after: int) -> dict[str, np.ndarray]:
    t = synthetic_tick(k, calibrated_after=calibrated_after)
    state = np.concatenate([t.q, t.qd, t.link_positions[0], t.link_quats[0],
                            t.pelvis_linear_velocity, t.pelvis_angular_velocity])
    if t.target_positions is None:
        targets = np.concatenate([t.link_positions, t.link_quats], axis=1)
    else:
        targets = np.concatenate([t.target_positions, t.target_quats], axis=1)
    latency = np.nan_to_num(np.array([t.stage_ms[s] for s in STAGES]), nan=0.0)
    return {"observation.state": state, "action": t.action,
            "observation.link_targets": targets.reshape(-1), "observation.latency_ms": latency,
            "observation.targets_valid": float(t.target_positions is not None)}


@pytest.fixture
def dataset(tmp_path, record):
    root = tmp_path / "data"
    with Recorder(root) as rec:
        ids = [record(rec, n, task=task, calibrated_after=c) for n, task, c in EPISODES]
    out = tmp_path / "lerobot"
    summary = export_lerobot(ExportCfg(out=out, root=root), progress=False)
    return out, ids, summary


def test_export_reads_back_with_the_lerobot_reader_path(dataset, tmp_path, meta):
    out, ids, summary = dataset
    total = sum(n for n, _, _ in EPISODES)
    assert summary["frames"] == total and summary["episodes"] == 3
    info, frames = load_frames(out, tmp_path)
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "unitree_g1"
    assert info["fps"] == 50 and info["total_frames"] == total == len(frames)
    assert info["total_episodes"] == 3 and info["total_tasks"] == 2
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    names = info["features"]["observation.state"]["names"]
    assert names[:2] == [f"{meta['joint_names'][0]}.pos", f"{meta['joint_names'][1]}.pos"]
    assert names[29] == f"{meta['joint_names'][0]}.vel" and len(names) == 2 * 29 + 13
    assert info["features"]["action"]["names"] == [f"{n}.pos" for n in meta["joint_names"]]

    tasks = pd.read_parquet(out / "meta" / "tasks.parquet")
    task_of = {int(i): task for task, i in tasks["task_index"].items()}
    assert sorted(task_of.values()) == ["pick the red cube", "wave"]
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["recording/episode_id"] for e in episodes] == ids

    np.testing.assert_array_equal(frames["index"], np.arange(total))
    start = 0
    for e, ((n, task, calibrated_after), row) in enumerate(zip(EPISODES, episodes, strict=True)):
        assert row["episode_index"] == e and row["length"] == n and row["tasks"] == [task]
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (start, start + n)
        assert (row["data/chunk_index"], row["data/file_index"]) == (0, 0)
        part = frames[start:start + n]
        np.testing.assert_array_equal(part["episode_index"], np.full(n, e))
        np.testing.assert_array_equal(part["frame_index"], np.arange(n))
        np.testing.assert_allclose(part["timestamp"], np.arange(n) / 50.0, rtol=0, atol=1e-6)
        assert {task_of[int(i)] for i in part["task_index"]} == {task}
        for k in range(n):
            want = expected_frame(k, calibrated_after)
            for key, value in want.items():
                np.testing.assert_array_equal(part[key][k], np.float32(value), err_msg=key)
        start += n


def _numpy_stats(x: np.ndarray) -> dict:
    x = x.reshape(len(x), -1).astype(np.float64)
    return {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0)}


def test_stats_match_numpy_over_the_read_back_frames(dataset, tmp_path):
    out, _, _ = dataset
    _, frames = load_frames(out, tmp_path)
    stats = json.loads((out / "meta" / "stats.json").read_text())
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    for key in ("observation.state", "action", "observation.link_targets",
                "observation.latency_ms", "observation.targets_valid", "timestamp", "index"):
        data = np.asarray(frames[key], np.float64).reshape(len(frames), -1)
        want = _numpy_stats(data)
        for s in ("min", "max", "mean", "std"):
            np.testing.assert_allclose(stats[key][s], want[s], rtol=1e-9, atol=1e-9,
                                       err_msg=f"{key} {s}")
        assert stats[key]["count"] == [len(frames)]
        for row in episodes:  # per-episode stats, and their quantiles (one bin of 5000)
            part = data[row["dataset_from_index"]:row["dataset_to_index"]]
            bin_width = (part.max(0) - part.min(0)) / 5000
            for s, value in _numpy_stats(part).items():
                np.testing.assert_allclose(row[f"stats/{key}/{s}"], value, rtol=1e-9,
                                           atol=1e-9)
            for q in (0.01, 0.10, 0.50, 0.90, 0.99):
                got = np.array(row[f"stats/{key}/q{round(q * 100):02d}"])
                want_q = np.quantile(part, q, axis=0, method="inverted_cdf")
                assert np.all(np.abs(got - want_q) <= bin_width + 1e-9), (key, q)
        # LeRobot's rule for the dataset's quantiles: the envelope of the episodes'.
        lows = np.min([row[f"stats/{key}/q01"] for row in episodes], axis=0)
        np.testing.assert_allclose(stats[key]["q01"], lows)


def test_export_refuses_to_overwrite_and_open_episodes(dataset, tmp_path, meta):
    out, _, _ = dataset
    root = tmp_path / "data"
    with pytest.raises(RecordingError, match="exists"):
        export_lerobot(ExportCfg(out=out, root=root), progress=False)
    export_lerobot(ExportCfg(out=out, root=root, overwrite=True), progress=False)
    assert json.loads((out / "meta/info.json").read_text())["total_episodes"] == 3
    with Recorder(root) as rec:
        open_id = rec.start("still recording", None, meta)
        rec.on_tick(synthetic_tick(0))
        with pytest.raises(RecordingError, match="still open"):
            export_lerobot(ExportCfg(out=tmp_path / "other", root=root, episodes=[open_id]),
                           progress=False)
        assert not (tmp_path / "other").exists()
        # Without a list, the open episode is skipped.
        summary = export_lerobot(ExportCfg(out=tmp_path / "all", root=root), progress=False)
        assert summary["episodes"] == 3


def test_export_needs_one_integer_fps(tmp_path, record, meta):
    root = tmp_path / "data"
    with Recorder(root) as rec:
        record(rec, 5)
        rec.start("other rate", None, {**meta, "policy_hz": 30.0})
        rec.on_tick(synthetic_tick(0))
        rec.stop()
    with pytest.raises(RecordingError, match="different policy rates"):
        export_lerobot(ExportCfg(out=tmp_path / "out", root=root), progress=False)


def test_lerobot_loader_when_it_installs(dataset):
    lerobot = pytest.importorskip("lerobot.datasets.lerobot_dataset")
    out, _, summary = dataset
    ds = lerobot.LeRobotDataset("local/extremcontrol", root=out)
    assert len(ds) == summary["frames"] and ds.meta.total_episodes == 3
    assert ds[0]["observation.state"].shape == (71,)
