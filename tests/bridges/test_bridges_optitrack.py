"""`bridge optitrack` end to end: a NatNet simulator → the bridge → zenoh → FrameStore.

Expected poses come from the Motive → ours basis worked out by hand (docs/wire-format.md, *Units
and axes*): Motive is Y up, Z forward, X left, so ours = (z, x, y) for positions and for a
quaternion's vector part, and a rotation about Motive's Y (up) is one about our Z.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from server.cli.main import main as cli_main
from server.io.ingest import FrameStore, ZenohIngest
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint
from server.operators.bridges import NatNetReader, OptiTrackCfg, run_bridge
from tests.bridges.natnet_sim import NatNetSimulator, SimBody

S15, C15 = math.sin(math.radians(15)), math.cos(math.radians(15))
S10, C10 = math.sin(math.radians(10)), math.cos(math.radians(10))


def motive_skeleton(names=("Hip", "Chest", "LHand", "RHand", "LFoot", "RFoot")):
    """Six rigid bodies in Motive's axes; LHand turned 30° about Y (up), RHand 20° about X."""
    poses = [((0.01, 0.93, 0.02), (0, 0, 0, 1)), ((0.0, 1.26, 0.1), (0, 0, 0, 1)),
             ((0.18, 1.43, 0.63), (0, S15, 0, C15)), ((-0.18, 1.43, 0.63), (S10, 0, 0, C10)),
             ((0.1, 0.08, 0.0), (0, 0, 0, 1)), ((-0.1, 0.08, 0.0), (0, 0, 0, 1))]
    return [SimBody(i + 1, n, p, q) for i, (n, (p, q)) in enumerate(zip(names, poses, strict=True))]


def untracked(bodies, name):
    return [SimBody(b.id, b.name, b.position, b.quat_xyzw, tracked=b.name != name)
            for b in bodies]


def wait_until(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def check_hand_poses(frame):
    # Link order: pelvis, torso, left_hand, right_hand, left_foot, right_foot.
    assert frame.positions[2] == pytest.approx([0.63, 0.18, 1.43], abs=1e-6)
    assert frame.positions[0] == pytest.approx([0.02, 0.01, 0.93], abs=1e-6)
    # 30° about our Z, 20° about our Y (Motive's X is our Y), (w, x, y, z).
    assert frame.quats[2] == pytest.approx([C15, 0, 0, S15], abs=1e-6)
    assert frame.quats[3] == pytest.approx([C10, 0, S10, 0], abs=1e-6)


def test_cli_bridge_counts_drops_and_untracked_and_stops_on_sigterm():
    endpoint = free_tcp_endpoint()
    store = FrameStore()
    bodies = motive_skeleton()
    sim = NatNetSimulator(bodies)
    # Frames 1..60; 10, 11 and 30 dropped by "the network"; LHand occluded in 40..44.
    frames = [(n, untracked(bodies, "LHand") if 40 <= n <= 44 else bodies)
              for n in range(1, 61) if n not in (10, 11, 30)]
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])):
        proc = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "bridge", "optitrack", "--natnet",
             f"127.0.0.1:{sim.port}", "--connect", endpoint, "--source", "mocap"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
        try:
            assert sim.modeldef_requested.wait(15), "the bridge never asked for the names"
            time.sleep(0.05)  # the model definitions reach the bridge before the first frame
            sim.stream(frames)
            assert wait_until(lambda: store.accepted()
                              + sum(store.rejected().values()) >= len(frames))
            time.sleep(1.1)  # one status line with the stream in it
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
            sim.close()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["stopped_by"] == "SIGTERM"
    assert (summary["sent"], summary["dropped"], summary["untracked_frames"]) == (57, 3, 5)
    # The device's own 4 ms (mid-exposure to transmit) is part of the latency.
    assert summary["latency_ms_p50"] >= 4.0
    assert "Hz | dropped" in err and "untracked" in err
    health = store.health()["mocap"]
    assert health.rejected == {"missing_body": 5}  # the occluded hand, under its cause
    assert sum(store.rejected().values()) == 5
    assert health.frames == 52
    assert health.last_seq == 59  # frame 60 - frame 1: the seq keeps the device's gaps
    frame = store.latest("mocap")
    check_hand_poses(frame)
    assert frame.receive_ns - frame.capture_ns >= 4_000_000


def run_in_thread(cfg, reader):
    stop = threading.Event()
    result: dict = {}

    def target():
        try:
            result["summary"] = run_bridge(cfg, reader, stop, out=open(os.devnull, "w"))
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            result["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    return stop, thread, result


def test_body_map_file_renames_ignores_and_maps_by_id_natnet_4_0(tmp_path):
    names = ("Skeleton1_Hip", "Skeleton1_Chest", "L", "R", "LeftFoot", "foot-r")
    bodies = motive_skeleton(names)
    bodies[5].id = 7  # mapped by id, not name
    bodies.append(SimBody(9, "Wand", (1.0, 1.0, 1.0), (0, 0, 0, 1)))
    map_file = tmp_path / "map.json"
    map_file.write_text(json.dumps({"links": {
        "Skeleton1_Hip": "pelvis", "Skeleton1_Chest": "torso", "L": "left_hand",
        "R": "right_hand", "LeftFoot": "left_foot", "7": "right_foot", "Wand": "ignore"}}))
    endpoint = free_tcp_endpoint()
    store = FrameStore()
    sim = NatNetSimulator(bodies, version=(4, 0, 0, 0))
    cfg = OptiTrackCfg(natnet=f"127.0.0.1:{sim.port}", connect=[endpoint], source="mocap2",
                       body_map=str(map_file), keep_alive_s=0.05)
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])):
        stop, thread, result = run_in_thread(cfg, NatNetReader(cfg, cfg.load_body_map()))
        try:
            assert sim.modeldef_requested.wait(10), result
            time.sleep(0.05)
            sim.stream([(n, bodies) for n in range(100, 112)])
            assert wait_until(lambda: store.accepted() >= 12)
        finally:
            stop.set()
            thread.join(5)
            sim.close()
    assert "error" not in result, result
    assert result["summary"]["sent"] == 12
    assert sum(store.rejected().values()) == 0
    assert sim.keep_alives >= 1
    frame = store.latest("mocap2")
    check_hand_poses(frame)
    assert frame.positions[5] == pytest.approx([0.0, -0.1, 0.08], abs=1e-6)  # the id-7 body
    assert np.isfinite(frame.positions).all()


def cli(capsys, *args):
    code = cli_main(["bridge", *args])
    captured = capsys.readouterr()
    return code, captured.err


def test_bad_address_unreachable_device_and_bad_body_map_are_one_line_errors(capsys, tmp_path):
    code, err = cli(capsys, "optitrack", "--natnet", "localhost")
    assert code == 2 and "HOST:PORT" in err and "Traceback" not in err
    code, err = cli(capsys, "optitrack", "--natnet", "127.0.0.1:99999")
    assert code == 2 and "1..65535" in err
    code, err = cli(capsys, "optitrack", "--natnet", "no-such-host.invalid:1510",
                    "--connect", free_tcp_endpoint())
    assert code == 2 and "cannot resolve" in err
    sim = NatNetSimulator([])
    port = sim.port
    sim.close()  # nobody listens there now
    code, err = cli(capsys, "optitrack", "--natnet", f"127.0.0.1:{port}", "--connect-timeout",
                    "0.3", "--connect", free_tcp_endpoint())
    assert code == 2 and "no answer from a NatNet server" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    code, err = cli(capsys, "optitrack", "--body-map", str(tmp_path / "missing.json"))
    assert code == 2 and "missing.json" in err
    bad = tmp_path / "bad.json"
    bad.write_text('{"links": {"Hip": "elbow"}}')
    code, err = cli(capsys, "optitrack", "--body-map", str(bad))
    assert code == 2 and "elbow" in err and "Traceback" not in err
    code, err = cli(capsys, "kinect")
    assert code == 2 and "optitrack, steamvr-udp" in err
