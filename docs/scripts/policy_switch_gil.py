"""What preparing a policy switch costs, and how long it keeps another thread from running: a
ticker thread sleeps 1 ms in a loop and records its longest wake-up gap while the main thread
prepares switches the way the loop's worker does (`TeleopLoop._prepare_build`).

    MENAGERIE_ROOT=../shared/menagerie .venv/bin/python docs/scripts/policy_switch_gil.py

Prints one JSON line per switch: its wall time and the ticker's longest gap [ms]. A gap far
above 1 ms is the switch holding the interpreter lock (compiling a model held it 0.3-1.3 s).
"""

import json
import threading
import time

from server.io.ingest import FrameStore
from server.loop.policy_building import warm_policy_switches
from server.loop.teleop_loop import LoopCfg, TeleopLoop


def main() -> None:
    loop = TeleopLoop(LoopCfg(realtime=False), FrameStore())
    warm_policy_switches(None, loop.cfg.timestep)  # as the server does before its loop runs
    gaps: list[float] = []
    stop = threading.Event()

    def ticker() -> None:
        last = time.perf_counter()
        while not stop.is_set():
            time.sleep(0.001)
            now = time.perf_counter()
            gaps.append(now - last)
            last = now

    threading.Thread(target=ticker, daemon=True).start()
    time.sleep(0.1)
    for policy in ("loco-ik", "ik") * 3:
        gaps.clear()
        start = time.perf_counter()
        loop._prepare_build(policy)
        wall = time.perf_counter() - start
        print(json.dumps({"policy": policy, "prepare_ms": round(1e3 * wall, 1),
                          "longest_gap_ms": round(1e3 * max(gaps, default=0.0), 1)}), flush=True)
    stop.set()


if __name__ == "__main__":
    main()
