"""Across machines: a streamer on the capture PC, zenoh's router on another, the server on a third,
the browser on a fourth; four Linux network namespaces with their own addresses, linked only
capture–router, router–server and server–browser (no IP forwarding), so the pose stream can only
pass through the router (docs/wire-format.md, *Across machines*).

Needs root (CAP_NET_ADMIN) for `ip netns`; skipped, saying why, where that is not allowed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "across-machines-token"
NET = "10.213"
# (namespace a, address a, namespace b, address b) per link.
LINKS = (("capture", f"{NET}.1.1", "router", f"{NET}.1.2"),
         ("server", f"{NET}.2.1", "router", f"{NET}.2.2"),
         ("browser", f"{NET}.3.1", "server", f"{NET}.3.2"))


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def namespaces():
    tag = f"{os.getpid() % 100000}"
    names = {role: f"ec{role[:3]}{tag}" for role in ("capture", "router", "server", "browser")}
    try:
        _ip("netns", "add", names["capture"])
    except (OSError, subprocess.CalledProcessError) as exc:
        detail = getattr(exc, "stderr", "") or exc
        pytest.skip(f"network namespaces not available here: {detail}")
    try:
        for role in ("router", "server", "browser"):
            _ip("netns", "add", names[role])
        for ns in names.values():
            _ip("-n", ns, "link", "set", "lo", "up")
        for k, (a, addr_a, b, addr_b) in enumerate(LINKS):
            va, vb = f"ve{tag}{k}a", f"ve{tag}{k}b"
            _ip("link", "add", va, "netns", names[a], "type", "veth", "peer", "name", vb,
                "netns", names[b])
            _ip("-n", names[a], "addr", "add", f"{addr_a}/24", "dev", va)
            _ip("-n", names[b], "addr", "add", f"{addr_b}/24", "dev", vb)
            _ip("-n", names[a], "link", "set", va, "up")
            _ip("-n", names[b], "link", "set", vb, "up")
        yield names
    finally:
        for ns in names.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def _in(ns: str, *command: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(["ip", "netns", "exec", ns, *command], cwd=ROOT, env=env, **kw)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "server.cli", *args]


def _get(ns: str, url: str) -> tuple[int, bytes]:
    """GET `url` from inside namespace `ns` (the browser's machine)."""
    code = (f"import sys, urllib.request as u\n"
            f"r = u.urlopen(u.Request({url!r}, headers={{'Authorization': 'Bearer {TOKEN}'}}),"
            f" timeout=5)\nsys.stdout.buffer.write(r.read())")
    done = subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", code],
                          capture_output=True, timeout=30)
    return done.returncode, done.stdout


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.mark.slow
def test_streamer_router_server_and_browser_on_four_machines(namespaces, tmp_path):
    router_ep = {"capture": f"tcp/{NET}.1.2:7447", "server": f"tcp/{NET}.2.2:7447"}
    # Streamer and server are zenoh clients of the router (docs/wire-format.md, *Across
    # machines*): a client sends and receives through its router only.
    configs = {}
    for role, endpoint in router_ep.items():
        configs[role] = tmp_path / f"{role}.json5"
        configs[role].write_text(json.dumps({"mode": "client",
                                             "connect": {"endpoints": [endpoint]},
                                             "scouting": {"multicast": {"enabled": False}}}))
    started = []
    try:
        router = _in(namespaces["router"], *_cli("router", "--listen", router_ep["capture"],
                                                 "--listen", router_ep["server"]),
                     stdout=subprocess.PIPE, text=True)
        started.append(router)
        assert "router" in json.loads(router.stdout.readline())
        server = _in(namespaces["server"], *_cli(
            "serve", "--source", "mocap", "--zenoh-config", str(configs["server"]),
            "--host", "0.0.0.0", "--expose", "--token", TOKEN, "--api-port", "8000",
            "--port", "8080", "--data-dir", str(tmp_path / "data"), "--rt-priority", "0"),
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        started.append(server)
        publisher = _in(namespaces["capture"], *_cli(
            "publish", "--source", "mocap", "--motion", "calibration", "--zenoh-config",
            str(configs["capture"]), "--duration", "inf", "--wait", "60", "--quiet"),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        started.append(publisher)

        status, deadline = {}, time.monotonic() + 120
        while time.monotonic() < deadline:
            code, body = _get(namespaces["browser"], f"http://{NET}.3.2:8000/api/status")
            status = json.loads(body) if code == 0 and body else {}
            if status.get("calibrated") and status.get("safety") == "running":
                break
            assert server.poll() is None, server.stderr.read().decode()[-2000:]
            time.sleep(1.0)
        assert status.get("calibrated") and status.get("safety") == "running", {
            k: status.get(k) for k in ("safety", "sources", "calibration_error",
                                       "calibration_check")}
        code, body = _get(namespaces["browser"], f"http://{NET}.3.2:8000/api/streams")
        streams = json.loads(body)
        print("streams seen by the server:", streams)
        mocap = streams["streams"]["mocap"]
        assert mocap["frames"] > 100 and mocap["rejected"] == {}
        assert 60.0 < mocap["rate_hz"] < 180.0  # 120 Hz, give or take a busy machine
        code, page = _get(namespaces["browser"], f"http://{NET}.3.2:8080/")
        assert code == 0 and b"<html" in page.lower()

        # Traffic only between neighbours: the capture PC cannot reach the server's machine.
        probe = ("import socket\ns = socket.socket(); s.settimeout(2)\n"
                 f"print(s.connect_ex(('{NET}.2.1', 8000)))")
        done = subprocess.run(["ip", "netns", "exec", namespaces["capture"], sys.executable,
                               "-c", probe], capture_output=True, text=True, timeout=30)
        assert done.stdout.strip() not in ("", "0"), done
    finally:
        for process in reversed(started):
            _stop(process)

