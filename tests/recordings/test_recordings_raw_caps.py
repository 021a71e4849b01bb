"""The raw-input tap's caps (RecorderCfg.raw_*): a real FrameStore, tapped by a real recorder,
flooded in real time with 1 MB garbage and small garbage among valid frames. The raw input on
disk stays within the token bucket's budget, every valid frame is kept, rejected payloads are
stored truncated and counted, and the episode replays with every truncated payload rejected."""

from __future__ import annotations

import json
import os
import random
import time

import pytest

pytest.importorskip("server.operators.streams")

from recordings import EpisodeReader, Recorder, RecorderCfg  # noqa: E402
from recordings.episode_replay import EpisodeReplay  # noqa: E402
from recordings.raw_input import TRUNCATION_MARK, read_raw_input  # noqa: E402
from recordings.recorder import _line_cost  # noqa: E402
from recordings.synthetic_ticks import synthetic_joint_names  # noqa: E402
from server.io.ingest import FrameStore  # noqa: E402
from server.io.wire import MAX_PAYLOAD_BYTES  # noqa: E402
from server.operators.streams import SyntheticStream  # noqa: E402
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator  # noqa: E402

MB = 1 << 20
OPERATOR = SyntheticOperator(HumanBody(), MotionCfg(motion="reach", calibration_s=0.2))
META = {"joint_names": synthetic_joint_names(), "policy_hz": 50.0, "policy": "ik",
        "base_mode": "harness", "timestep": 0.001, "source": "flood"}
FRAMES, BIG, SMALL_PER_FRAME, RATE_HZ = 240, 200, 20, 120.0  # 2 s of input

CAPS = {
    # The defaults: only the truncation bites (the garbage's heads are far below 4 MiB/s).
    "default": RecorderCfg(flush_interval_s=0.1),
    # Tight: ~1.7 MB/s of small garbage against a 256 KiB/s budget, valid frames ~120 KB/s.
    "tight": RecorderCfg(flush_interval_s=0.1, raw_input_bytes_per_s=256 * 1024,
                         raw_input_burst_bytes=32 * 1024, raw_payload_max_bytes=4096),
}


def _flood(store: FrameStore) -> tuple[list[bytes], int]:
    """Feed the store in real time; returns the valid payloads sent and the number of others."""
    rng = random.Random(7)
    base = os.urandom(MB)
    stream = SyntheticStream(OPERATOR, source="flood", rate_hz=RATE_HZ)
    valid, others = [], 0
    start = time.monotonic()
    for n in range(FRAMES):
        delay = start + n / RATE_HZ - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        payload = stream.payload(n)
        assert store.receive(payload) is not None
        valid.append(payload)
        if n < BIG:
            # 1 MB of garbage: random bytes, or a valid frame padded far past the size limit
            # (its head is the start of a JSON frame).
            big = base[n:] + base[:n] if n % 2 else payload + b" " * MB
            assert store.receive(big) is None
            others += 1
        for _ in range(SMALL_PER_FRAME):
            assert store.receive(rng.randbytes(rng.randrange(1, 200))) is None
            others += 1
    return valid, others


@pytest.fixture(scope="module", params=sorted(CAPS))
def flooded(request, tmp_path_factory):
    cfg = CAPS[request.param]
    root = tmp_path_factory.mktemp(f"caps-{request.param}") / "data"
    store = FrameStore(stale_after_s=1.0)
    with Recorder(root, cfg) as recorder:
        store.add_tap(recorder.tap)
        episode = recorder.start("flood", None, META)
        valid, others = _flood(store)
        status = recorder.status()
        summary = recorder.stop(wait=True)
    assert store.tap_errors == 0
    return {"name": request.param, "cfg": cfg, "valid": valid, "others": others,
            "status": status, "summary": summary,
            "reader": EpisodeReader(root / "episodes" / episode)}


def _lines(reader: EpisodeReader) -> list[dict]:
    with open(reader.raw_path, "rb") as f:
        return [json.loads(line) for line in f][1:]


def test_raw_input_on_disk_stays_within_the_budget(flooded):
    cfg, reader = flooded["cfg"], flooded["reader"]
    entries = list(read_raw_input(reader.raw_path))
    with open(reader.raw_path, "rb") as f:
        header = len(f.readline())
    body = reader.raw_path.stat().st_size - header
    span_s = (entries[-1][0] - entries[0][0]) * 1e-9
    # The bucket starts full and refills at the rate on the receive clock.
    assert body <= cfg.raw_input_burst_bytes + cfg.raw_input_bytes_per_s * span_s
    assert body < 2 * MB  # of the ~200 MB sent
    # Every message is stored or counted as dropped.
    summary = flooded["summary"]
    assert len(entries) + summary["raw_dropped"] == len(flooded["valid"]) + flooded["others"]
    if flooded["name"] == "tight":
        assert summary["raw_dropped"] > 1000  # the small garbage is over the budget
    else:
        assert summary["raw_dropped"] == 0


def test_every_valid_frame_is_kept_and_rejected_ones_are_truncated_and_counted(flooded):
    reader, summary, cfg = flooded["reader"], flooded["summary"], flooded["cfg"]
    valid = set(flooded["valid"])
    kept = [p for _, p in read_raw_input(reader.raw_path) if p in valid]
    assert kept == flooded["valid"]  # all of them, in order: garbage never starves them
    truncated = [line for line in _lines(reader) if "truncated" in line]
    assert summary["raw_truncated"] == len(truncated) > 0
    assert all(line["truncated"] >= MB for line in truncated)
    for _, payload in read_raw_input(reader.raw_path):
        assert len(payload) <= max(MAX_PAYLOAD_BYTES, cfg.raw_rejected_keep_bytes + 1)
    if flooded["name"] == "default":
        assert summary["raw_truncated"] == BIG
    # Counted in the recorder's status while recording, and in the episode itself.
    status = flooded["status"]
    assert status["raw_truncated"] > 0 and status["raw_dropped"] == summary["raw_dropped"]
    event = reader.events()[-1]
    assert event["kind"] == "raw_input_limited"
    assert event["data"]["raw_truncated"] == summary["raw_truncated"]
    assert event["data"]["raw_dropped"] == summary["raw_dropped"]


def test_the_flooded_episode_replays_with_every_truncated_payload_rejected(flooded):
    reader = flooded["reader"]
    replay = EpisodeReplay(reader.folder)
    assert replay.source == "flood"
    store = FrameStore(stale_after_s=1.0)
    outcomes = [(payload, store.receive(payload, stamp))
                for stamp, payload in replay.payloads_until(replay.duration_s + 1.0)]
    assert replay.finished
    accepted = [payload for payload, frame in outcomes if frame is not None]
    assert accepted == flooded["valid"]
    cut = [payload for payload, frame in outcomes if payload.endswith(TRUNCATION_MARK)
           and len(payload) == flooded["cfg"].raw_rejected_keep_bytes + 1]
    assert len(cut) == flooded["summary"]["raw_truncated"]
    assert store.rejected()["malformed"] == len(outcomes) - len(accepted)


def test_a_truncated_head_that_alone_would_be_a_valid_frame_is_still_rejected(tmp_path):
    # Kept heads of 4 KiB hold a whole frame: padded past the size limit, live rejects it.
    cfg = RecorderCfg(flush_interval_s=0.05, raw_rejected_keep_bytes=4096)
    frame = SyntheticStream(OPERATOR, source="pad").payload(3)
    padded = frame + b" " * MAX_PAYLOAD_BYTES
    store = FrameStore()
    with Recorder(tmp_path / "data", cfg) as recorder:
        store.add_tap(recorder.tap)
        episode = recorder.start("pad", None, {**META, "source": "pad"})
        assert store.receive(padded) is None
        summary = recorder.stop(wait=True)
    assert summary["raw_truncated"] == 1
    [(_, stored)] = list(read_raw_input(recorder.root / "episodes" / episode / "raw_input.jsonl"))
    assert stored == padded[:4096] + TRUNCATION_MARK
    assert FrameStore().receive(stored[:-1]) is not None  # the head alone would pass
    replayed = FrameStore()
    assert replayed.receive(stored) is None and replayed.rejected()["malformed"] == 1


def test_the_queue_holds_a_bounded_number_of_raw_bytes_when_the_disk_is_stuck(tmp_path,
                                                                            hold_writer):
    cfg = RecorderCfg(flush_interval_s=0.05, raw_queue_bytes=512 * 1024)
    rec = Recorder(tmp_path / "data", cfg)
    try:
        rec.start("stuck disk", None, META)
        gate = hold_writer(rec)
        payload = b"{" + b" " * 60_000 + b"}"  # an accepted-size payload
        for k in range(40):  # 1 s apart: the bucket is never the limit here
            rec.on_raw("big", k * 1_000_000_000, payload)
            assert rec._queue.raw_bytes <= cfg.raw_queue_bytes
        status = rec.status()
        assert status["raw_dropped"] >= 40 - cfg.raw_queue_bytes // len(payload) - 1
        assert status["raw_dropped_bytes"] == status["raw_dropped"] * len(payload)
        gate.release()
        summary = rec.stop(wait=True)
        assert summary["raw_dropped"] == status["raw_dropped"]
        lines = list(read_raw_input(rec.root / "episodes" / summary["episode"]
                                    / "raw_input.jsonl"))
        assert len(lines) == 40 - summary["raw_dropped"] and rec.write_errors == 0
    finally:
        rec.close()


def test_the_bucket_refills_on_the_receive_clock_and_only_forward(tmp_path):
    # 1 KiB payloads every 1 ms of receive time = ~1.4 MB/s of lines against 256 KiB/s.
    cfg = RecorderCfg(raw_input_bytes_per_s=256 * 1024, raw_input_burst_bytes=200_000)
    assert _line_cost(1024) <= 1500
    payload = b"x" * 1024
    with Recorder(tmp_path / "data", cfg) as rec:
        rec.start("rate", None, META)
        for k in range(4000):  # 4 s of receive time
            rec.on_raw("r", k * 1_000_000, payload)
        kept = 4000 - rec.status()["raw_dropped"]
        budget = cfg.raw_input_burst_bytes + cfg.raw_input_bytes_per_s * 4.0
        assert kept * _line_cost(1024) <= budget
        assert kept * _line_cost(1024) >= 0.9 * budget
        # Time going backwards (or standing still) refills nothing.
        before = rec.status()["raw_dropped"]
        for _ in range(100):
            rec.on_raw("r", 0, payload)
        assert rec.status()["raw_dropped"] == before + 100
        rec.stop(wait=True)


@pytest.mark.parametrize("kwargs, message", [
    ({"raw_input_bytes_per_s": 0}, "raw_input_bytes_per_s"),
    ({"raw_input_burst_bytes": 1000}, "raw_input_burst_bytes"),
    ({"raw_rejected_keep_bytes": -1}, "raw_rejected_keep_bytes"),
    ({"raw_queue_bytes": 1000}, "raw_queue_bytes"),
])
def test_caps_that_could_never_store_a_frame_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RecorderCfg(**kwargs)
