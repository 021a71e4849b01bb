"""The recorder on the real loop: record a lock-step run through `attach`, then replay the
episode into a fresh loop with its recorded calibration and check that every replayed tick maps
the same operator frames to the same targets as the recorded tick did.

Needs the server's input side (server.operators.streams, server.io.ingest); skipped where it is
missing.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("server.operators.streams")

from controller.calibration import MappingCalibration  # noqa: E402
from recordings import EpisodeReader, Recorder, attach  # noqa: E402
from recordings.compare import compare_reports  # noqa: E402
from recordings.episode_replay import EpisodeReplay  # noqa: E402
from recordings.replay_compare import replay_episode  # noqa: E402
from server.errors import CommandRejected  # noqa: E402
from server.io.ingest import FrameStore  # noqa: E402
from server.loop import commands as cmd  # noqa: E402
from server.loop.teleop_loop import LoopCfg, TeleopLoop  # noqa: E402
from server.operators.streams import SyntheticStream  # noqa: E402
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator  # noqa: E402


def _synthetic_loop() -> TeleopLoop:
    cfg = LoopCfg(realtime=False, source="synthetic")
    stream = SyntheticStream(SyntheticOperator(HumanBody(), MotionCfg(motion="reciprocate")),
                             source="synthetic", rate_hz=120.0)
    return TeleopLoop(cfg, FrameStore(stale_after_s=cfg.safety.stale_after_s), stream=stream)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("integration") / "data"
    loop = _synthetic_loop()
    with Recorder(root) as recorder:
        attach(loop, recorder)
        # The loop calibrates 1 s after the first frame and engages softly over the next 2 s:
        # the episode starts engaged, its targets the mapped ones.
        loop.run_lockstep(3.2)
        started = loop.submit(cmd.Recording("start", task="reciprocate"))
        first_tick = loop.ticks + 1
        loop.run_lockstep(3.5)
        retuned = loop.submit(cmd.SetTuning(eta=0.8))  # mid-episode: an event, and the gains
        loop.run_lockstep(0.5)
        stopped = loop.submit(cmd.Recording("stop"))
        loop.run_lockstep(0.04)
        bad = loop.submit(cmd.Recording("pause"))
        loop.run_lockstep(0.02)
    return {"root": root, "loop": loop, "start": started.result(0), "stop": stopped.result(0),
            "bad": bad, "first_tick": first_tick, "retuned": retuned.result(0)}


@pytest.mark.slow
def test_a_lockstep_run_is_recorded_through_attach(recorded):
    loop, start = recorded["loop"], recorded["start"]
    assert start["status"] == "recording" and recorded["stop"]["status"] == "finalising"
    with pytest.raises(CommandRejected, match="unknown recording action"):
        recorded["bad"].result(0)
    reader = EpisodeReader(recorded["root"] / "episodes" / start["episode"])
    assert reader.status == "finished" and reader.task == "reciprocate"
    assert reader.num_ticks == 200  # 4 s at 50 Hz
    assert reader.calibration == loop.calibration.to_dict()
    assert reader.joint_names == list(loop.sim.joint_names)
    assert reader.meta["policy"] == loop.policy.name and reader.meta["policy_hz"] == 50.0
    got = reader.arrays(["tick", "safety", "frame_seq", "target_positions"])
    np.testing.assert_array_equal(got["tick"], np.arange(200) + recorded["first_tick"])
    assert set(got["safety"]) == {"running"}
    # 120 Hz input for 4 s, every message in the raw stream.
    assert abs(reader.manifest["raw_messages"] - 480) <= 3
    assert reader.manifest["raw_by_source"] == {"synthetic": reader.manifest["raw_messages"]}
    # The tuning change is an event of the episode, and the per-tick η follows it.
    (event,) = [e for e in reader.events() if e["kind"] == "tuning"]
    assert event["data"] == recorded["retuned"] and event["data"]["eta"]["arms"] == 0.8
    rows = reader.arrays(["eta", "time_s"])
    arms = [i for i, n in enumerate(reader.joint_names) if "shoulder" in n or "elbow" in n]
    changed = int(np.argmax(rows["eta"][:, arms[0]] != rows["eta"][0, arms[0]]))
    assert rows["eta"][0, arms[0]] == 0.9 and (rows["eta"][changed:, arms] == 0.8).all()
    assert rows["time_s"][changed] == event["time_s"]  # the first tick under the new tuning


@pytest.mark.slow
def test_the_replay_maps_the_recorded_frames_exactly(recorded):
    reader = EpisodeReader(recorded["root"] / "episodes" / recorded["start"]["episode"])
    replay = EpisodeReplay(reader.folder)
    cfg = LoopCfg(realtime=False, source=replay.source, auto_calibrate_after_s=None,
                  base_mode=reader.meta["base_mode"], engage_s=0.0)  # recorded engaged
    loop = TeleopLoop(cfg, FrameStore(stale_after_s=cfg.safety.stale_after_s), stream=replay)
    loop._set_calibration(MappingCalibration.from_dict(replay.calibration), "recorded")
    replayed = []
    loop.listeners.append(replayed.append)
    loop.run_lockstep(reader.num_ticks / 50.0)
    recorded_rows = reader.arrays(["frame_seq", "target_positions", "target_quats"])
    assert len(replayed) == reader.num_ticks
    for j, tick in enumerate(replayed):
        # The same frame reached the same tick, and mapped to the same targets.
        assert (tick.frame.seq if tick.frame is not None else -1) == recorded_rows["frame_seq"][j]
        np.testing.assert_array_equal(tick.target_positions, recorded_rows["target_positions"][j])
        np.testing.assert_array_equal(tick.target_quats, recorded_rows["target_quats"][j])


@pytest.mark.slow
def test_replay_under_other_gains_and_compare(recorded):
    episode, root = recorded["start"]["episode"], recorded["root"]
    same = replay_episode(episode, root)
    lower = replay_episode(episode, root, eta=0.3)
    assert same["ticks"] == lower["ticks"] == 200 and lower["eta"]["arms"] == 0.3
    # Less feedforward, more control delay (the paper's Eq. for ℓ ≈ 2(1 − η)/ω_n).
    assert lower["control_delay_ms"] > same["control_delay_ms"]
    text = compare_reports(same, lower, labels=("as recorded", "eta 0.3"))
    assert "control delay [ms]" in text and "0.30" in text
