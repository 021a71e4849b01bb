"""server: the real-time teleoperation server, in wings that import one way
(cli → bench → app → loop / operators → io).

- `server.io`: the input side: wire format v1, stream bases, body maps, ingestion, stream
  health, zenoh configuration, the replay file format.
- `server.loop`: the loop that owns the simulation, its commands, status, safety, tuning,
  latency estimates and calibration store.
- `server.operators`: operators without hardware: the synthetic operator, streams, the publisher.
- `server.app`: the process: runtime, control API, headless runs, scheduling, state out.
- `server.cli`: the `extremcontrol` command line.
- `server.bench`: benchmarks and experiments that print JSON.

Re-exported here: the input side (`server.io`), what an integrator needs to feed the server.
"""

from server.io import *  # noqa: F403 - the input side is this package's face
from server.io import __all__ as _io_all

__all__ = list(_io_all)
