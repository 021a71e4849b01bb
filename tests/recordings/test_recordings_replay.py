"""Replay of a recorded episode's raw input, a report from a recording, and the side-by-side
comparison of two runs (hand-made report dicts until the server runs replays)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from recordings import EpisodeReader, RecordingError
from recordings.compare import compare_reports, episode_report
from recordings.episode_replay import EpisodeReplay
from recordings.synthetic_ticks import raw_payload, synthetic_tick
from server.loop.timing import STAGES


def test_replay_stream_gives_the_recorded_messages_on_their_recorded_clock(recorder, record,
                                                                           calibration):
    episode = record(recorder, 60)
    replay = EpisodeReplay(episode, root=recorder.root)
    assert replay.source == "synthetic" and replay.calibration == calibration
    # The recorded receive times were 1 s + 20 ms · k (synthetic_tick's wall clock).
    assert replay.duration_s == pytest.approx(59 * 0.02) and replay.messages == 60
    assert replay.payloads_until(0.0) == [(0, raw_payload(0))]
    assert replay.payloads_until(0.05) == [(20_000_000, raw_payload(1)),
                                           (40_000_000, raw_payload(2))]
    assert replay.payloads_until(0.05) == []
    rest = replay.payloads_until(100.0)
    assert [p for _, p in rest] == [raw_payload(k) for k in range(3, 60)]
    assert replay.finished


def test_replay_time_zero_is_the_loop_clock_at_start(recorder, meta):
    recorder.start("clock", None, {**meta, "clock_ns": 1_000_000_000 + 10_000_000})
    for k in range(3):
        record = synthetic_tick(k)
        recorder.on_tick(record)
        recorder.on_raw("synthetic", record.wall_ns, raw_payload(k))
    episode = recorder.stop()["episode"]
    replay = EpisodeReplay(episode, root=recorder.root)
    # Message k arrived at 1 s + 20 ms k; the episode started at 1.01 s on the loop's clock.
    assert replay.duration_s == pytest.approx(0.03)
    assert replay.payloads_until(0.0) == [(-10_000_000, raw_payload(0))]
    assert replay.payloads_until(0.01) == [(10_000_000, raw_payload(1))]


def test_replay_offset_and_errors(recorder, record, meta):
    episode = record(recorder, 5)
    replay = EpisodeReplay(recorder.root / "episodes" / episode, offset_s=2.0)
    assert replay.payloads_until(1.99) == []
    assert replay.payloads_until(2.0) == [(2_000_000_000, raw_payload(0))]
    empty = recorder.start("no input", None, meta)
    recorder.on_tick(synthetic_tick(0))
    recorder.stop()
    with pytest.raises(RecordingError, match="no operator messages"):
        EpisodeReplay(empty, root=recorder.root)


@pytest.fixture(scope="module")
def g1_joint_names():
    from sim.model import actuated_joint_names, load_g1_spec

    return actuated_joint_names(load_g1_spec())


def test_episode_report_estimates_the_lag_built_into_the_ticks(recorder, g1_joint_names, meta):
    """Ticks whose robot follows its targets with known lags: the right hand 60 ms behind the
    target, the arm joints 40 ms behind q_t, the frames 3 ms old at the tick. Expected, from how
    the loop's tracker stamps samples (robot state and its target at the tick start, operator
    frames at their receive time): end to end 60 + 3 ms, control delay 40 ms."""
    period, omega = 0.02, 2 * np.pi * 0.5
    arms = np.array(["shoulder" in n or "elbow" in n or "wrist" in n for n in g1_joint_names])
    recorder.start("lag", None, {**meta, "joint_names": g1_joint_names,
                                 "tuning": {"omega_n": 10.0, "eta": {"arms": 0.9}}})
    for k in range(800):
        t = k * period
        base = synthetic_tick(k, calibrated_after=0)
        targets = base.target_positions.copy()
        links = base.link_positions.copy()
        targets[3, 0] = 0.3 + 0.1 * np.sin(omega * t)
        links[3, 0] = 0.3 + 0.1 * np.sin(omega * (t - 0.060))
        action = np.where(arms, 0.3 * np.sin(omega * t), 0.0)
        q = np.where(arms, 0.3 * np.sin(omega * (t - 0.040)), 0.0)
        recorder.on_tick(dataclasses.replace(
            base, target_positions=targets, link_positions=links, action=action, q=q,
            errors=np.full((3, 6), 0.02)))
    recorder.stop()
    reader = EpisodeReader(recorder.root / "episodes" / recorder.list_episodes()[-1]["id"])
    report = episode_report(reader)
    assert report["e2e_latency_ms"] == pytest.approx(63.0, abs=3.0)
    assert report["control_delay_ms"] == pytest.approx(40.0, abs=3.0)
    assert report["tracking"] == pytest.approx({"E_pos": 0.02, "E_l_pos": 0.02, "E_l_rot": 0.02})
    # synthetic stage s_i = 0.01 (i + 1) + 1e-5 (k mod 100): median of k mod 100 is 49.5.
    for i, s in enumerate(STAGES):
        assert report["stage_latency_ms"][s]["p50"] == pytest.approx(0.01 * (i + 1) + 49.5e-5)
    assert report["ticks"] == 800 and report["omega_n"] == 10.0


A = {"policy": "ik", "base_mode": "harness", "eta": {"arms": 0.9, "legs": 0.9}, "omega_n": 10.0,
     "policy_hz": 50.0, "duration_s": 20.0, "ticks": 1000, "e2e_latency_ms": 62.5,
     "control_delay_ms": 44.8, "theory_ms": {"e2e": 48.6},
     "tracking": {"E_pos": 0.0123, "E_l_pos": 0.0101, "E_l_rot": 0.0523},
     "stage_latency_ms": {"mapping": {"p50": 0.012, "p99": 0.02, "max": 0.1}},
     "deadline_misses": 0, "safety_holds": 0}
B = {**A, "eta": {"arms": 0.5}, "e2e_latency_ms": 120.0, "control_delay_ms": None,
     "tracking": {"E_pos": 0.0201, "E_l_pos": 0.0150, "E_l_rot": 0.0611}, "deadline_misses": 2}


def test_compare_prints_both_runs_side_by_side():
    text = compare_reports(A, B, labels=("recorded", "eta 0.5"))
    lines = {line.split("  ")[0].strip(): line for line in text.splitlines()}
    header = text.splitlines()[0]
    assert "recorded" in header and "eta 0.5" in header and "B − A" in header
    assert lines["end-to-end latency [ms]"].split()[-3:] == ["62.5", "120.0", "+57.5"]
    assert lines["η (arms)"].split()[-3:] == ["0.90", "0.50", "-0.40"]
    # E_pos in mm, E_l_rot in degrees: 0.0523 rad = 3.00°.
    assert lines["E_pos [mm]"].split()[-3:] == ["12.3", "20.1", "+7.8"]
    assert lines["E_l_rot [deg]"].split()[-3] == "3.00"
    # A missing figure shows as a dash and has no difference.
    assert lines["control delay [ms]"].split()[-2:] == ["44.8", "—"]
    assert lines["mapping p50/p99 [ms]"].split()[-2:] == ["0.012/0.020", "0.012/0.020"]
    assert lines["deadline misses"].split()[-3:] == ["0", "2", "+2"]
    assert lines["policy"].split()[-2:] == ["ik", "ik"]
    assert "—" in lines["ingest_wait p50/p99 [ms]"]
