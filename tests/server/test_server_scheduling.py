"""Real-time scheduling of the server's threads (server.app.scheduling), checked against the kernel.

Each case runs in a child interpreter, so pytest's own threads keep their policy. Policies are
read back from /proc/<pid>/task/<tid>/stat (fields 40 and 41: rt_priority and policy), an
independent view of what `sched_setscheduler` did.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from server.app.scheduling import check_priority
from tests.recordings.test_recordings_server_crash import free_port, start_server, wait_calibrated

ROOT = Path(__file__).resolve().parents[2]
SCHED_FIFO = 1


def kernel_policies(pid: int) -> dict[int, tuple[int, int]]:
    """Thread id -> (policy, rt_priority) for every thread of `pid`, from /proc."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        # After the ")" the fields start at number 3 (state): rt_priority is 40, policy 41.
        out[int(task.name)] = (int(fields[38]), int(fields[37]))
    return out


CHILD = r"""
import json, os, subprocess, sys, threading
from server.app.scheduling import (inherited_fifo, lower_current_thread, normal_priority,
                                   thread_policy)

def child_policy():
    return int(subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                              capture_output=True, text=True).stdout)

seen = {}
def worker():
    seen["thread"] = thread_policy()
    with normal_priority():
        seen["child_in_normal_block"] = child_policy()
    seen["thread_after_block"] = thread_policy()
def background():
    lower_current_thread()
    seen["background"] = thread_policy()
    seen["background_child"] = child_policy()

with inherited_fifo(20) as got:
    seen["inside"] = thread_policy()
    for target in (worker, background):
        t = threading.Thread(target=target); t.start(); t.join()
seen["after"] = thread_policy()
seen["got"] = got.as_dict()
print(json.dumps(seen))
"""


def run_child(code: str) -> dict:
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                            text=True, timeout=60,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_threads_started_inside_inherit_fifo_and_children_and_the_caller_do_not():
    seen = run_child(CHILD)
    if seen["got"]["policy"] == "normal":  # a machine that does not permit SCHED_FIFO
        assert "not permitted" in seen["got"]["reason"]
        assert seen["thread"] == ["normal", 0]
        return
    assert seen["got"] == {"policy": "fifo", "loop_priority": 20, "thread_priority": 19,
                           "reason": None}
    assert seen["inside"] == ["fifo", 19]
    assert seen["thread"] == ["fifo", 19]  # inherited by a thread started inside
    assert seen["child_in_normal_block"] == 0  # SCHED_OTHER: a process started for long work
    assert seen["thread_after_block"] == ["fifo", 19]
    assert seen["background"] == ["normal", 0]
    assert seen["background_child"] == 0
    assert seen["after"] == ["normal", 0]  # the caller gets its policy back


UNPRIVILEGED_CHILD = r"""
import json, os, resource, threading
from server.app.scheduling import inherited_fifo, thread_policy

# An ordinary user: no real-time budget, and no capabilities once the effective uid is not 0.
resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
os.seteuid(65534)
seen = {}
with inherited_fifo(20) as got:
    seen["inside"] = thread_policy()
    t = threading.Thread(target=lambda: seen.update(thread=thread_policy())); t.start(); t.join()
seen["after"] = thread_policy()
seen["got"] = got.as_dict()
print(json.dumps(seen))
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to drop privileges")
def test_without_permission_the_server_keeps_normal_scheduling_and_says_why():
    seen = run_child(UNPRIVILEGED_CHILD)
    assert seen["got"]["policy"] == "normal"
    assert "SCHED_FIFO not permitted" in seen["got"]["reason"]
    assert seen["inside"] == seen["thread"] == seen["after"] == ["normal", 0]


def test_priority_range():
    for ok in (0, 2, 20, 99):
        check_priority(ok)
    for bad in (1, -3, 100):
        with pytest.raises(ValueError, match="--rt-priority"):
            check_priority(bad)


def test_serve_refuses_a_priority_out_of_range_in_one_line():
    result = subprocess.run([sys.executable, "-m", "server.cli", "serve", "--rt-priority", "150"],
                            cwd=ROOT, capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert result.returncode != 0
    assert "--rt-priority must be 0" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.slow
def test_real_server_runs_every_thread_fifo_and_the_loop_one_above(tmp_path):
    """`extremcontrol serve` at its default priority: the kernel's view of every thread."""
    port = free_port()
    server = start_server(tmp_path, port)
    try:
        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10.0)
        wait_calibrated(client, server)
        status = client.get("/api/status").json()
        scheduling = status["scheduling"]
        policies = kernel_policies(server.pid)
        loop = policies.pop(scheduling["loop_thread_id"])
        if scheduling["policy"] == "normal":
            assert "not permitted" in scheduling["reason"]
            assert loop == (0, 0)
            return
        assert scheduling["loop_priority"] == 20
        assert loop == (SCHED_FIFO, 20)
        # The main thread gets its policy back; the threads the server started (zenoh, API,
        # publisher, recorder, state output, ...) keep FIFO 19; threads that imports started
        # before (an allocator's, a thread pool's) keep their normal policy.
        assert policies.pop(server.pid) == (0, 0)
        assert set(policies.values()) <= {(SCHED_FIFO, 19), (0, 0)}, policies
        assert list(policies.values()).count((SCHED_FIFO, 19)) >= 5, policies
    finally:
        server.terminate()
        server.wait(timeout=30)
