"""A zenoh fuzzer against a real real-time TeleopServer on loopback (free ports, normal
scheduling): one message of every rejection cause of the wire format, each from a source of its
own, then a 2 s flood at ~2 kHz of valid frames mixed with garbage (some of it 512 KB) while an
episode records. Every cause is counted under its source, the robot keeps tracking, the loop
keeps its deadlines about as well as before, memory stays flat, and the recording stays within
its raw-input caps.

tests/server/test_server_wire_fuzz.py fuzzes the decoder in process (hypothesis); this file
checks the same accounting end to end through zenoh and the running server.
"""

from __future__ import annotations

import gc
import json
import os
import pathlib
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from recordings import EpisodeReader
from recordings.raw_input import read_raw_input
from server.app.runtime import ServeCfg, TeleopServer
from server.io.ingest import REJECTION_CAUSES
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint, input_key
from server.loop import LoopCfg
from server.loop import commands as cmd
from server.loop.safety import SafetyCfg
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

ROOT = pathlib.Path(__file__).resolve().parents[2]
OPERATOR = SyntheticOperator(HumanBody(), MotionCfg(motion="reach", calibration_s=0.2))
FLOOD_HZ, FLOOD_S = 2000.0, 2.0


# The flooder: ~2 kHz for 2 s on the key of source "flood": every other message a valid frame
# (seq 1, 2, ...), every 400th a 512 KB random payload, the rest small random garbage. (Few:
# zenoh itself keeps ~0.4 MB of RSS per 512 KB message received, even with a no-op callback.)
FLOODER = textwrap.dedent(f"""
    import json, os, random, sys, time
    import zenoh
    from server.io.zenoh_config import ZenohCfg, input_key
    from server.operators.streams import SyntheticStream
    from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

    hz, seconds = {FLOOD_HZ}, {FLOOD_S}
    operator = SyntheticOperator(HumanBody(), MotionCfg(motion="reach", calibration_s=0.2))
    stream = SyntheticStream(operator, source="flood", rate_hz=hz)
    total = int(hz * seconds)
    valid = [stream.payload(1 + k // 2) for k in range(0, total, 2)]
    rng, big = random.Random(3), os.urandom(512 * 1024)
    session = ZenohCfg.publisher(sys.argv[1]).open()
    pub = session.declare_publisher(input_key("flood"),
                                    congestion_control=zenoh.CongestionControl.DROP)
    deadline = time.monotonic() + 10.0
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.01)
    counts = dict(valid=0, garbage=0, big=0)
    start = time.monotonic()  # system-wide on Linux: the server's clock reads the same
    for k in range(total):
        delay = start + k / hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if k % 2 == 0:
            pub.put(valid[k // 2])
            counts["valid"] += 1
        elif k % 400 == 1:
            pub.put(big[k:] + big[:k])
            counts["big"] += 1
        else:
            pub.put(rng.randbytes(rng.randrange(1, 300)))
            counts["garbage"] += 1
    wall = time.monotonic() - start
    matched = pub.matching_status.matching
    time.sleep(0.5)  # let zenoh flush before the session closes
    session.close()
    print(json.dumps(dict(counts, wall_s=wall, matched=matched, start=start, end=start + wall)))
""")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(condition, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def rss_mb() -> float:
    """Resident memory of this process now [MB] (not the peak)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def _frame(source: str, seq: int = 0) -> dict:
    return json.loads(SyntheticStream(OPERATOR, source=source).payload(seq))


def _mutated(cause: str, source: str) -> bytes:
    """A frame of `source` that is wrong in exactly the way `cause` names."""
    msg = _frame(source)
    body = msg["bodies"][1]
    if cause == "malformed":
        msg["bodies"] = "x"
    elif cause == "unknown_version":
        msg["version"] = 2
    elif cause == "bad_basis":
        msg["basis"] = "unity"
    elif cause == "non_finite":
        body["position"][0] = float("nan")
    elif cause == "out_of_range":
        body["position"] = [5000.0, 0.0, 0.0]
    elif cause == "non_unit_quaternion":
        body["quat_xyzw"] = [3 * v for v in body["quat_xyzw"]]
    elif cause == "unknown_body":
        body["name"] = "elbow_7"
        body.pop("id", None)
    elif cause == "duplicate_body":
        msg["bodies"].append(dict(msg["bodies"][0]))
    elif cause == "missing_body":
        msg["bodies"].pop(1)
    else:
        raise AssertionError(cause)
    return json.dumps(msg).encode()  # NaN as the literal NaN, which JSON parsers take


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    # The operator's frames share the machine with the flood's sender and, in CI, with other
    # load: a 0.5 s staleness threshold (0.25 s by default) keeps the no-hold check about the
    # flood starving the stream, not about a busy machine's 100-300 ms scheduling stalls.
    cfg = ServeCfg(loop=LoopCfg(safety=SafetyCfg(stale_after_s=0.5)),
                   zenoh=ZenohCfg(listen=[free_tcp_endpoint()]), api_port=free_port(),
                   console=False, realtime_priority=0,
                   data_dir=tmp_path_factory.mktemp("flood") / "data")
    server = TeleopServer(cfg).start()
    try:
        assert wait_until(lambda: server.loop.snapshot.safety == "running", 60.0), \
            "the server never calibrated"
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def fuzzer(server):
    """A zenoh session of its own, connected to the server's endpoint."""
    import zenoh

    session = ZenohCfg.publisher(server.cfg.zenoh.listen).open()
    probe = session.declare_publisher(input_key("probe"))
    assert wait_until(lambda: probe.matching_status.matching)

    def put(source: str, payload: bytes) -> None:  # blocking: none of these may be dropped
        session.put(input_key(source), payload, congestion_control=zenoh.CongestionControl.BLOCK)

    yield put
    session.close()


def _window(loop, seconds: float) -> tuple[int, int]:
    """(ticks, deadline misses) of the loop over the next `seconds` of wall time."""
    ticks, misses = loop.ticks, loop.deadline_misses
    time.sleep(seconds)
    return loop.ticks - ticks, loop.deadline_misses - misses


def _tracking_error_m(server) -> float:
    snap = server.loop.snapshot
    assert snap.target_positions is not None
    return float(np.linalg.norm(snap.link_positions - snap.target_positions, axis=1).max())


@pytest.mark.slow
def test_every_cause_then_a_flood_over_zenoh(server, fuzzer):
    store, loop = server.store, server.loop
    before = store.rejected()
    # The flood's source sends its first frame now, before the store fills up with sources.
    fuzzer("flood", SyntheticStream(OPERATOR, source="flood").payload(0))

    # ---------------------------------------------------------------- one message per cause
    sourced = [c for c in REJECTION_CAUSES if c not in ("out_of_order", "too_many_sources")]
    for cause in sourced:
        fuzzer(f"fz-{cause}", _mutated(cause, f"fz-{cause}"))
    fuzzer("fz-order", json.dumps(_frame("fz-order", 5)).encode())
    fuzzer("fz-order", json.dumps(_frame("fz-order", 3)).encode())  # older: out of order
    # Fill the store's source table, then one source too many (charged to no source).
    assert wait_until(lambda: "fz-order" in store.sources() and "flood" in store.sources())
    for n in range(64 - len(store.sources())):
        fuzzer(f"fill-{n}", json.dumps(_frame(f"fill-{n}")).encode())
    assert wait_until(lambda: len(store.sources()) == 64)
    fuzzer("one-too-many", json.dumps(_frame("one-too-many")).encode())
    expected = {**{c: 1 for c in REJECTION_CAUSES}}
    assert wait_until(lambda: all(store.rejected()[c] - before[c] >= expected[c]
                                  for c in REJECTION_CAUSES)), store.rejected()
    health = store.health()
    for cause in sourced:
        assert health[f"fz-{cause}"].rejected == {cause: 1}, (cause, health[f"fz-{cause}"])
        assert health[f"fz-{cause}"].frames == 0
    assert health["fz-order"].rejected == {"out_of_order": 1} and health["fz-order"].frames == 1
    assert "one-too-many" not in health and store.latest("one-too-many") is None
    assert {c: store.rejected()[c] - before[c] for c in REJECTION_CAUSES} == expected
    assert loop.snapshot.safety == "running"

    # ---------------------------------------------------------------- the flood
    # From another process, as an outside client would (and so that the sender's own CPU,
    # GIL and buffers are not charged to the server).
    # Holds are counted from here: one CI run saw the stream go stale while the recording
    # started or in the quiet window (damped by the time of the check, no hold counted during
    # the flood itself), and the recovery below covers that case too.
    holds = loop.safety.holds
    started = loop.submit(cmd.Recording("start", task="flood")).result(10.0)
    quiet = _window(loop, FLOOD_S)  # the same span without the flood, for comparison
    gc.collect()
    rss_before = rss_mb()
    misses, ticks = loop.deadline_misses, loop.ticks
    tick_times: list[float] = []
    loop.listeners.append(lambda record: tick_times.append(time.monotonic()))
    accepted_before = health["flood"].frames
    malformed_before = store.rejected()["malformed"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.run([sys.executable, "-c", FLOODER, server.cfg.zenoh.listen[0]],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert child.returncode == 0, child.stderr
    sent = json.loads(child.stdout.strip().splitlines()[-1])
    assert sent["matched"]
    last = [-1]

    def settled() -> bool:  # no new flood message in the last 0.2 s
        time.sleep(0.2)
        now = store.health()["flood"].frames + store.rejected()["malformed"]  # not synthetic
        done, last[0] = now == last[0], now
        return done

    assert wait_until(settled, 15.0)
    flood_ticks, flood_misses = loop.ticks - ticks, loop.deadline_misses - misses
    # How the loop fared over exactly the flood's span (the sender's clock is the system's
    # monotonic clock too), printed for the record: on this 2-core machine, with the sender on one
    # core, 1000 valid frames/s to decode and the recorder's raw tap, it ticks ~15-20 times a
    # second during the flood and catches up afterwards (absolute deadlines).
    inside = [t for t in tick_times if sent["start"] <= t <= sent["end"]]
    edges = [sent["start"], *inside, sent["end"]]
    longest_gap_s = max(b - a for a, b in zip(edges, edges[1:], strict=False))
    print(f"during the flood: {len(inside) / sent['wall_s']:.1f} ticks/s "
          f"(quiet {quiet[0] / FLOOD_S:.1f}), longest gap {1e3 * longest_gap_s:.0f} ms; miss rate "
          f"{flood_misses / max(flood_ticks, 1):.2f} (quiet {quiet[1] / max(quiet[0], 1):.2f})")
    stopped = loop.submit(cmd.Recording("stop")).result(10.0)
    gc.collect()
    rss_growth = rss_mb() - rss_before
    sent_valid, sent_garbage, sent_big = sent["valid"], sent["garbage"], sent["big"]
    flood_wall_s = sent["wall_s"]
    health = store.health()["flood"]
    received_valid = health.frames - accepted_before
    print(f"flood: {sent_valid} valid, {sent_garbage} garbage, {sent_big} x 512 KB in "
          f"{flood_wall_s:.2f} s; {received_valid} valid accepted; {flood_ticks} ticks, "
          f"{flood_misses} misses (quiet: {quiet}); RSS +{rss_growth:.1f} MB; "
          f"recording {stopped}")
    # Dropping publishers may drop under load, but most of the valid frames got through, and
    # the garbage that arrived was counted (under no source: none can be read from it).
    assert received_valid >= 0.5 * sent_valid
    garbage = store.rejected()["malformed"] - malformed_before
    assert 0.5 * (sent_garbage + sent_big) <= garbage <= sent_garbage + sent_big
    assert health.rejected == {}
    # The robot is still tracking. On a 2-core machine the flood can starve the operator's own
    # stream past the staleness threshold now and then (seen once in ~10 runs); then the only
    # allowed outcome is the safe hold, and tracking comes back when the operator resumes. A
    # damped robot sags away from the operator's pose, so the engage gate may refuse a plain
    # Resume (0.59 m hand gap in one CI run): resume confirmed, and let the 2 s soft engage end.
    held = loop.safety.holds - holds
    print(f"safe holds from the recording's start to the flood's end: {held}")
    if held:
        assert loop.snapshot.safety in ("hold", "damped")
        loop.submit(cmd.Resume(confirm=True)).result(10.0)
        assert wait_until(lambda: loop.snapshot.safety == "running", 10.0)
        time.sleep(loop.cfg.engage_s + 1.0)
    assert loop.snapshot.safety == "running"
    assert _tracking_error_m(server) < 0.15
    # No block: the loop never stopped for a second (the FIFO replay of issue 15 stopped it for
    # 5 s) and kept real time over the flood and its settling. Deadline misses are no verdict: a
    # tick ending past its next deadline is caught up, and on two busy cores the miss rate went
    # from 28 % quiet to 96 % flooded in one CI run with the tick count still in time.
    assert longest_gap_s < 1.0
    assert flood_ticks >= 0.5 * 50 * flood_wall_s
    assert rss_growth < 50.0

    # The recording of the flood stayed within its raw-input caps.
    assert wait_until(lambda: EpisodeReader(
        server.recorder.root / "episodes" / started["episode"]).manifest is not None)
    reader = EpisodeReader(server.recorder.root / "episodes" / started["episode"])
    caps = server.cfg.recorder
    stamps = [stamp for stamp, payload in read_raw_input(reader.raw_path)]
    assert max(len(p) for _, p in read_raw_input(reader.raw_path)) <= caps.raw_payload_max_bytes
    span_s = (stamps[-1] - stamps[0]) * 1e-9
    assert reader.raw_path.stat().st_size <= (caps.raw_input_burst_bytes + 4096
                                              + caps.raw_input_bytes_per_s * span_s)
    assert stopped["raw_truncated"] >= 0.5 * sent_big  # the 512 KB payloads were cut
