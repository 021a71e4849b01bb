"""`extremcontrol router`: zenoh's own router (a session in router mode), for a lab without
Eclipse's `zenohd` binary. Bridges, publishers and servers on other machines connect to it; it
routes every key between them. `zenohd --listen tcp/0.0.0.0:7447` does the same job."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

__all__ = ["add_router"]


def add_router(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("router", help="zenoh's router (router mode) for bridges, "
                            "publishers and servers on different machines")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", required=True,
                   help="endpoint to accept sessions on, repeatable (e.g. tcp/0.0.0.0:7447)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another router to join, repeatable")

    def run(args: argparse.Namespace) -> int:
        from server.io.zenoh_config import ZenohCfg

        session = ZenohCfg(mode="router", listen=args.listen, connect=args.connect).open()
        stop = threading.Event()
        for signum in (signal.SIGTERM, signal.SIGINT):
            signal.signal(signum, lambda *_: stop.set())
        print(json.dumps({"router": session.zid().__str__(), "listen": args.listen,
                          "connect": args.connect}), flush=True)
        started = time.monotonic()
        try:
            stop.wait()
        finally:
            session.close()
        print(f"router stopped after {time.monotonic() - started:.0f} s", file=sys.stderr)
        return 0

    p.set_defaults(run=run)
