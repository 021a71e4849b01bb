"""Panel read-outs: units converted, the right numbers in the right places, nothing invented."""

from __future__ import annotations

import math

import pytest

from console.format import (
    activity_line,
    calibration_line,
    calibration_markdown,
    episodes_markdown,
    export_markdown,
    fmt_elapsed,
    health_markdown,
    latency_tracking_markdown,
    recorder_markdown,
    stage_table,
    status_line,
)
from console.panels.tuning_panel import in_force, indirect_label, staged_changes
from controller.calibration import calibrate
from server.io.stream_health import StreamHealth
from server.loop.status import calibration_summary
from server.loop.tuning import Tuning, updated
from server.operators.synthetic_operator import HumanBody, SyntheticOperator


@pytest.fixture(scope="module")
def summary(robot_calibration):
    body = HumanBody(height_m=1.80, arm_length_m=0.70)
    positions, quats = SyntheticOperator(body).link_poses(0.0)  # starts in the calibration pose
    return calibration_summary(calibrate(positions, quats, robot_calibration))


def test_calibration_shows_anthropometrics_and_scales(summary):
    text = calibration_markdown(summary, "alice")
    assert "Calibration **alice**" in text
    zh, zr = summary["human_pelvis_height"], summary["robot_pelvis_height"]
    # The scale is the pelvis height ratio (Sec. II-B), recomputed here from the two heights.
    assert f"s = {zr / zh:.3f}" in text
    assert f"| pelvis height | {zh:.3f} m | {zr:.3f} m |" in text
    hl, hr = summary["human_arm_lengths"]
    rl, _ = summary["robot_arm_lengths"]
    assert f"| left arm | {hl:.3f} m | {rl:.3f} m | {rl / hl:.3f} |" in text
    # The synthetic operator's arms are 0.70 m from shoulder joint to hand tracker.
    assert hl == pytest.approx(0.70, abs=0.05) and hr == pytest.approx(0.70, abs=0.05)
    assert "shoulder (y, z)" in text


def test_no_calibration_says_so():
    assert calibration_markdown(None, None) == "Not calibrated yet."


def test_stage_table_in_milliseconds_and_only_stages_that_ran():
    summary = {"mapping": {"p50": 0.0123, "p99": 0.0456, "max": 0.1, "count": 10},
               "policy": {"p50": float("nan"), "p99": float("nan"), "max": float("nan"),
                          "count": 0}}
    text = stage_table(summary, "last 10 s")
    assert "| mapping | 0.012 ms | 0.046 ms | 0.100 ms |" in text
    assert "policy" not in text
    assert "no ticks" in stage_table({"policy": summary["policy"]}, "x")


def test_latency_next_to_tracking_with_units():
    status = {"latency": {"e2e_ms": 47.25, "control_delay_ms": None},
              "tracking": {"E_pos": 0.0123, "E_l_pos": 0.0041, "E_l_rot": math.radians(2.0)},
              "rtf": 0.99712, "deadline_misses": 4, "stalls": 1, "ticks": 900}
    text = latency_tracking_markdown(status)
    assert "**47.2 ms**" in text and "| control delay | – |" in text
    # With the estimator's blocks: the value's confidence and window, or why there is none.
    estimates = {"end_to_end": {"value_ms": 47.25, "window_s": 9.98, "confidence": 0.934,
                                "reason": None},
                 "control_delay": {"value_ms": None, "window_s": 10.0, "confidence": 0.12,
                                   "reason": "operator idle: hand moved 4 mm in the last 10 s"}}
    rich = latency_tracking_markdown({**status, "latency": {**status["latency"],
                                                            "estimates": estimates}})
    assert "**47.2 ms** (confidence 0.93, last 10 s)" in rich
    assert "| control delay | no estimate: operator idle: hand moved 4 mm in the last 10 s |" \
        in rich
    # A negative number (as the loco-ik walk once reported) is never shown as a latency.
    negative = latency_tracking_markdown({**status, "latency": {"e2e_ms": -147.6,
                                                                "control_delay_ms": -6.4}})
    assert "-147" not in negative and "-6.4" not in negative
    assert negative.count("no estimate: not a positive delay") == 2
    assert "12.3 mm" in text and "4.1 mm" in text and "(2.0°)" in text
    assert "0.997" in text and "| missed deadlines | 4 (stalls 1, ticks 900) |" in text
    assert "| scheduling | – |" in text
    fifo = {**status, "scheduling": {"policy": "fifo", "loop_priority": 20}}
    assert "| scheduling | real-time (SCHED_FIFO 20) |" in latency_tracking_markdown(fifo)
    denied = {**status, "scheduling": {"policy": "normal", "reason": "SCHED_FIFO not permitted"}}
    assert "normal – SCHED_FIFO not permitted" in latency_tracking_markdown(denied)


def test_stream_health_rows_and_rejections_by_cause():
    health = {"mocap": StreamHealth(source="mocap", frames=1200, rate_hz=119.8, jitter_ms=0.42,
                                    age_ms=3.0, last_seq=1199, stale=False,
                                    rejected={"non_finite": 2}),
              "old": StreamHealth(source="old", frames=5, rate_hz=0.0, jitter_ms=0.0,
                                  age_ms=math.inf, last_seq=4, stale=True)}
    text = health_markdown(health, {"non_finite": 2, "malformed": 0}, active="mocap")
    assert "| **mocap** | 119.8 Hz | 0.42 ms | 3 ms | 1200 | 2 |" in text
    assert "| old ⚠ stale | 0.0 Hz | 0.00 ms | – | 5 | 0 |" in text
    assert text.endswith("Rejected frames by cause: non_finite 2")
    assert "none" in health_markdown({}, {"malformed": 0}, active="x")


def test_status_line_names_state_reason_policy_and_source():
    line = status_line("hold", "operator stream stale",
                       {"policy": "ik", "base_mode": "harness", "source": "synthetic"})
    assert line == ("⚠ **hold** — operator stream stale · policy ik (harness) · "
                    "source synthetic")
    # With the stream health: the source's rate, or how long it has been silent.
    live = StreamHealth(source="mocap", frames=100, rate_hz=119.8, jitter_ms=0.4, age_ms=3.0,
                        last_seq=99, stale=False)
    silent = StreamHealth(source="mocap", frames=100, rate_hz=0.0, jitter_ms=0.0, age_ms=2100.0,
                          last_seq=99, stale=True)
    status = {"policy": "ik", "base_mode": "harness", "source": "mocap"}
    assert status_line("running", "", status, {"mocap": live}).endswith("source mocap 120 Hz")
    assert status_line("hold", "", status, {"mocap": silent}).endswith(
        "source mocap ⚠ stale (no frame for 2.1 s)")


def test_tuning_fields_in_force_and_only_real_edits_are_staged():
    tuning = updated(Tuning(), eta_arms=0.5, omega_n=12.0).as_dict()
    current = in_force(tuning)
    assert current == {"omega_n": 12.0, "zeta": 1.0, "eta_arms": 0.5, "eta_legs": 0.9,
                       "eta_waist": 0.9, "eta_indirect": 0.0}
    edited = {**current, "eta_legs": 0.3, "omega_n": 12.0 + 1e-12}
    assert staged_changes(edited, current) == {"eta_legs": 0.3}
    assert indirect_label(0.0).startswith("fixed")
    assert indirect_label(0.25) == "overridden: η = 0.25"


def test_episode_table_newest_first_with_time_task_and_length():
    start = 1_765_000_000.0
    episodes = [{"id": "ep1", "task": "pick", "duration_s": 3.0, "status": "finished",
                 "started_unix_s": start, "dropped_ticks": 0},
                {"id": "ep2", "task": "a|b", "duration_s": None, "status": "recording",
                 "started_unix_s": start + 60.0}]
    rows = [line for line in episodes_markdown(episodes).split("\n") if line.startswith("| ")]
    assert rows[0].startswith("| started")
    # Newest first; a "|" in a task cannot break the table; an unknown length shows "–".
    assert rows[1].endswith("| a/b | – | recording | ep2 |")
    assert rows[2].endswith("| pick | 3.0 s | finished | ep1 |")
    assert "no episodes" in episodes_markdown(None).lower()


def test_recorder_and_export_in_words_never_a_python_repr():
    recording = {"recording": True, "episode": "20261216-120000-abc", "task": "lift the box",
                 "ticks": 612, "seconds": 72.4, "dropped": 0, "bytes": 2_500_000, "backlog": 0,
                 "error": None, "raw_dropped": 0, "raw_dropped_bytes": 0, "raw_truncated": 0}
    idle = {**recording, "recording": False, "episode": None, "task": None, "seconds": 0.0}
    exporting = {"out": "/d/lerobot-1", "state": "exporting",
                 "progress": {"episode": 2, "episodes": 3, "stage": "rendering video",
                              "frames_done": 450, "frames_total": 900}}
    done = {"out": "/d/lerobot-1", "state": "done", "episodes": 3, "frames": 900, "video": True}
    texts = [recorder_markdown(recording), recorder_markdown(idle), export_markdown(exporting),
             export_markdown(done), export_markdown({"state": "failed", "error": "disk full"}),
             activity_line({"recording": recording, "export": exporting,
                            "commands": {"preparing": ["policy loco-ik"]}})]
    for text in texts:
        assert "{'" not in text and "None" not in text and "}" not in text, text
    assert "● **REC** 1:12" in texts[0] and "lift the box" in texts[0]
    assert texts[1].startswith("○ not recording")
    assert "episode 2 of 3, rendering video · 50 % (450/900 frames)" in texts[2]
    assert texts[3].startswith("✔ **exported** 3 episodes, 900 frames with video to `/d/lerobot-1`")
    assert "disk full" in texts[4]
    assert "● **REC** 1:12" in texts[5] and "switching to policy loco-ik" in texts[5]
    assert "exporting a dataset 50 %" in texts[5]
    assert fmt_elapsed(3725.0) == "1:02:05" and fmt_elapsed(None) == "–"


def test_calibration_line_says_who_and_when_or_what_to_do():
    assert "not calibrated" in calibration_line({"calibrated": False}, 10.0, 1e9)
    status = {"calibrated": True, "calibration_name": "alice",
              "calibration_origin": {"at_s": 40.0, "source": "mocap", "frames": 60}}
    # Calibrated 90 s of (real-time) simulation ago: the wall clock then is now − 90 s.
    line = calibration_line(status, 130.0, 1_765_000_090.0)
    assert "**alice**" in line and "(1:30 ago)" in line and "from mocap, 60 frames" in line


