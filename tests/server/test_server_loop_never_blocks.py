"""Nothing a client sends stalls the loop: file system, network and rebuilding run off its thread.

The fast tests tick a real-time loop by hand and hold a command's off-loop work at a gate, so
they show without timing that the loop keeps ticking while a command is prepared, that the
result is swapped in at a later tick, and that a cancelled command never takes effect. The slow
one drives a running server over HTTP with every mutating command, FIFOs included, and checks
the ticks' wall times.
"""

from __future__ import annotations

import os
import socket
import statistics
import threading
import time
from collections import deque

import httpx
import pytest

from server.errors import CommandRejected
from server.io.ingest import FrameStore
from server.loop import commands as cmd
from server.loop.calibration_store import CalibrationStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator

GATE_TIMEOUT_S = 60.0  # only a broken build waits this long


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tick_until_done(loop: TeleopLoop, future, limit_s: float = GATE_TIMEOUT_S) -> int:
    """Tick `loop` until `future` resolves; the number of ticks it took."""
    deadline, ticks = time.monotonic() + limit_s, 0
    while not future.done():
        assert time.monotonic() < deadline, "the command never resolved"
        loop.tick()
        ticks += 1
        time.sleep(0.002)
    return ticks


class Gate:
    """Wraps a function so that calls wait until `open()`; records the threads that called."""

    def __init__(self, function):
        self.function, self.event, self.threads = function, threading.Event(), []

    def __call__(self, *args):
        self.threads.append(threading.get_ident())
        assert self.event.wait(GATE_TIMEOUT_S)
        return self.function(*args)

    def open(self) -> None:
        self.event.set()


@pytest.fixture(scope="module")
def realtime_loop():
    """A real-time loop (monotonic clock, commands prepared in the background) that the tests
    tick by hand; no stream, so it waits."""
    return TeleopLoop(LoopCfg(realtime=True), FrameStore())


def test_a_policy_switch_is_built_off_the_loop_thread_and_swapped_in_later(realtime_loop):
    loop = realtime_loop
    gate = Gate(loop._prepare_build)
    loop._prepare_build = gate
    try:
        sim, ticks = loop.sim, loop.ticks
        future = loop.submit(cmd.SetPolicy("ik"))
        for _ in range(3):
            loop.tick()
        # Still being built: the loop ticked on with the old simulation.
        assert not future.done() and loop.sim is sim and loop.ticks == ticks + 3
        assert loop.status()["commands"]["in_flight"] == 1
        time_s = loop.sim.time
        gate.open()
        tick_until_done(loop, future)
    finally:
        del loop._prepare_build
    assert future.result()["policy"] == "ik" and loop.sim is not sim
    assert gate.threads and threading.get_ident() not in gate.threads
    # Simulated time carried across the rebuild: the new simulation goes on from the old one's.
    assert loop.sim.time > time_s
    assert loop.sim.time == pytest.approx(loop.ticks * loop.cfg.policy_period_s, abs=1e-9)
    assert loop.status()["commands"]["in_flight"] == 0


def test_a_replay_cancelled_while_it_is_prepared_never_takes_effect(realtime_loop, tmp_path):
    loop = realtime_loop
    started = []
    gate = Gate(lambda path: ("replay_take", lambda: started.append(path)))
    loop.source_handler = gate
    try:
        source = loop.source
        future = loop.submit(cmd.SetSource(f"replay:{tmp_path / 'take.jsonl'}"))
        loop.tick()
        assert future.cancel()  # the API gave up waiting (503) while the file was read
        gate.open()
        # Tick until the preparation ends (under load its thread may need more than a few
        # ticks), then a few more: the cancelled command must never take effect.
        deadline = time.monotonic() + GATE_TIMEOUT_S
        while loop.status()["commands"]["in_flight"] and time.monotonic() < deadline:
            loop.tick()
        for _ in range(3):
            loop.tick()
        assert loop.source == source and started == []
        assert loop.status()["commands"]["in_flight"] == 0
        # The same command not cancelled takes effect, and starts the replay then.
        future = loop.submit(cmd.SetSource(f"replay:{tmp_path / 'take.jsonl'}"))
        tick_until_done(loop, future)
        assert future.result() == {"source": "replay_take"} and loop.source == "replay_take"
        assert len(started) == 1
    finally:
        loop.source_handler = None
        loop.source = source


def test_a_cancelled_calibration_save_leaves_no_file(tmp_path):
    stream = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="reach")))
    loop = TeleopLoop(LoopCfg(realtime=False), FrameStore(), stream=stream,
                      calibrations=CalibrationStore(tmp_path))
    loop.run_lockstep(1.5)  # calibrated automatically after 1 s
    assert loop.calibration is not None
    loop.cfg.realtime = True  # from now on commands are prepared in the background
    store = loop.calibrations
    gate = Gate(store.prepare_save)
    store.prepare_save = gate
    future = loop.submit(cmd.SaveCalibration("alice"))
    loop.tick()
    assert future.cancel()
    gate.open()
    deadline = time.monotonic() + GATE_TIMEOUT_S
    while list(tmp_path.iterdir()):  # the temporary file is removed off the loop thread too
        assert time.monotonic() < deadline, list(tmp_path.iterdir())
        loop.tick()
        time.sleep(0.01)
    assert store.names() == [] and loop.calibration_name is None


def test_fifos_are_refused_as_checkpoint_and_calibration_and_nothing_changes(tmp_path):
    loop = TeleopLoop(LoopCfg(realtime=False), FrameStore(),
                      calibrations=CalibrationStore(tmp_path))
    os.mkfifo(tmp_path / "net.pt")  # nobody writes it: opening it for reading would block
    os.mkfifo(tmp_path / "walk.onnx")
    os.mkfifo(tmp_path / "alice.json")
    os.mkdir(tmp_path / "bob.json")
    sim = loop.sim
    checkpoint = f"checkpoint:{tmp_path / 'net.pt'}"
    refusals = [(cmd.SetPolicy(checkpoint), "net.pt is not a regular file"),
                (cmd.SetPolicy(f"loco-ik:{tmp_path / 'walk.onnx'}"),
                 "walk.onnx is not a regular file"),
                (cmd.LoadCalibration("alice"), "alice.json is not a regular file"),
                (cmd.LoadCalibration("bob"), "bob.json is not a regular file")]
    for command, message in refusals:
        future = loop.submit(command)
        loop.tick()
        with pytest.raises(CommandRejected, match=message):
            future.result(timeout=GATE_TIMEOUT_S)
    assert loop.sim is sim and loop.policy.name == "ik" and loop.calibration is None


def test_a_fifo_is_refused_as_a_replay_file(tmp_path):
    from server.io.replay_format import read_replay, read_replay_header

    os.mkfifo(tmp_path / "take.jsonl")
    with pytest.raises(ValueError, match="is not a regular file"):
        read_replay_header(tmp_path / "take.jsonl")
    with pytest.raises(ValueError, match="is not a regular file"):
        list(read_replay(tmp_path))


# --------------------------------------------------------------------------- a running server
class TickClock:
    """A tick listener that records each tick's wall time [s, monotonic]."""

    def __init__(self):
        self.times: deque[float] = deque(maxlen=100_000)

    def __call__(self, record) -> None:
        self.times.append(time.monotonic())

    def longest_gap_s(self, start: float, end: float) -> float:
        """The longest time in [start, end] without a tick [s]."""
        inside = [t for t in list(self.times) if start <= t <= end]
        edges = [start, *inside, end]
        return max(b - a for a, b in zip(edges, edges[1:], strict=False))


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    from server.app.runtime import ServeCfg, TeleopServer
    from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint

    data = tmp_path_factory.mktemp("data")
    cfg = ServeCfg(zenoh=ZenohCfg(listen=[free_tcp_endpoint()]), api_port=free_port(),
                   console=False, data_dir=data, realtime_priority=0, publish_state=False)
    server = TeleopServer(cfg).start()
    clock = TickClock()
    server.loop.listeners.append(clock)
    client = httpx.Client(base_url=f"http://127.0.0.1:{cfg.api_port}", timeout=30.0)
    deadline = time.monotonic() + 60
    while not client.get("/api/status").json().get("calibrated"):
        assert time.monotonic() < deadline, "the server never calibrated"
        time.sleep(0.2)
    yield server, client, clock, data
    client.close()
    server.stop()


@pytest.mark.slow
def test_no_api_command_blocks_the_loop(served, tmp_path):
    from server.io.replay_format import ReplayWriter

    server, client, clock, data = served
    loop = server.loop
    period_s = loop.cfg.policy_period_s
    os.mkfifo(tmp_path / "take.jsonl")
    os.mkfifo(tmp_path / "net.pt")
    (data / "calibrations").mkdir(exist_ok=True)
    os.mkfifo(data / "calibrations" / "fifo.json")
    replay = tmp_path / "recorded.jsonl"
    stream = SyntheticStream(SyntheticOperator(), source="recorded")
    with ReplayWriter(replay) as writer:
        for n in range(120):  # 1 s at 120 Hz
            writer.write(round(n * 1e9 / 120), stream.payload(n))

    def post(url: str, body: dict | None, *codes: int) -> httpx.Response:
        ticks, start = loop.ticks, time.monotonic()
        response = client.post(url, json=body)
        end = time.monotonic()
        assert response.status_code in codes, (url, body, response.text)
        # The loop kept ticking while the command was pending (a FIFO held it for 5 s and
        # the API answered 503), and ticks on after it.
        gap_s = clock.longest_gap_s(start, end)
        assert gap_s < 2.0, f"{url} {body}: the loop stood still for {gap_s:.2f} s"
        spans.append((f"{url} {body}", start, end))
        deadline = time.monotonic() + 10
        while loop.ticks <= ticks:
            assert time.monotonic() < deadline, f"{url}: the loop stopped"
            time.sleep(0.01)
        if end - start > 25 * period_s:  # long enough to count ticks while it was pending
            # At least one: a machine-wide stall slows the request and the loop alike (a refused
            # FIFO took 0.66 s, and 3 ticks, in one CI run); a blocked loop trips the gap above.
            assert loop.ticks - ticks >= 1, (url, end - start, loop.ticks - ticks)
        return response

    def status() -> dict:
        return client.get("/api/status").json()

    spans: list[tuple[str, float, float]] = []  # (command, start, end) [s, monotonic]

    post("/api/tuning", {"eta_arms": 0.8}, 200)
    post("/api/tuning", {"eta": 0.9}, 200)
    post("/api/motion", {"motion": "squat"}, 200)
    post("/api/calibrate", None, 200, 422)  # 422: the operator is past the pose by now
    saved = post("/api/calibrations", {"name": "op1"}, 200).json()["saved"]
    assert os.path.isfile(saved)
    post("/api/calibrations/op1/load", None, 200)
    assert status()["calibration_name"] == "op1"
    refused = post("/api/calibrations/fifo/load", None, 422)
    assert "is not a regular file" in refused.json()["detail"]
    assert status()["calibration_name"] == "op1"

    refused = post("/api/source", {"source": f"replay:{tmp_path / 'take.jsonl'}"}, 422)
    assert "take.jsonl is not a regular file" in refused.json()["detail"]
    assert status()["source"] == "synthetic"
    assert post("/api/source", {"source": f"replay:{replay}"}, 200).json()["source"] == (
        "replay_recorded")
    post("/api/source", {"source": "synthetic"}, 200)

    refused = post("/api/policy", {"policy": f"checkpoint:{tmp_path / 'net.pt'}"}, 422)
    assert "net.pt is not a regular file" in refused.json()["detail"]
    assert status()["policy"] == "ik" and status()["base_mode"] == "harness"
    time_s = status()["time_s"]
    switched = post("/api/policy", {"policy": "loco-ik"}, 200).json()
    assert switched == {"policy": "loco-ik", "base_mode": "free"}
    assert status()["time_s"] > time_s  # simulated time carried on across the rebuild
    post("/api/policy", {"policy": "ik"}, 200)
    post("/api/resume", None, 200, 422)
    # A scene switch rebuilds the simulation on the worker like a policy switch; the first one
    # to each scene also compiles its model there (no --warm-scenes here): printed below.
    assert post("/api/scene", {"scene": "box"}, 200).json()["objects"] == ["box"]
    post("/api/scene/reset", None, 200)
    post("/api/scene", {"scene": "none"}, 200)
    post("/api/recording/start", {"task": "never blocks"}, 200)
    post("/api/recording/stop", None, 200)

    # The same spans with no command, right after: what this machine's scheduling alone does.
    quiet_start = time.monotonic() + 0.5
    time.sleep(0.5 + sum(end - start for _, start, end in spans) + 0.5)
    quiet, t = [], quiet_start
    for _, start, end in spans:
        quiet.append(clock.longest_gap_s(t, t + end - start))
        t += end - start
    during = [clock.longest_gap_s(start, end) for _, start, end in spans]
    print("longest tick gap per command [ms]:", {name: round(1e3 * gap) for (name, _, _), gap
                                                in zip(spans, during, strict=True)})
    print(f"median: {1e3 * statistics.median(during):.0f} ms with commands, "
          f"{1e3 * statistics.median(quiet):.0f} ms without")
    # A command costs the loop at most one tick period beyond what the machine itself does.
    assert statistics.median(during) <= statistics.median(quiet) + period_s, (during, quiet)
    # A policy switch compiled its model on the worker thread before, holding the GIL 0.3-1.3 s
    # (longest gaps 67-494 ms); now 29-94 ms, a garbage collection of this long-lived test
    # process included.
    policy_gaps = [gap for (name, _, _), gap in zip(spans, during, strict=True)
                   if name.startswith("/api/policy") and "checkpoint" not in name]
    assert max(policy_gaps) < 0.25, (policy_gaps, quiet)

    commands = status()["commands"]
    assert commands["in_flight"] == 0 and commands["applied"] >= 16
    # The loop's own time applying commands, per tick that applied any: far under a policy
    # period (the median: a loaded machine stalls a thread for 30-100 ms now and then).
    times_ms = list(loop.command_times_ms)
    assert statistics.median(times_ms) < 1e3 * period_s, sorted(times_ms)[-10:]
