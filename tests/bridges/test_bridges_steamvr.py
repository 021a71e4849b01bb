"""`bridge steamvr-udp`: the paper's SteamVR streamer's packets → the bridge → zenoh → FrameStore.

The packets are written here as the streamer's Program.cs formats them (Genesis-Humanoid, branch
extremcontrol; see server/operators/bridges/steamvr_protocol.py). Expected poses come from the
SteamVR → ours basis worked out by hand: SteamVR is Y up, −Z forward, X right, so
ours = (−z, −x, y), and a rotation about SteamVR's Y (up) is one about our Z.
"""

from __future__ import annotations

import io
import math
import socket
import threading
import time

import pytest

from server.io.ingest import FrameStore, ZenohIngest
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint
from server.operators.bridges import SteamVRUdpCfg, SteamVRUdpReader, run_bridge
from server.operators.bridges.steamvr_protocol import SteamVRFormatError, parse_packet
from tests.bridges.test_bridges_optitrack import cli, wait_until

S45 = C45 = math.sqrt(0.5)
S10, C10 = math.sin(math.radians(10)), math.cos(math.radians(10))
ZERO = (0, 0, 0, 0, 0, 0, 1)
POSES = {  # x, y, z, qx, qy, qz, qw in SteamVR's axes
    "HMD": (0.0, 1.63, -0.08, 0, 0, 0, 1),
    "LEFTHAND": (-0.18, 1.43, -0.63, 0, S45, 0, C45),  # 90° about SteamVR's Y (up)
    "RIGHTHAND": (0.18, 1.43, -0.63, S10, 0, 0, C10),  # 20° about SteamVR's X (right)
    "WAIST": (0.0, 0.93, 0.0, 0, 0, 0, 1),
    "LEFTFOOT": (-0.1, 0.08, 0.0, 0, 0, 0, 1),
    "RIGHTFOOT": (0.1, 0.08, 0.0, 0, 0, 0, 1),
}


def packet(frame_id, poses=POSES, buttons=(0, 4)):
    def block(label):
        return ",".join([label, *(repr(float(v)) for v in poses[label])])
    return ",".join([f"FRAME,{frame_id}", block("HMD"), block("LEFTHAND"),
                     f"LEFTBUTTON,{buttons[0]}", block("RIGHTHAND"), f"RIGHTBUTTON,{buttons[1]}",
                     block("WAIST"), block("LEFTFOOT"), block("RIGHTFOOT")]).encode()


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_parse_packet_untracked_sentinel_and_errors():
    p = parse_packet(packet(12, POSES | {"LEFTHAND": ZERO}, buttons=(3, 16)))
    assert p.frame_id == 12 and p.buttons == {"left": 3, "right": 16}
    assert p.poses["left_controller"] is None
    assert p.poses["waist"] == (0.0, 0.93, 0.0, 0.0, 0.0, 0.0, 1.0)
    for bad in (b"FRAME,x", b"HELLO,1", packet(1)[:-5] + b"nan,1", packet(1) + b",WAIST,1",
                packet(1).replace(b"RIGHTFOOT", b"RIGHTTOE"), b"\xff\xfe",
                packet(1).split(b",LEFTFOOT")[0],
                # A zero (or absurd) quaternion would be NaN on the wire: refused when parsed.
                packet(1, POSES | {"HMD": (0.0, 1.6, 0.0, 0, 0, 0, 0)}),
                packet(1, POSES | {"HMD": (0.0, 1.6, 0.0, 1e200, 0, 0, 1)})):
        with pytest.raises(SteamVRFormatError):
            parse_packet(bad)


def test_bridge_publishes_steamvr_frames_with_drops_and_untracked():
    endpoint, port = free_tcp_endpoint(), free_udp_port()
    store = FrameStore()
    cfg = SteamVRUdpCfg(udp=f"127.0.0.1:{port}", connect=[endpoint], source="vr")
    stop, status = threading.Event(), io.StringIO()
    result: dict = {}
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])):
        thread = threading.Thread(target=lambda: result.update(
            summary=run_bridge(cfg, SteamVRUdpReader(cfg), stop, out=status)), daemon=True)
        thread.start()
        try:
            # Frame 1 until it arrives (repeats are duplicates, never published), then 2..30
            # without 5 and 6, the left controller lost in 20..22, and one garbage datagram.
            assert wait_until(lambda: sender.sendto(packet(1), ("127.0.0.1", port)) and
                              store.accepted() >= 1, 10)
            sender.sendto(b"FRAME,oops", ("127.0.0.1", port))
            for n in range(2, 31):
                if n not in (5, 6):
                    poses = POSES | {"LEFTHAND": ZERO} if 20 <= n <= 22 else POSES
                    sender.sendto(packet(n, poses), ("127.0.0.1", port))
                    time.sleep(1 / 120)
            assert wait_until(lambda: store.accepted() + sum(store.rejected().values()) >= 28)
        finally:
            stop.set()
            thread.join(5)
            sender.close()
    summary = result["summary"]
    assert (summary["sent"], summary["dropped"], summary["untracked_frames"]) == (28, 2, 3)
    assert summary["bad_packets"] == 1
    health = store.health()["vr"]
    assert health.rejected == {"missing_body": 3} and sum(store.rejected().values()) == 3
    assert health.frames == 25 and health.last_seq == 29
    frame = store.latest("vr")
    # Link order: pelvis, torso, left_hand, right_hand, left_foot, right_foot.
    assert frame.positions[2] == pytest.approx([0.63, 0.18, 1.43], abs=1e-9)
    assert frame.positions[0] == pytest.approx([0.0, 0.0, 0.93], abs=1e-9)
    assert frame.positions[1] == pytest.approx([0.08, 0.0, 1.63], abs=1e-9)  # the headset
    assert frame.quats[2] == pytest.approx([C45, 0, 0, S45], abs=1e-9)  # 90° about our Z
    assert frame.quats[3] == pytest.approx([C10, 0, -S10, 0], abs=1e-9)  # SteamVR X = our −Y


def test_steamvr_errors_are_one_line(capsys):
    code, err = cli(capsys, "steamvr-udp", "--udp", "127.0.0.1")
    assert code == 2 and "HOST:PORT" in err
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    try:
        code, err = cli(capsys, "steamvr-udp", "--udp", f"127.0.0.1:{holder.getsockname()[1]}",
                        "--connect", free_tcp_endpoint())
    finally:
        holder.close()
    assert code == 2 and "cannot receive there" in err and "Traceback" not in err


def test_cli_bridge_stops_on_ctrl_c_with_exit_code_0():
    import json
    import os
    import signal
    import subprocess
    import sys

    endpoint, port = free_tcp_endpoint(), free_udp_port()
    store = FrameStore()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with ZenohIngest(store, ZenohCfg(listen=[endpoint])):
        proc = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "bridge", "steamvr-udp", "--udp",
             f"127.0.0.1:{port}", "--connect", endpoint, "--source", "vr"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
        try:
            n = iter(range(1, 10**6))
            assert wait_until(lambda: sender.sendto(packet(next(n)), ("127.0.0.1", port))
                              and store.accepted() >= 5, 15)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
            sender.close()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["stopped_by"] == "SIGINT" and summary["sent"] >= 5
    assert sum(store.rejected().values()) == 0
