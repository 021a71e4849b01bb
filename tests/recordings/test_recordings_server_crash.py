"""The real server, SIGKILLed while it records, then started again on the same data folder.

The server runs as its own process (`extremcontrol serve`, real time, the synthetic operator
over zenoh, the API over HTTP). One episode is recorded and finished, a second is started and the
process is killed with SIGKILL. The restarted server recovers the second episode, marked
"interrupted" with all but about the last second of its ticks; the first is byte-identical.
"""

from __future__ import annotations

import hashlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from server.io.zenoh_config import free_tcp_endpoint

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data: Path, port: int) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--no-console", "--api-port", str(port),
         "--listen", free_tcp_endpoint(), "--data-dir", str(data)],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def wait_calibrated(client: httpx.Client, server: subprocess.Popen, timeout_s: float = 90.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert server.poll() is None, server.stderr.read()[-2000:]
        try:
            if client.get("/api/status").json().get("calibrated"):
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError("the server never came up calibrated")


def hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_sigkill_while_recording_loses_at_most_a_second_and_never_a_finished_episode(tmp_path):
    data = tmp_path / "data"
    port = free_port()
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10.0)
    server = start_server(data, port)
    try:
        wait_calibrated(client, server)
        first = client.post("/api/recording/start", json={"task": "finished"}).json()["episode"]
        time.sleep(2.0)
        client.post("/api/recording/stop").raise_for_status()
        deadline = time.monotonic() + 20
        while client.get("/api/episodes").json()["episodes"][0]["status"] != "finished":
            assert time.monotonic() < deadline
            time.sleep(0.1)
        before = hashes(data / "episodes" / first)
        second = client.post("/api/recording/start", json={"task": "killed"}).json()["episode"]
        time.sleep(4.0)
        ticks_before_kill = client.get("/api/status").json()["recording"]["ticks"]
        server.send_signal(signal.SIGKILL)
        server.wait(timeout=10)
    finally:
        if server.poll() is None:
            server.kill()

    restarted = start_server(data, port)
    try:
        wait_calibrated(client, restarted)
        episodes = {e["id"]: e for e in client.get("/api/episodes").json()["episodes"]}
    finally:
        restarted.send_signal(signal.SIGINT)
        try:
            restarted.wait(timeout=20)
        except subprocess.TimeoutExpired:
            restarted.kill()
        client.close()
    assert episodes[first]["status"] == "finished"
    assert hashes(data / "episodes" / first) == before
    interrupted = episodes[second]
    assert interrupted["status"] == "interrupted"
    # Flushed at least every 0.5 s: at most about a second of 50 Hz ticks is lost.
    assert interrupted["ticks"] >= ticks_before_kill - 50, (interrupted, ticks_before_kill)


@pytest.mark.slow
def test_sigterm_stops_the_server_cleanly_and_finishes_the_open_episode(tmp_path):
    data = tmp_path / "data"
    port = free_port()
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10.0)
    server = start_server(data, port)
    try:
        wait_calibrated(client, server)
        episode = client.post("/api/recording/start", json={"task": "open"}).json()["episode"]
        # Enough ticks written before the signal, however fast this machine ticks (a busy 2-core
        # VM wrote 40 in 1.5 s).
        deadline = time.monotonic() + 30.0
        while client.get("/api/status").json()["recording"]["ticks"] <= 60:
            assert time.monotonic() < deadline, "the recording wrote no 60 ticks in 30 s"
            time.sleep(0.2)
        server.send_signal(signal.SIGTERM)
        assert server.wait(timeout=30) == 0, server.stderr.read()[-2000:]
    finally:
        if server.poll() is None:
            server.kill()
        client.close()
    from recordings import Recorder

    recorder = Recorder(data)  # no recovery needed: the episode was closed on the way out
    try:
        episodes = {e["id"]: e for e in recorder.list_episodes()}
    finally:
        recorder.close()
    assert episodes[episode]["status"] == "finished" and episodes[episode]["ticks"] > 50
