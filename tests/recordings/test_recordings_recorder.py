"""The recorder: what goes in comes back, episodes are closed atomically, the loop side never
blocks or raises. Expected values come from `synthetic_tick(k)`, recomputed independently of
the recording path."""

from __future__ import annotations

import json
import os

import numpy as np
import pyarrow.ipc as ipc
import pytest

from recordings import EpisodeReader, Recorder, RecorderBusyError, RecorderCfg, RecordingError
from recordings.raw_input import read_raw_input
from recordings.storage import file_digests
from recordings.synthetic_ticks import raw_payload, synthetic_tick
from server.loop.timing import STAGES


def test_every_tick_field_round_trips(recorder, record):
    episode = record(recorder, 123, task="pick the cube", every_frame=2, calibrated_after=10)
    reader = EpisodeReader(recorder.root / "episodes" / episode)
    names = ["tick", "time_s", "wall_ns", "frame_source", "frame_seq", "frame_capture_ns",
             "frame_receive_ns", "frame_positions", "frame_quats", "target_positions",
             "target_quats", "observation", "action", "target_velocity", "q", "qd", "torque",
             "kp", "kd", "eta", "link_positions", "link_quats", "pelvis_linear_velocity",
             "pelvis_angular_velocity", "errors", "safety", *(f"stage_ms.{s}" for s in STAGES)]
    got = reader.arrays(names)
    assert len(got["tick"]) == 123 == reader.num_ticks
    for k in range(123):
        want = synthetic_tick(k, every_frame=2, calibrated_after=10)
        assert got["tick"][k] == want.tick and got["time_s"][k] == want.time_s
        assert got["wall_ns"][k] == want.wall_ns and got["safety"][k] == want.safety
        for name in ("action", "target_velocity", "q", "qd", "torque", "kp", "kd", "eta",
                     "link_positions", "link_quats", "pelvis_linear_velocity",
                     "pelvis_angular_velocity"):
            np.testing.assert_array_equal(got[name][k], getattr(want, name))
        for name in ("target_positions", "target_quats", "errors"):
            value = getattr(want, name)
            if value is None:
                assert np.isnan(got[name][k]).all()
            else:
                np.testing.assert_array_equal(got[name][k], value)
        if want.observation is None:
            assert got["observation"][k] is None
        else:  # float32 observations are stored as float64: exact
            np.testing.assert_array_equal(got["observation"][k], want.observation)
        frame = want.frame
        if frame is None:
            assert got["frame_seq"][k] == -1 and got["frame_source"][k] is None
            assert np.isnan(got["frame_positions"][k]).all()
        else:
            assert got["frame_seq"][k] == frame.seq and got["frame_source"][k] == frame.source
            assert got["frame_capture_ns"][k] == frame.capture_ns
            assert got["frame_receive_ns"][k] == frame.receive_ns
            np.testing.assert_array_equal(got["frame_positions"][k], frame.positions)
            np.testing.assert_array_equal(got["frame_quats"][k], frame.quats)
        for s in STAGES:
            a, b = got[f"stage_ms.{s}"][k], want.stage_ms[s]
            assert (np.isnan(a) and np.isnan(b)) or a == b


def test_episode_metadata_manifest_and_raw_stream(recorder, record, meta, calibration):
    episode = record(recorder, 60, task="wave")
    folder = recorder.root / "episodes" / episode
    reader = EpisodeReader(folder)
    assert reader.task == "wave" and reader.calibration == calibration
    assert reader.joint_names == meta["joint_names"] and reader.meta["policy"] == "synthetic"
    manifest = reader.manifest
    assert manifest["status"] == "finished" and manifest["ticks"] == 60
    assert manifest["duration_s"] == pytest.approx(60 / 50.0)
    assert manifest["raw_messages"] == 60 and manifest["raw_by_source"] == {"synthetic": 60}
    # The manifest's digests are those of the files on disk.
    assert manifest["files"] == file_digests(folder)
    # Raw input: every message with its receive time, bytes as given.
    raw = list(read_raw_input(folder / "raw_input.jsonl"))
    assert raw == [(synthetic_tick(k).wall_ns, raw_payload(k)) for k in range(60)]
    # The ticks file is a complete Arrow stream any Arrow reader opens.
    with open(folder / "ticks.arrows", "rb") as f:
        assert ipc.open_stream(f).read_all().num_rows == 60
    # Finished files are read-only.
    for name in ("ticks.arrows", "raw_input.jsonl", "episode.json", "manifest.json"):
        assert not os.stat(folder / name).st_mode & 0o222


def test_start_stop_discard_and_listing(recorder, record, meta):
    first = record(recorder, 20, task="a")
    with pytest.raises(RecorderBusyError):
        recorder.stop()
    second = recorder.start("b", None, meta)
    assert recorder.is_recording
    with pytest.raises(RecorderBusyError):
        recorder.start("c", None, meta)
    for k in range(10):
        recorder.on_tick(synthetic_tick(k))
    listed = {e["id"]: e for e in recorder.list_episodes()}
    assert listed[first]["status"] == "finished" and listed[second]["status"] == "recording"
    recorder.discard(wait=True)
    assert not recorder.is_recording
    assert not (recorder.root / "episodes" / second).exists()
    assert [e["id"] for e in recorder.list_episodes()] == [first]


def test_status_counts_ticks_and_seconds(recorder, meta):
    recorder.start("status", None, meta)
    for k in range(100):
        recorder.on_tick(synthetic_tick(k))
    status = recorder.status()
    assert status["recording"] and status["task"] == "status"
    assert status["seconds"] == pytest.approx(2.0) and status["dropped"] == 0
    summary = recorder.stop(wait=True)
    assert summary["ticks"] == 100 and summary["dropped_ticks"] == 0 and summary["bytes"] > 0
    assert not recorder.status()["recording"]


def test_stop_without_waiting_returns_at_once_and_finishes(recorder, meta):
    episode = recorder.start("async", None, meta)
    for k in range(50):
        recorder.on_tick(synthetic_tick(k))
    summary = recorder.stop(wait=False)
    assert summary["status"] == "finalising" and summary["ticks"] == 50
    # A new episode may start while the previous one is being closed.
    recorder.start("next", None, meta)
    recorder.stop(wait=True)
    assert EpisodeReader(recorder.root / "episodes" / episode).manifest["ticks"] == 50


def test_start_rejects_meta_without_joint_names_or_rate(recorder, meta):
    with pytest.raises(RecordingError, match="joint_names"):
        recorder.start("x", None, {"policy_hz": 50})
    with pytest.raises(RecordingError, match="policy_hz"):
        recorder.start("x", None, {**meta, "policy_hz": 0})
    assert not recorder.is_recording


def test_loop_side_never_raises_and_a_full_queue_drops_and_counts(tmp_path, meta, hold_writer):
    rec = Recorder(tmp_path / "data", RecorderCfg(queue_size=8, flush_interval_s=0.05))
    try:
        rec.start("slow disk", None, meta)
        gate = hold_writer(rec)
        for k in range(40):
            rec.on_tick(synthetic_tick(k))
        rec.on_tick(object())  # a broken record must not raise on the loop side either
        status = rec.status()
        assert status["dropped"] > 0 and status["backlog"] <= 8
        gate.release()
        summary = rec.stop(wait=True)
        assert summary["dropped_ticks"] == status["dropped"]
        # Every tick is written, dropped and counted, or (the broken one) a counted writer error.
        assert summary["ticks"] + summary["dropped_ticks"] + rec.write_errors == 41
        assert rec.write_errors <= 1 and (rec.error is not None) == (rec.write_errors == 1)
    finally:
        rec.close()


def test_a_second_recorder_on_the_same_root_is_refused(recorder):
    with pytest.raises(RecordingError, match="another process"):
        Recorder(recorder.root)


def test_events_are_recorded(recorder, meta):
    episode = recorder.start("recalibrated", None, meta)
    recorder.on_tick(synthetic_tick(0))
    recorder.on_event("calibration", {"scale": 0.8}, time_s=0.0)
    recorder.stop(wait=True)
    events = EpisodeReader(recorder.root / "episodes" / episode).events()
    assert [(e["kind"], e["data"]) for e in events] == [("calibration", {"scale": 0.8})]


def test_episode_json_is_plain_json(recorder, record):
    episode = record(recorder, 3)
    data = json.loads((recorder.root / "episodes" / episode / "episode.json").read_text())
    assert data["format"] == "extremcontrol-episode"
    assert data["columns"]["q"]["shape"] == [29]
