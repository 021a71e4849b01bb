"""Synthetic and replayed streams in lock-step, and the replay file format."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from server.io.ingest import FrameStore
from server.io.replay_format import ReplayWriter, read_replay, read_replay_header
from server.operators.streams import ReplayStream, SyntheticStream
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

OPERATOR = SyntheticOperator(HumanBody(height_m=1.6), MotionCfg(motion="reciprocate"))


def test_lock_step_yields_each_message_once_at_n_over_rate():
    stream = SyntheticStream(OPERATOR, rate_hz=120.0)
    first = stream.payloads_until(0.0)
    assert [c for c, _ in first] == [0]
    batch = stream.payloads_until(0.02)  # 50 Hz policy tick: messages 1 and 2 (8.3, 16.7 ms)
    assert [c for c, _ in batch] == [8_333_333, 16_666_667]
    assert stream.payloads_until(0.02) == []
    rest = stream.payloads_until(1.0)
    assert len(first) + len(batch) + len(rest) == 121  # n / 120 <= 1 s for n = 0..120
    seqs = [json.loads(p)["seq"] for _, p in first + batch + rest]
    assert seqs == list(range(121))


@pytest.mark.parametrize("style,basis", [("optitrack", "motive_yup"), ("optitrack", "zup"),
                                         ("steamvr", "steamvr")])
def test_synthetic_frames_decode_to_the_operators_poses(style, basis):
    stream = SyntheticStream(OPERATOR, style=style, basis=basis, rate_hz=100.0)
    store = FrameStore()
    for capture_ns, payload in stream.payloads_until(4.0):
        assert store.receive(payload, capture_ns) is not None, store.last_rejection()
    frame = store.latest("synthetic")
    assert frame.seq == 400 and frame.style == style
    positions, quats = OPERATOR.tracker_poses(4.0)
    links = [0, 6, 2, 3, 4, 5] if style == "steamvr" else [0, 1, 2, 3, 4, 5]
    np.testing.assert_allclose(frame.positions, positions[links], atol=1e-12)


def test_stream_arguments_are_checked():
    with pytest.raises(ValueError, match="style"):
        SyntheticStream(OPERATOR, style="vicon")
    with pytest.raises(ValueError, match="rate_hz"):
        SyntheticStream(OPERATOR, rate_hz=0.0)
    with pytest.raises(ValueError, match="basis"):
        SyntheticStream(OPERATOR, basis="yup")
    with pytest.raises(ValueError, match="source id"):
        SyntheticStream(OPERATOR, source="a/b")


# ------------------------------------------------------------------ replay files
def _record(path, count=40, source="mocap", start_ns=5_000_000_000, garbage=True):
    stream = SyntheticStream(OPERATOR, source=source)
    written = []
    with ReplayWriter(path, meta={"operator": "test"}) as writer:
        for n in range(count):
            receive_ns, payload = start_ns + n * 8_000_000 + (n % 3) * 1000, stream.payload(n)
            writer.write(receive_ns, payload)
            written.append((receive_ns, payload))
        if garbage:
            writer.write(start_ns + count * 8_000_000, b"not json\n\xff")
            written.append((start_ns + count * 8_000_000, b"not json\n\xff"))
    return written


def test_replay_round_trip_gives_back_the_exact_bytes(tmp_path):
    path = tmp_path / "run.replay.jsonl"
    written = _record(path)
    assert list(read_replay(path)) == written
    assert read_replay_header(path)["meta"] == {"operator": "test"}


def test_a_truncated_last_line_is_ignored(tmp_path):
    path = tmp_path / "run.replay.jsonl"
    written = _record(path, garbage=False)
    data = path.read_bytes()
    last_line_start = data.rstrip(b"\n").rfind(b"\n") + 1
    for cut in (last_line_start + 5, len(data) - 30, len(data) - 1):  # a crash mid-write
        path.write_bytes(data[:cut])
        assert list(read_replay(path)) == written[:-1]


def test_a_corrupt_line_before_the_last_is_an_error(tmp_path):
    path = tmp_path / "run.replay.jsonl"
    _record(path, count=5, garbage=False)
    lines = path.read_bytes().split(b"\n")
    lines[2] = lines[2][:20]
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(ValueError, match="line 3 is corrupt"):
        list(read_replay(path))


def test_the_writer_never_overwrites_and_the_reader_checks_the_header(tmp_path):
    path = tmp_path / "run.replay.jsonl"
    _record(path, count=2)
    with pytest.raises(ValueError, match="exists"):
        ReplayWriter(path)
    other = tmp_path / "other.jsonl"
    other.write_text('{"format": "something-else"}\n')
    with pytest.raises(ValueError, match="not an extremcontrol-replay"):
        list(read_replay(other))


def test_replay_stream_plays_at_recorded_times_relative_to_the_first(tmp_path):
    path = tmp_path / "run.replay.jsonl"
    written = _record(path)
    stream = ReplayStream(path)
    assert stream.source == "mocap" and stream.count == len(written)
    t0 = written[0][0]
    assert stream.duration_s == pytest.approx((written[-1][0] - t0) / 1e9)
    assert stream.rate_hz == pytest.approx(125.0, rel=1e-3)
    got = stream.payloads_until(0.1)  # recorded 8 ms apart (+ a few us): 0, 8, ..., 96 ms
    assert [c for c, _ in got] == [r - t0 for r, _ in written[:13]]
    assert [p for _, p in got] == [p for _, p in written[:13]]


def test_replay_stream_renames_and_selects_sources(tmp_path):
    single = tmp_path / "single.jsonl"
    _record(single, count=3, garbage=False)
    renamed = ReplayStream(single, source="again")
    assert json.loads(renamed.payload(0))["source"] == "again"
    assert FrameStore().receive(renamed.payload(1), 0).source == "again"

    both = tmp_path / "both.jsonl"
    a, b = SyntheticStream(OPERATOR, source="a"), SyntheticStream(OPERATOR, source="b")
    with ReplayWriter(both) as writer:
        for n in range(4):
            writer.write(n * 10, a.payload(n))
            writer.write(n * 10 + 5, b.payload(n))
    with pytest.raises(ValueError, match="holds sources a, b"):
        ReplayStream(both)
    only_b = ReplayStream(both, source="b")
    assert only_b.count == 4 and only_b.time_ns(3) == 30
    assert {json.loads(only_b.payload(n))["source"] for n in range(4)} == {"b"}


def test_a_replay_larger_than_the_cap_is_refused_before_it_is_read(tmp_path):
    from server.operators.streams import MAX_REPLAY_BYTES

    path = tmp_path / "huge.jsonl"
    _record(path, count=3, garbage=False)
    os.truncate(path, MAX_REPLAY_BYTES + 1)  # sparse: no disk used, but a reader would stall
    with pytest.raises(ValueError, match=r"huge.jsonl is 256 MiB; at most 256 MiB plays"):
        ReplayStream(path)
    small = tmp_path / "small.jsonl"
    _record(small, count=3, garbage=False)  # under the cap it plays
    assert ReplayStream(small).count == 3


def test_replay_restamps_capture_time_when_asked(tmp_path):
    path = tmp_path / "run.jsonl"
    _record(path, count=3, garbage=False)
    stream = ReplayStream(path)
    assert json.loads(stream.payload(2, capture_ns=123))["capture_ns"] == 123
    assert json.loads(stream.payload(2))["capture_ns"] == json.loads(
        SyntheticStream(OPERATOR, source="mocap").payload(2))["capture_ns"]


def test_a_writer_tapped_into_the_store_records_raw_input_for_replay(tmp_path):
    path = tmp_path / "raw.jsonl"
    store = FrameStore()
    stream = SyntheticStream(OPERATOR, source="mocap")
    with ReplayWriter(path) as writer:
        store.add_tap(writer.tap)
        for n in range(5):
            store.receive(stream.payload(n), 1000 + n)
        store.receive(b"junk", 2000)
    store.receive(stream.payload(9), 3000)  # after closing: not recorded, no error
    assert store.tap_errors == 0
    recorded = list(read_replay(path))
    assert recorded == [(1000 + n, stream.payload(n)) for n in range(5)] + [(2000, b"junk")]
    # Replayed into a fresh store, the same frames and the same rejection come out.
    again = FrameStore()
    for receive_ns, payload in recorded:
        again.receive(payload, receive_ns)
    assert again.latest("mocap").seq == 4 and again.rejected()["malformed"] == 1
