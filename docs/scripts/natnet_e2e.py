"""End to end through a bridge: NatNet simulator → `extremcontrol bridge optitrack` → headless
server, each bridge and server a process of its own, on loopback. Prints one JSON line.

    MENAGERIE_ROOT=../shared/menagerie .venv/bin/python docs/scripts/natnet_e2e.py [SECONDS]

The operator is the synthetic one (reach), rendered in Motive's axes (Y up, Z forward, X left:
Motive (x, y, z) = ours (y, z, x)) as six rigid bodies with Motive's default names; every 600th
frame is dropped and LHand is occluded for 6 frames (50 ms) every 5 s.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT)]

from controller.quaternion import quat_to_xyzw  # noqa: E402
from server.io.zenoh_config import free_tcp_endpoint  # noqa: E402
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator  # noqa: E402
from tests.bridges.natnet_sim import NatNetSimulator, SimBody  # noqa: E402

NAMES = ("Hip", "Chest", "LHand", "RHand", "LFoot", "RFoot")


def motive_bodies(operator, t: float, occlude_left: bool) -> list[SimBody]:
    positions, quats = operator.link_poses(t)
    out = []
    for i, name in enumerate(NAMES):
        x, y, z = positions[i]
        qx, qy, qz, qw = quat_to_xyzw(quats[i])
        out.append(SimBody(i + 1, name, (float(y), float(z), float(x)),
                           (float(qy), float(qz), float(qx), float(qw)),
                           tracked=not (occlude_left and name == "LHand")))
    return out


def main(seconds: float = 60.0) -> None:
    operator = SyntheticOperator(motion=MotionCfg(motion="reach"))
    sim = NatNetSimulator(motive_bodies(operator, 0.0, False))
    endpoint = free_tcp_endpoint()
    report = Path(tempfile.mkdtemp()) / "report.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cli = [sys.executable, "-m", "server.cli"]
    server = subprocess.Popen(cli + ["serve", "--headless", "--source", "mocap", "--duration",
                                     str(seconds), "--listen", endpoint, "--report", str(report)],
                              cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    bridge = subprocess.Popen(cli + ["bridge", "optitrack", "--natnet", f"127.0.0.1:{sim.port}",
                                     "--connect", endpoint, "--source", "mocap", "--quiet"],
                              cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    deadline = time.monotonic() + 60
    while sim.client is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(3.0)  # the server's zenoh subscriber and the bridge's publisher match
    total = round((seconds + 8.0) * 120)
    frames = []
    for n in range(total):
        if n % 600 == 599:
            continue  # dropped by the network
        t = n / 120.0
        frames.append((n + 1, motive_bodies(operator, t, occlude_left=(n % 600) < 6 and n > 0)))
    sim.stream(frames, rate_hz=120.0)
    server.wait(timeout=120)
    bridge.send_signal(signal.SIGTERM)
    out, _ = bridge.communicate(timeout=30)
    sim.close()
    summary = json.loads(out.strip().splitlines()[-1])
    data = json.loads(report.read_text())
    stream = {cause: n for cause, n in data["rejected"].items() if n}
    hands = {k: data["tracking_by_link"][k]["E_l_pos"] for k in ("left_hand", "right_hand")}
    print(json.dumps({
        "seconds": seconds, "bridge": summary, "calibrated": data["calibrated"],
        "calibration": {k: data["calibration"][k] for k in ("at_s", "source", "frames", "span_s")}
        if data.get("calibration") else None,
        "safety_holds": data["safety_holds"], "rejected_by_cause": stream, "hands_E_l_pos_m": hands,
        "latency": data.get("latency")}, default=float))


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0)
