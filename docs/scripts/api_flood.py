"""What a flood of API clients costs the loop: ticks per second while 8 client threads in another
process send one kind of request as fast as they are answered, 5 s per kind.

    MENAGERIE_ROOT=../shared/menagerie .venv/bin/python docs/scripts/api_flood.py [RT_PRIORITY]

RT_PRIORITY is the server's `--rt-priority` (20, the default of `extremcontrol serve`; 0: normal
scheduling). Prints one JSON line per kind: "idle", "status" (GET /api/status), "401" (a wrong
token), "tuning" (POST /api/tuning).
"""

import json
import socket
import subprocess
import sys
import tempfile
import time

from server.app.runtime import ServeCfg, TeleopServer
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint

CLIENTS = r'''
import httpx, json, sys, threading, time
url, kind = sys.argv[1], sys.argv[2]
count, stop = [0], time.monotonic() + 5.0
def run():
    token = "wrong" if kind == "401" else "secret"
    with httpx.Client(base_url=url, timeout=10, headers={"Authorization": f"Bearer {token}"}) as c:
        while time.monotonic() < stop:
            if kind == "tuning":
                c.post("/api/tuning", json={"eta_arms": 0.9})
            else:
                c.get("/api/status")
            count[0] += 1
threads = [threading.Thread(target=run) for _ in range(8)]
[t.start() for t in threads]
[t.join() for t in threads]
print(json.dumps({"requests": count[0]}))
'''


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    priority = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    cfg = ServeCfg(zenoh=ZenohCfg(listen=[free_tcp_endpoint()]), api_port=free_port(),
                   console=False, realtime_priority=priority, token="secret",
                   data_dir=tempfile.mkdtemp())
    server = TeleopServer(cfg).start()
    try:
        time.sleep(3.0)  # calibrated and tracking
        for kind in ("idle", "status", "401", "tuning"):
            start, ticks = time.monotonic(), server.loop.ticks
            requests = 0
            if kind == "idle":
                time.sleep(5.0)
            else:
                out = subprocess.run([sys.executable, "-c", CLIENTS,
                                      f"http://127.0.0.1:{cfg.api_port}", kind],
                                     capture_output=True, text=True, check=True)
                requests = json.loads(out.stdout.strip().splitlines()[-1])["requests"]
            wall = time.monotonic() - start
            print(json.dumps({"kind": kind, "rt_priority": priority,
                              "ticks_per_s": round((server.loop.ticks - ticks) / wall, 1),
                              "requests_per_s": round(requests / wall)}), flush=True)
    finally:
        server.stop()


if __name__ == "__main__":
    main()
