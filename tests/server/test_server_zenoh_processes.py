"""A synthetic operator in one process drives the server in another, over real zenoh."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from server.io.zenoh_config import free_tcp_endpoint


@pytest.mark.slow
def test_operator_process_drives_server_process_and_hands_track_within_5_cm(tmp_path):
    endpoint = free_tcp_endpoint()
    report = tmp_path / "report.json"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    server = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--headless", "--source", "mocap",
         "--duration", "12", "--listen", endpoint, "--report", str(report)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        publisher = subprocess.run(
            [sys.executable, "-m", "server.cli", "publish", "--source", "mocap", "--motion",
             "reach", "--duration", "20", "--connect", endpoint, "--wait", "20", "--quiet"],
            capture_output=True, text=True, timeout=90, env=env)
        out, err = server.communicate(timeout=60)
    finally:
        server.kill()
    assert server.returncode == 0, err.decode()[-2000:]
    assert publisher.returncode == 0, publisher.stderr[-2000:]
    result = json.loads(report.read_text())
    assert result["source"] == "mocap" and result["calibrated"]
    assert result["realtime"] is True and result["ticks"] >= 12 * 50 - 1
    for hand in ("left_hand", "right_hand"):
        assert result["tracking_by_link"][hand]["E_l_pos"] < 0.05, result["tracking_by_link"]
    assert sum(result["rejected"].values()) == 0
