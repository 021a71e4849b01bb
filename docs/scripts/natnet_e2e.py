"""End to end through a bridge: NatNet simulator → `extremcontrol bridge optitrack` → headless
server, each bridge and server a process of its own, on loopback. Prints one JSON line.

    MENAGERIE_ROOT=../shared/menagerie .venv/bin/python docs/scripts/natnet_e2e.py \
        [SECONDS] [steamvr]

The operator is the synthetic one (reach), rendered in Motive's axes (Y up, Z forward, X left:
Motive (x, y, z) = ours (y, z, x)) as six rigid bodies with Motive's default names; every 600th
frame is dropped and LHand is occluded for 6 frames (50 ms) every 5 s.
With `steamvr` the same operator goes as the paper's SteamVR streamer's UDP text datagrams (HMD,
controllers, waist and foot trackers; SteamVR (x, y, z) = ours (−y, z, −x)) through
`extremcontrol bridge steamvr-udp`, the left controller sent as not tracked (the streamer's
0,0,0,0,0,0,1) for 6 frames every 5 s.
`docs/scripts/clip_through_bridge.py` streams real human motion capture the same way.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT)]

from controller.quaternion import quat_to_xyzw  # noqa: E402
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint, input_key  # noqa: E402
from tests.bridges.natnet_sim import NatNetSimulator, SimBody  # noqa: E402

NAMES = ("Hip", "Chest", "LHand", "RHand", "LFoot", "RFoot")


def motive_bodies(positions, quats, occluded: tuple[str, ...] = ()) -> list[SimBody]:
    """Six link poses in our frame (positions (6, 3) [m], quats (6, 4) wxyz) as Motive bodies."""
    out = []
    for i, name in enumerate(NAMES):
        x, y, z = positions[i]
        qx, qy, qz, qw = quat_to_xyzw(quats[i])
        out.append(SimBody(i + 1, name, (float(y), float(z), float(x)),
                           (float(qy), float(qz), float(qx), float(qw)),
                           tracked=name not in occluded))
    return out


def run_through_bridge(link_poses: Callable[[float], tuple], seconds: float, *,
                       drop_every: int = 600, occlude_every: int = 600,
                       extra_args: tuple[str, ...] = ()) -> dict:
    """Stream `link_poses(t)` at 120 Hz for `seconds` + 8 s through a bridge into a headless
    server that runs `seconds` from the first frame; returns the bridge's summary and the
    report's figures."""
    sim = NatNetSimulator(motive_bodies(*link_poses(0.0)))
    endpoint = free_tcp_endpoint()
    report = Path(tempfile.mkdtemp()) / "report.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cli = [sys.executable, "-m", "server.cli"]
    server = subprocess.Popen(cli + ["serve", "--headless", "--source", "mocap", "--duration",
                                     str(seconds), "--listen", endpoint, "--report", str(report),
                                     *extra_args],
                              cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    bridge = subprocess.Popen(cli + ["bridge", "optitrack", "--natnet", f"127.0.0.1:{sim.port}",
                                     "--connect", endpoint, "--source", "mocap", "--quiet"],
                              cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    deadline = time.monotonic() + 120
    while sim.client is None and time.monotonic() < deadline:
        time.sleep(0.05)
    # Stream only once the server subscribes (it takes seconds to start): a probe publisher
    # of our own on an input key sees its subscriber match.
    probe_session = ZenohCfg.publisher(endpoint).open()
    probe = probe_session.declare_publisher(input_key("probe"))
    while not probe.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.1)
    probe_session.close()
    time.sleep(2.0)  # and the bridge's publisher matches it too
    frames = []
    for n in range(round((seconds + 8.0) * 120)):
        if drop_every and n % drop_every == drop_every - 1:
            continue  # dropped by the network
        occluded = ("LHand",) if occlude_every and 0 < n and n % occlude_every < 6 else ()
        frames.append((n + 1, motive_bodies(*link_poses(n / 120.0), occluded)))
    sim.stream(frames, rate_hz=120.0)
    server.wait(timeout=120)
    bridge.send_signal(signal.SIGTERM)
    out, _ = bridge.communicate(timeout=30)
    sim.close()
    data = json.loads(report.read_text())
    by_link = data["tracking_by_link"] or {}
    return {
        "seconds": seconds, "bridge": json.loads(out.strip().splitlines()[-1]),
        "calibrated": data["calibrated"], "calibration_error": data["calibration_error"],
        "calibration": {k: data["calibration"][k] for k in ("at_s", "source", "frames", "span_s",
                                                              "scale", "human_pelvis_height")}
        if data.get("calibration") else None,
        "safety_holds": data["safety_holds"],
        "rejected_by_cause": {cause: n for cause, n in data["rejected"].items() if n},
        "E_l_pos_m": {k: v["E_l_pos"] for k, v in by_link.items()},
        "pelvis_E_pos_m": by_link.get("pelvis", {}).get("E_pos"),
        "latency_estimates": data.get("latency_estimates"),
    }


STEAMVR_LABELS = (("HMD", 6), ("LEFTHAND", 2), ("RIGHTHAND", 3), ("WAIST", 0), ("LEFTFOOT", 4),
                  ("RIGHTFOOT", 5))  # the streamer's labels, index into BODY_NAMES


def steamvr_packet(frame_id: int, positions, quats, untracked: tuple[str, ...] = ()) -> bytes:
    """One datagram as the paper's streamer formats it, from tracker poses in our frame."""
    fields = ["FRAME", str(frame_id)]
    for label, i in STEAMVR_LABELS:
        x, y, z = positions[i]
        qx, qy, qz, qw = quat_to_xyzw(quats[i])
        pose = ((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0) if label in untracked
                else (-y, z, -x, -qy, qz, -qx, qw))
        fields += [label, *(f"{v:.6f}" for v in pose)]
        if label in ("LEFTHAND", "RIGHTHAND"):
            fields += [label.replace("HAND", "BUTTON"), "0"]
    return ",".join(fields).encode()


def run_through_steamvr_bridge(operator, seconds: float) -> dict:
    """As `run_through_bridge`, through `bridge steamvr-udp`."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe_port:
        probe_port.bind(("127.0.0.1", 0))
        udp_port = probe_port.getsockname()[1]
    endpoint = free_tcp_endpoint()
    report = Path(tempfile.mkdtemp()) / "report.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cli = [sys.executable, "-m", "server.cli"]
    server = subprocess.Popen(cli + ["serve", "--headless", "--source", "vr", "--duration",
                                     str(seconds), "--listen", endpoint, "--report",
                                     str(report)],
                              cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    bridge = subprocess.Popen(cli + ["bridge", "steamvr-udp", "--udp", f"127.0.0.1:{udp_port}",
                                     "--connect", endpoint, "--source", "vr", "--quiet"],
                              cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    deadline = time.monotonic() + 120
    probe_session = ZenohCfg.publisher(endpoint).open()
    probe = probe_session.declare_publisher(input_key("probe"))
    while not probe.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.1)
    probe_session.close()
    time.sleep(2.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        start = time.monotonic()
        for n in range(round((seconds + 8.0) * 120)):
            delay = start + n / 120.0 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if n % 600 == 599:
                continue
            untracked = ("LEFTHAND",) if 0 < n and n % 600 < 6 else ()
            sender.sendto(steamvr_packet(n + 1, *operator.tracker_poses(n / 120.0), untracked),
                          ("127.0.0.1", udp_port))
    server.wait(timeout=120)
    bridge.send_signal(signal.SIGTERM)
    out, _ = bridge.communicate(timeout=30)
    data = json.loads(report.read_text())
    by_link = data["tracking_by_link"] or {}
    return {"seconds": seconds, "bridge": json.loads(out.strip().splitlines()[-1]),
            "calibrated": data["calibrated"], "safety_holds": data["safety_holds"],
            "rejected_by_cause": {c: n for c, n in data["rejected"].items() if n},
            "E_l_pos_m": {k: v["E_l_pos"] for k, v in by_link.items()}}


def main(seconds: float = 60.0, kind: str = "optitrack") -> None:
    from server.operators.synthetic_operator import MotionCfg, SyntheticOperator

    operator = SyntheticOperator(motion=MotionCfg(motion="reach"))
    result = (run_through_steamvr_bridge(operator, seconds) if kind == "steamvr"
              else run_through_bridge(operator.link_poses, seconds))
    print(json.dumps(result, default=float))


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0,
         sys.argv[2] if len(sys.argv) > 2 else "optitrack")
