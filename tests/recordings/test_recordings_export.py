"""Export → read back → compare.

The data is read the way LeRobot's loader reads it: HF `datasets` over the data parquet files
with the features built from info.json (LeRobot's `get_hf_features_from_features`,
re-implemented here), the task table with pandas and the episodes table as parquet. LeRobot
itself needs Python >= 3.12 and runs in its own venv (`make lerobot-check`,
tests/lerobot_check/). Expected values are recomputed from `synthetic_tick(k)` and the
statistics from numpy over the read-back frames, independently of the exporter; the command
velocities come from the synthetic motion's closed form (every target moves 0.002 m per tick
along each axis and turns 0.002 rad per tick about z: 0.1 m/s and 0.1 rad/s at 50 Hz).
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
VECTOR_KEYS = ("observation.state", "observation.environment_state", "action",
               "complementary_info.target_velocity", "complementary_info.latency_ms",
               "complementary_info.flags")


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


def episodes_table(out) -> list[dict]:
    return pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()


def command_velocity(k: int, first: int, calibrated_after: int) -> np.ndarray:
    """(6, 6) velocity of the exported command at frame k: the closed form of the synthetic
    motion, zero on the first frame and where the command switches from the robot's own poses
    to the mapped targets."""
    if k == first or k == calibrated_after:
        return np.zeros((6, 6))
    return np.tile([0.1, 0.1, 0.1, 0.0, 0.0, 0.1], (6, 1))


def expected_frame(k: int, calibrated_after: int, first: int = 0) -> dict[str, np.ndarray]:
    t = synthetic_tick(k, calibrated_after=calibrated_after)
    state = np.concatenate([t.q, t.qd, t.link_positions[0], t.link_quats[0],
                            t.pelvis_linear_velocity, t.pelvis_angular_velocity])
    if t.target_positions is None:
        pose = np.concatenate([t.link_positions, t.link_quats], axis=1)
    else:
        pose = np.concatenate([t.target_positions, t.target_quats], axis=1)
    env = np.concatenate([pose.reshape(-1),
                          command_velocity(k, first, calibrated_after).reshape(-1)])
    latency = np.nan_to_num(np.array([t.stage_ms[s] for s in STAGES]), nan=0.0)
    flags = [float(t.target_positions is not None), float(t.frame is not None), 0.0]
    return {"observation.state": state, "action": t.action,
            "observation.environment_state": env,
            "complementary_info.target_velocity": t.target_velocity,
            "complementary_info.latency_ms": latency, "complementary_info.flags": flags}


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
    assert summary["frames"] == total and summary["episodes"] == 3 and summary["gaps"] == {}
    info, frames = load_frames(out, tmp_path)
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "unitree_g1"
    assert info["fps"] == 50 and info["total_frames"] == total == len(frames)
    assert info["total_episodes"] == 3 and info["total_tasks"] == 2
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    features = info["features"]
    # Policies see the robot state and the operator's command; timings and flags stay aside.
    assert {k for k in features if k.startswith("observation.")} == {
        "observation.state", "observation.environment_state"}
    names = features["observation.state"]["names"]
    assert names[:2] == [f"{meta['joint_names'][0]}.pos", f"{meta['joint_names'][1]}.pos"]
    assert names[29] == f"{meta['joint_names'][0]}.vel" and len(names) == 2 * 29 + 13
    assert features["action"]["names"] == [f"{n}.pos" for n in meta["joint_names"]]
    env_names = features["observation.environment_state"]["names"]
    assert env_names[:7] == ["pelvis.x", "pelvis.y", "pelvis.z", "pelvis.qw", "pelvis.qx",
                             "pelvis.qy", "pelvis.qz"]
    assert env_names[42:48] == ["pelvis.vx", "pelvis.vy", "pelvis.vz", "pelvis.wx", "pelvis.wy",
                                "pelvis.wz"] and len(env_names) == 78
    assert features["complementary_info.flags"]["names"] == [
        "targets_valid", "new_frame", "ticks_missing_before"]
    for key in VECTOR_KEYS:  # every declared shape is what a frame holds
        assert features[key]["shape"] == [len(features[key]["names"])]
        assert frames[0][key].shape == tuple(features[key]["shape"]), key

    tasks = pd.read_parquet(out / "meta" / "tasks.parquet")
    task_of = {int(i): task for task, i in tasks["task_index"].items()}
    assert sorted(task_of.values()) == ["pick the red cube", "wave"]
    episodes = episodes_table(out)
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
            for key, value in expected_frame(k, calibrated_after).items():
                # Velocities are differences of float64 poses: equal to float32 rounding.
                np.testing.assert_allclose(part[key][k], np.float32(value), rtol=0, atol=2e-5,
                                           err_msg=f"{key} frame {k}")
            np.testing.assert_array_equal(part["observation.state"][k],
                                          np.float32(expected_frame(k, 0)["observation.state"]))
        start += n


def test_episodes_table_and_meta_say_what_each_episode_was_recorded_with(dataset, meta,
                                                                          calibration):
    out, ids, _ = dataset
    names = meta["joint_names"]
    want = synthetic_tick(0)
    export_meta = json.loads((out / "meta" / "extremcontrol.json").read_text())
    assert export_meta["joint_naming"] == "model" and export_meta["joint_names"] == names
    for row, record in zip(episodes_table(out), export_meta["episodes"], strict=True):
        assert row["recording/policy"] == meta["policy"] == record["loop"]["policy"]
        assert row["recording/base_mode"] == meta["base_mode"]
        assert row["recording/timestep_s"] == meta["timestep"]
        assert row["recording/kp"] == want.kp.tolist() and row["recording/kd"] == want.kd.tolist()
        assert row["recording/eta"] == want.eta.tolist() and row["recording/gains_constant"]
        assert json.loads(row["recording/calibration"]) == calibration == record["calibration"]
        assert row["recording/gaps"] == row["recording/missing_ticks"] == 0
        assert row["recording/dropped_ticks"] == 0 and row["recording/first_tick"] == 1
        assert record["gains"]["kp"] == dict(zip(names, want.kp.tolist(), strict=True))
        assert record["episode_id"] == row["recording/episode_id"] and record["gaps"] == []


def test_tuning_and_changing_gains_are_recorded_per_episode(tmp_path, meta):
    root = tmp_path / "data"
    tuning = {"omega_n": 12.0, "zeta": 1.0, "eta": {"arms": 0.8, "legs": 0.8, "waist": 0.8},
              "eta_indirect": 0.0, "eta_bound": 0.94, "policy_period_s": 0.02}
    with Recorder(root) as rec:
        rec.start("retuned", None, {**meta, "tuning": tuning})
        for k in range(6):
            t = synthetic_tick(k)
            if k >= 3:  # η lowered mid-episode: the gains in force change
                t = type(t)(**{**t.__dict__, "eta": np.full(29, 0.5)})
            rec.on_tick(t)
        rec.stop()
    out = tmp_path / "out"
    export_lerobot(ExportCfg(out=out, root=root), progress=False)
    (row,) = episodes_table(out)
    assert row["recording/omega_n"] == 12.0 and row["recording/zeta"] == 1.0
    assert row["recording/eta_bound"] == 0.94 and json.loads(row["recording/tuning"]) == tuning
    assert row["recording/eta"] == [0.9] * 29 and row["recording/gains_constant"] is False
    assert row["recording/calibration"] is None


def test_ticks_missing_from_a_recording_keep_their_true_timestamps(tmp_path, meta):
    root = tmp_path / "data"
    kept = [k for k in range(20) if k not in (7, 8, 9, 15)]  # two gaps: 3 ticks, then 1
    with Recorder(root) as rec:
        episode = rec.start("gappy", None, meta)
        for k in kept:
            rec.on_tick(synthetic_tick(k, calibrated_after=3))
        rec.stop()
    out = tmp_path / "out"
    summary = export_lerobot(ExportCfg(out=out, root=root), progress=False)
    assert summary["gaps"] == {episode: 4} and summary["frames"] == len(kept)
    _, frames = load_frames(out, tmp_path)
    # Time is never compressed: frame i sits at its tick's own time.
    np.testing.assert_allclose(frames["timestamp"], np.array(kept) / 50.0, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(frames["frame_index"], np.arange(len(kept)))
    missing = np.asarray(frames["complementary_info.flags"])[:, 2]
    np.testing.assert_array_equal(missing, [3.0 if k == 10 else 1.0 if k == 16 else 0.0
                                            for k in kept])
    for i, k in enumerate(kept):  # velocities over the true spacing: the motion's own speed
        want = expected_frame(k, calibrated_after=3)["observation.environment_state"]
        np.testing.assert_allclose(frames["observation.environment_state"][i], want, atol=2e-5)
    (row,) = episodes_table(out)
    assert (row["recording/gaps"], row["recording/missing_ticks"]) == (2, 4)
    record = json.loads((out / "meta/extremcontrol.json").read_text())["episodes"][0]
    assert record["gaps"] == [[kept.index(10), 3], [kept.index(16), 1]]


def test_lerobot_g1_joint_naming(tmp_path, meta):
    from recordings.dataset.g1_names import LEROBOT_G1_MOTORS, lerobot_motor_name

    # The G1's joints in a shuffled model order: the export goes by name, not position.
    g1 = [f"{p}_joint" for p in (
        "left_hip_pitch", "left_hip_roll", "left_hip_yaw", "left_knee", "left_ankle_pitch",
        "left_ankle_roll", "right_hip_pitch", "right_hip_roll", "right_hip_yaw", "right_knee",
        "right_ankle_pitch", "right_ankle_roll", "waist_yaw", "waist_roll", "waist_pitch",
        "left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_elbow",
        "left_wrist_roll", "left_wrist_pitch", "left_wrist_yaw", "right_shoulder_pitch",
        "right_shoulder_roll", "right_shoulder_yaw", "right_elbow", "right_wrist_roll",
        "right_wrist_pitch", "right_wrist_yaw")]
    assert [lerobot_motor_name(n) for n in g1] == list(LEROBOT_G1_MOTORS)
    shuffled = list(np.random.default_rng(0).permutation(g1))
    root = tmp_path / "data"
    with Recorder(root) as rec:
        rec.start("g1", None, {**meta, "joint_names": shuffled})
        for k in range(5):
            rec.on_tick(synthetic_tick(k))
        rec.stop()
    out = tmp_path / "out"
    export_lerobot(ExportCfg(out=out, root=root, joint_naming="lerobot_g1"), progress=False)
    info, frames = load_frames(out, tmp_path)
    features = info["features"]
    assert features["observation.state"]["names"] == [f"{m}.q" for m in LEROBOT_G1_MOTORS]
    assert features["action"]["names"] == [f"{m}.q" for m in LEROBOT_G1_MOTORS]
    assert features["complementary_info.joint_velocity"]["names"] == [
        f"{m}.dq" for m in LEROBOT_G1_MOTORS]
    assert features["complementary_info.pelvis"]["shape"] == [13]
    position = [shuffled.index(n) for n in g1]  # model column of each LeRobot motor
    for k in range(5):
        t = synthetic_tick(k)
        np.testing.assert_array_equal(frames["observation.state"][k], np.float32(t.q[position]))
        np.testing.assert_array_equal(frames["action"][k], np.float32(t.action[position]))
        np.testing.assert_array_equal(frames["complementary_info.joint_velocity"][k],
                                      np.float32(t.qd[position]))
    export_meta = json.loads((out / "meta/extremcontrol.json").read_text())
    assert export_meta["joint_names"] == list(LEROBOT_G1_MOTORS)
    assert export_meta["model_joint_names"] == shuffled
    # Joints that are not the G1's cannot take its names: a clear refusal, nothing written.
    other = tmp_path / "other"
    with Recorder(other) as rec:
        rec.start("not a g1", None, meta)
        rec.on_tick(synthetic_tick(0))
        rec.stop()
    with pytest.raises(RecordingError, match="needs the G1's 29 joints; not a G1 joint: joint_00"):
        export_lerobot(ExportCfg(out=tmp_path / "no", root=other, joint_naming="lerobot_g1"),
                       progress=False)
    assert not (tmp_path / "no").exists()


def _numpy_stats(x: np.ndarray) -> dict:
    x = x.reshape(len(x), -1).astype(np.float64)
    return {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0)}


def test_stats_match_numpy_over_the_read_back_frames(dataset, tmp_path):
    out, _, _ = dataset
    _, frames = load_frames(out, tmp_path)
    stats = json.loads((out / "meta" / "stats.json").read_text())
    episodes = episodes_table(out)
    for key in (*VECTOR_KEYS, "timestamp", "index"):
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


def test_ticks_that_do_not_increase_are_refused(tmp_path, meta):
    root = tmp_path / "data"
    with Recorder(root) as rec:
        episode = rec.start("rewound", None, meta)
        for k in (0, 1, 2, 3, 1, 2):  # not a time series: the clock went back
            rec.on_tick(synthetic_tick(k))
        rec.stop()
    with pytest.raises(RecordingError, match=f"episode {episode}: tick 2 follows tick 4"):
        export_lerobot(ExportCfg(out=tmp_path / "out", root=root), progress=False)
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".out*"))


def test_command_velocities_follow_arbitrary_rotations():
    """The command's angular velocity on random rotations, against the rotation vector of
    q_k ⊗ conj(q_{k-1}) from `controller.quaternion` (the observation builder's formula)."""
    from controller.quaternion import quat_conjugate, quat_from_rotvec, quat_mul, quat_to_rotvec
    from recordings.dataset.frames import FRAME_COLUMNS, EpisodeFrames

    rng = np.random.default_rng(3)
    n = 40
    quats = quat_from_rotvec(rng.normal(size=(n, 6, 3)) * 0.5)
    quats[5] *= -1.0  # the same rotations with the other sign
    ticks = np.arange(n) + 7
    ticks[20:] += 2  # a gap: 2 ticks missing before frame 20
    a = {c: np.zeros((n, 29)) for c in FRAME_COLUMNS}
    a |= {"tick": ticks, "frame_seq": np.zeros(n, int), "target_quats": quats,
          "target_positions": rng.normal(size=(n, 6, 3)), "link_positions": np.zeros((n, 6, 3)),
          "link_quats": np.tile([1.0, 0, 0, 0], (n, 6, 1)),
          "pelvis_linear_velocity": np.zeros((n, 3)), "pelvis_angular_velocity": np.zeros((n, 3))}
    a |= {f"stage_ms.{s}": np.zeros(n) for s in STAGES}
    frames = EpisodeFrames(50)
    parts = [frames({k: v[:13] for k, v in a.items()}), frames({k: v[13:] for k, v in a.items()})]
    env = np.concatenate([p["observation.environment_state"] for p in parts]).astype(float)
    angular = env[:, 42:].reshape(n, 6, 6)[:, :, 3:]
    dt = np.diff(ticks)[:, None, None] / 50
    want = quat_to_rotvec(quat_mul(quats[1:], quat_conjugate(quats[:-1]))) / dt
    np.testing.assert_allclose(angular[1:], want, rtol=1e-5, atol=1e-4)  # float32 values
    assert (angular[0] == 0).all()
    assert frames.summary.gaps == [(20, 2)] and frames.summary.first_tick == 7
