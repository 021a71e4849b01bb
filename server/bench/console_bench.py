"""Does the loop hold real time with the console open? (`extremcontrol bench console`)

A real server (synthetic operator over zenoh on loopback, real-time loop, API, console) runs for
`duration_s` per phase: with no browser and with the console open in one headless Chromium, each
at normal scheduling and at the real-time priority `extremcontrol serve` uses by default (all of
the server's threads SCHED_FIFO, the loop one above: `server.app.scheduling`), switched in the same
process; then with the 3D view paused (the browser still connected). Per phase:
real-time factor (simulated over wall time), missed deadlines, stalls, safe holds, tick interval
percentiles, the server process's CPU use, and, with the browser, the console's render rate and
cost and the browser's CPU use (Chromium and its Playwright driver: this run's processes only).
"""

from __future__ import annotations

import os
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

NOTE = ("2-core machine shared with other engineers' test runs: absolute timings are noisy; "
        "compare the two phases of one run")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_s(pids: list[int]) -> float:
    """User + system CPU seconds of processes (Linux /proc; 0 where unreadable)."""
    total = 0.0
    tick = os.sysconf("SC_CLK_TCK")
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            pass
    return total


def _realtime_threads(pids: list[int]) -> int:
    """How many threads of these processes run a real-time policy (the browser's: should be 0)."""
    count = 0
    for pid in pids:
        try:
            tasks = list(Path(f"/proc/{pid}/task").iterdir())
        except OSError:
            continue
        for task in tasks:
            try:
                if int((task / "stat").read_text().rsplit(")", 1)[1].split()[38]) != 0:
                    count += 1
            except (OSError, IndexError, ValueError):
                pass
    return count


class _TickClock:
    """A loop listener that keeps each tick's wall time (for interval percentiles)."""

    def __init__(self) -> None:
        self.wall_ns: list[int] = []

    def __call__(self, record) -> None:
        self.wall_ns.append(time.monotonic_ns())


def _resume(loop) -> None:
    """Leave a safe hold left by the previous phase, so both phases run the same work."""
    from server.errors import CommandRejected
    from server.loop import commands as cmd

    if loop.safety.state in ("hold", "damped"):
        try:
            loop.submit(cmd.Resume()).result(timeout=5.0)
        except (CommandRejected, TimeoutError):
            pass


def _phase(server, clock: _TickClock, duration_s: float, label: str, extra_pids=()) -> dict:
    loop = server.loop
    _resume(loop)
    console = server.console
    before = dict(sim=loop.sim.time, misses=loop.deadline_misses, stalls=loop.stalls,
                  holds=loop.safety.holds, ticks=loop.ticks, cpu=time.process_time(),
                  browser=_cpu_s(list(extra_pids)), frames=console.scene.frames if console else 0)
    start = time.monotonic()
    first = len(clock.wall_ns)
    for _ in tqdm(range(int(duration_s)), desc=label, unit="s", leave=False):
        time.sleep(1.0)
    wall = time.monotonic() - start
    ticks = loop.ticks - before["ticks"]
    intervals = np.diff(np.array(clock.wall_ns[first:], dtype=float)) * 1e-6
    out = {
        "wall_s": round(wall, 2), "ticks": ticks,
        "real_time_factor": round((loop.sim.time - before["sim"]) / wall, 4),
        "deadline_misses": loop.deadline_misses - before["misses"],
        "deadline_miss_rate": round((loop.deadline_misses - before["misses"]) / max(ticks, 1), 4),
        "stalls": loop.stalls - before["stalls"], "safe_holds": loop.safety.holds - before["holds"],
        "tick_interval_ms": {"p50": round(float(np.percentile(intervals, 50)), 2),
                             "p99": round(float(np.percentile(intervals, 99)), 2),
                             "max": round(float(intervals.max()), 2)} if intervals.size else None,
        "server_cpu_percent": round(100 * (time.process_time() - before["cpu"]) / wall, 1),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    if extra_pids:
        out["browser_realtime_threads"] = _realtime_threads(list(extra_pids))
        out["browser_cpu_percent"] = round(100 * (_cpu_s(list(extra_pids)) - before["browser"])
                                           / wall, 1)
    if console is not None:
        frames = console.scene.frames - before["frames"]
        recent = np.array(console.render_ms[-max(frames, 1):])
        out["console_render_hz"] = round(frames / wall, 1)
        if frames and recent.size:
            out["console_render_ms"] = {"p50": round(float(np.percentile(recent, 50)), 2),
                                        "p99": round(float(np.percentile(recent, 99)), 2)}
    return out


def _set_scheduling(realtime: bool, priority: int) -> str:
    """Switch every thread of this process to the real-time policy or back to normal, except
    the calling one: it starts the browser, which must not inherit a real-time policy (a
    browser at the server's priority takes the cores from it). Returns the policy in force."""
    import threading

    from server.app.scheduling import set_all_threads

    loop_tid = next(t.native_id for t in threading.enumerate() if t.name == "loop")
    set_all_threads(priority - 1 if realtime else None, loop_tid=loop_tid,
                    loop_priority=priority, keep=(threading.get_native_id(),))
    return "fifo" if realtime else "normal"


def run_console_benchmark(duration_s: float = 30.0, timestep: float = 0.001,
                          settle_s: float = 5.0, priority: int = 20) -> dict:
    """Both phases; returns the JSON-able result."""
    from playwright.sync_api import sync_playwright

    from console.browser import descendants, launch_chromium, wait_for_console
    from server.app.runtime import ServeCfg, TeleopServer
    from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint
    from server.loop import LoopCfg

    with tempfile.TemporaryDirectory() as data:
        cfg = ServeCfg(loop=LoopCfg(timestep=timestep),
                       zenoh=ZenohCfg(listen=[free_tcp_endpoint()]), api_port=_free_port(),
                       console_port=_free_port(), data_dir=Path(data),
                       realtime_priority=priority)
        server = TeleopServer(cfg).start()
        clock = _TickClock()
        server.loop.listeners.append(clock)
        try:
            deadline = time.monotonic() + 60
            while server.loop.safety.state != "running" and time.monotonic() < deadline:
                time.sleep(0.2)
            time.sleep(settle_s)
            result = {"config": {"timestep_s": timestep, "policy_hz": cfg.loop.policy_hz,
                                 "policy": server.loop.policy.name,
                                 "base_mode": server.loop.base_mode,
                                 "render_hz": server.console.cfg.render_hz,
                                 "phase_s": duration_s, "cpus": os.cpu_count()},
                      "note": NOTE, "scheduling": server.scheduling.as_dict()}
            realtime = server.scheduling.policy == "fifo"
            if realtime:
                _set_scheduling(False, priority)
                result["no_client_normal_priority"] = _phase(server, clock, duration_s,
                                                             "no client, normal priority")
                _set_scheduling(True, priority)
            result["no_client"] = _phase(server, clock, duration_s, "no client")
            with sync_playwright() as playwright:
                browser = launch_chromium(playwright)
                page = browser.new_page(viewport={"width": 1600, "height": 1000})
                started = time.monotonic()
                page.goto(server.console.url)
                wait_for_console(page)
                result["console_load_s"] = round(time.monotonic() - started, 1)
                time.sleep(settle_s)
                pids = descendants(os.getpid())
                result["one_browser"] = _phase(server, clock, duration_s, "one browser",
                                               extra_pids=pids)
                if realtime:
                    # The baseline: the same server and browser at normal scheduling. It runs
                    # second because a starved server leaves the page a backlog of scene
                    # updates that takes a while to drain.
                    _set_scheduling(False, priority)
                    result["one_browser_normal_priority"] = _phase(
                        server, clock, duration_s, "one browser, normal priority",
                        extra_pids=pids)
                    _set_scheduling(True, priority)
                    time.sleep(settle_s)
                # Diagnosis: the same browser with the 3D view paused (no scene updates, no
                # redraws) separates the cost of drawing the robot from that of a connected page.
                server.console.cfg.render_hz = 0.0
                result["one_browser_view_paused"] = _phase(server, clock, duration_s,
                                                           "view paused", extra_pids=pids)
                browser.close()
        finally:
            server.stop()
    return result
