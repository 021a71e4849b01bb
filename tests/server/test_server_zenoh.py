"""Real zenoh sessions on loopback, on random free ports: in one process and across processes."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

from server.io.ingest import FrameStore, ZenohIngest
from server.io.replay_format import ReplayWriter
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint, input_key
from server.operators.streams import SyntheticStream, ZenohPublisherThread
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

ROOT = pathlib.Path(__file__).resolve().parents[2]
OPERATOR = SyntheticOperator(HumanBody(), MotionCfg(motion="reach", calibration_s=0.2))


def wait_until(condition, timeout_s=10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


def test_a_publisher_session_feeds_the_listening_server_session():
    endpoint = free_tcp_endpoint()
    store = FrameStore()
    stream = SyntheticStream(OPERATOR, source="live", rate_hz=120.0)
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])) as ingest:
        with ZenohPublisherThread(stream, ZenohCfg.publisher(endpoint), duration_s=1.0,
                                  wait_for_subscriber_s=10.0) as publisher:
            assert publisher.matched
            assert publisher.join(30.0)
        # Express publishing drops rather than queues when this machine is overloaded.
        assert wait_until(lambda: store.accepted() >= 0.8 * publisher.sent)
    # Message n is n / 120 s into the stream: 1 s holds 0..120 (minus those skipped if this
    # machine stalled for two periods).
    assert publisher.sent + publisher.skipped == 121
    frame = store.latest("live")
    assert frame.seq >= 100 and ingest.samples == store.accepted()
    assert sum(store.rejected().values()) == 0
    positions, _ = OPERATOR.link_poses(frame.seq / 120.0)
    np.testing.assert_allclose(frame.positions, positions, atol=1e-12)
    # Stamped with the send deadline on the shared monotonic clock, so it precedes arrival.
    assert 0 < frame.receive_ns - frame.capture_ns


def test_bad_payloads_over_zenoh_are_counted_and_the_stream_goes_stale():
    import zenoh

    endpoint = free_tcp_endpoint()
    store = FrameStore(stale_after_s=0.2)
    stream = SyntheticStream(OPERATOR, source="good")
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])):
        session = ZenohCfg.publisher(endpoint).open()
        try:
            pub = session.declare_publisher(input_key("good"))
            assert wait_until(lambda: pub.matching_status.matching)
            pub.put(b"\x00not json")
            pub.put(stream.payload(0))
            session.put(input_key("other"), stream.payload(1))  # source 'good' on other's key
            pub.put(stream.payload(0))  # a repeat
            assert wait_until(lambda: sum(store.rejected().values()) == 3)
            assert isinstance(pub, zenoh.Publisher)
        finally:
            session.close()
        rejected = store.rejected()
        assert rejected["malformed"] == 2 and rejected["out_of_order"] == 1
        assert store.latest("good").seq == 0
        assert wait_until(lambda: store.is_stale("good"))
        assert store.health()["good"].stale


def test_a_listen_endpoint_in_use_is_a_clear_error():
    endpoint = free_tcp_endpoint()
    with ZenohIngest(FrameStore(), ZenohCfg(listen=[endpoint])):
        with pytest.raises(ValueError, match="cannot open a zenoh session"):
            ZenohCfg(listen=[endpoint]).open()


def test_a_zenoh_config_file_replaces_the_defaults(tmp_path):
    endpoint = free_tcp_endpoint()
    path = tmp_path / "zenoh.json5"
    path.write_text(json.dumps({"mode": "peer", "listen": {"endpoints": [endpoint]},
                                "scouting": {"multicast": {"enabled": False}}}))
    store = FrameStore()
    with ZenohIngest(store, ZenohCfg(config_file=str(path), listen=[])):
        stream = SyntheticStream(OPERATOR, source="cfg")
        with ZenohPublisherThread(stream, ZenohCfg.publisher(endpoint), duration_s=0.1,
                                  wait_for_subscriber_s=10.0) as publisher:
            publisher.join(30.0)
        assert wait_until(lambda: store.latest("cfg") is not None)
    with pytest.raises(FileNotFoundError):
        ZenohCfg(config_file=str(tmp_path / "missing.json5")).open()


def _publish_cli(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "server.cli", "publish", "--quiet", *args],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


@pytest.mark.slow
def test_the_publish_command_in_another_process_drives_the_server():
    endpoint = free_tcp_endpoint()
    store = FrameStore()
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])):
        proc = _publish_cli("--source", "vr", "--style", "steamvr", "--motion", "reach",
                            "--rate", "60", "--duration", "1", "--connect", endpoint,
                            "--height", "1.8", "--arm-length", "0.7")
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        summary = json.loads(out.strip().splitlines()[-1])
        assert summary["matched"] and summary["key"] == "extremcontrol/g1/input/vr"
        # Express publishing drops rather than queues when the machine is loaded: most arrive.
        assert wait_until(lambda: store.accepted() >= 0.8 * summary["sent"])
    assert summary["sent"] + summary["skipped"] == 61  # n / 60 s <= 1 s for n = 0..60
    frame = store.latest("vr")
    assert frame.style == "steamvr" and frame.seq >= 48
    # The other process's operator: 1.8 m tall, 0.7 m arms, in the calibration pose at t = 0..2 s.
    operator = SyntheticOperator(HumanBody(height_m=1.8, arm_length_m=0.7),
                                 MotionCfg(motion="reach"))
    positions, _ = operator.link_poses(frame.seq / 60.0)
    np.testing.assert_allclose(frame.positions[[0, 2, 3, 4, 5]], positions[[0, 2, 3, 4, 5]],
                               atol=1e-9)


@pytest.mark.slow
def test_the_publish_command_plays_a_replay_file(tmp_path):
    path = tmp_path / "take.jsonl"
    stream = SyntheticStream(OPERATOR, source="take")
    with ReplayWriter(path) as writer:
        for n in range(30):
            writer.write(n * 10_000_000, stream.payload(n))  # 100 Hz as recorded
    endpoint = free_tcp_endpoint()
    store = FrameStore()
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])):
        proc = _publish_cli("--replay", str(path), "--source", "retake", "--connect", endpoint)
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        summary = json.loads(out.strip().splitlines()[-1])
        assert wait_until(lambda: store.accepted() >= 0.8 * summary["sent"])
    assert summary["sent"] + summary["skipped"] == 30
    assert store.latest("retake").seq >= 24 and store.sources() == ["retake"]


def test_publish_command_errors_are_one_line(capsys):
    from server.cli.main import main

    assert main(["publish", "--quiet", "--source", "bad/id", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "source id" in err and "Traceback" not in err


def test_send_stamps_are_patched_in_just_before_the_put():
    endpoint = free_tcp_endpoint()
    store = FrameStore()
    gaps = []
    store.add_tap(lambda _p, receive_ns, frame: frame and gaps.append(
        (receive_ns - frame.capture_ns, frame.seq)))
    stream = SyntheticStream(OPERATOR, source="stamped", rate_hz=200.0)
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])):
        with ZenohPublisherThread(stream, ZenohCfg.publisher(endpoint), duration_s=0.2,
                                  stamp="send", wait_for_subscriber_s=10.0) as publisher:
            publisher.join(30.0)
        assert wait_until(lambda: store.accepted() >= 0.8 * publisher.sent)  # drops under load
    start = min(f for f, _ in gaps)
    assert start > 0 and sum(store.rejected().values()) == 0
    # The placeholder was replaced by a monotonic reading: left in (2^62 ns) the gap would be
    # negative; stream time (n / rate, 0..0.2 s) would make it the machine's whole uptime.
    assert all(0 < gap < 10**9 for gap, _ in gaps)


def test_the_ingest_benchmark_prints_the_promised_json(tmp_path):
    from server.cli.main import main

    path = tmp_path / "bench.json"
    assert main(["bench", "ingest", "--frames", "20", "--latency-s", "0.3",
                 "--no-cross-process", "--json", str(path)]) == 0
    result = json.loads(path.read_text())
    for style in ("optitrack", "steamvr"):
        cost = result["ingest"][style]["receive_us"]
        assert 0 < cost["median"] <= cost["p99"] <= cost["max"]
    for stamp in ("send", "deadline"):
        latency = result["zenoh_latency_in_process"][stamp]
        assert latency["messages"] > 10 and 0 < latency["median_ms"] <= latency["p99_ms"]
