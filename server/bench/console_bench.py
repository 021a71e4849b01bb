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


def _misses_during(server, clock: _TickClock, action, after_s: float) -> dict:
    """Missed deadlines and the longest tick gap from `action()` until `after_s` after it
    returned (the event and its aftermath)."""
    loop = server.loop
    before = dict(misses=loop.deadline_misses, stalls=loop.stalls, ticks=loop.ticks)
    first = len(clock.wall_ns)
    started = time.monotonic()
    answer = action()
    took = time.monotonic() - started
    time.sleep(after_s)
    intervals = np.diff(np.array(clock.wall_ns[first:], dtype=float)) * 1e-6
    return {"deadline_misses": loop.deadline_misses - before["misses"],
            "stalls": loop.stalls - before["stalls"], "ticks": loop.ticks - before["ticks"],
            "action_s": round(took, 2), "after_s": after_s,
            "longest_tick_gap_ms": round(float(intervals.max()), 1) if intervals.size else None,
            **({"answer": answer} if isinstance(answer, dict) else {})}


class _PageInChild:
    """A headless Chromium showing the console, driven from a child process (`python -m
    console.browser`) at normal priority: what a real operator's browser costs the server, without
    Playwright's in-process work."""

    def __init__(self, url: str) -> None:
        import subprocess
        import sys

        from server.app.scheduling import normal_priority

        with normal_priority():
            self.child = subprocess.Popen([sys.executable, "-m", "console.browser", url],
                                          stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                          text=True)

    def wait_loaded(self, timeout_s: float = 180.0) -> None:
        import select

        ready, _, _ = select.select([self.child.stdout], [], [], timeout_s)
        line = self.child.stdout.readline() if ready else ""
        if line.strip() != "loaded":
            self.close()
            raise RuntimeError("the console did not load in the child browser")

    def close(self) -> None:
        try:
            self.child.stdin.close()
            self.child.wait(timeout=30)
        except Exception:  # noqa: BLE001 - a benchmark's browser: kill what is left
            self.child.kill()


def run_console_events(server, clock: _TickClock, *, repeats: int = 3,
                       after_s: float = 5.0) -> dict:
    """The two moments the console used to cost the loop most: a browser loading the page and a
    policy switch with the page open. `repeats` of each (a fresh browser each load); per repeat
    the missed deadlines from the start of the event until `after_s` after it finished."""
    from server.loop import commands as cmd

    loads, switches = [], []
    pages: list[_PageInChild] = []

    def load() -> None:
        pages.append(_PageInChild(server.console.url))
        pages[-1].wait_loaded()

    for _ in tqdm(range(repeats), desc="page loads", leave=False):
        _resume(server.loop)
        if pages:
            pages[-1].close()
            time.sleep(2.0)
        loads.append(_misses_during(server, clock, load, after_s))
    page = pages[-1] if pages else None
    try:
        # The same span with the page open and nothing happening: what the events add to it.
        quiet = [_misses_during(server, clock, lambda: None, after_s) for _ in range(repeats)]
        # ik -> ik rebuilds the same policy (the switch alone); loco-ik's own ticks cost more
        # than ik's, so the span after a switch to it also shows that policy's steady cost.
        for policy in tqdm(["ik"] * repeats + ["loco-ik", "ik"], desc="policy switches",
                           leave=False):
            _resume(server.loop)
            before = server.loop.policy.name
            switches.append({"from": before, "to": policy, **_misses_during(
                server, clock, lambda p=policy: server.loop.submit(cmd.SetPolicy(p)).result(
                    timeout=120.0), after_s)})
    finally:
        if page is not None:
            page.close()
    same = [r["deadline_misses"] for r in switches if r["from"] == r["to"] == "ik"]
    return {"page_open_quiet": quiet, "page_load": loads, "policy_switch": switches,
            "page_open_quiet_misses_median": float(np.median([r["deadline_misses"]
                                                              for r in quiet])),
            "page_load_misses_median": float(np.median([r["deadline_misses"] for r in loads])),
            "ik_to_ik_switch_misses_median": float(np.median(same)) if same else None}


def run_console_benchmark(duration_s: float = 30.0, timestep: float = 0.001,
                          settle_s: float = 5.0, priority: int = 20,
                          events_only: bool = False) -> dict:
    """Both phases and the events (page load, policy switch); returns the JSON-able result.
    `events_only` skips the phases (a quick before/after of the events)."""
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
            if events_only:
                result["events"] = run_console_events(server, clock)
                return result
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
            result["events"] = run_console_events(server, clock)
        finally:
            server.stop()
    return result
