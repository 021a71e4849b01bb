"""The teleoperation server as one process: zenoh ingestion, the loop thread, the control API,
the console, the synthetic operator and the state publisher, started and stopped together.
"""

from __future__ import annotations

import ipaddress
import re
import secrets
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import uvicorn

from console.config import ConsoleCfg
from recordings.integration import attach
from recordings.recorder import Recorder, RecorderCfg
from server.app.api import create_app
from server.app.headless import OperatorCfg
from server.app.scheduling import Scheduling, inherited_fifo, normal_priority, raise_current_thread
from server.app.state_out import StatePublisher
from server.errors import ServerError
from server.io.ingest import FrameStore, ZenohIngest, load_body_maps
from server.io.zenoh_config import ZenohCfg
from server.loop.calibration_store import CalibrationStore
from server.loop.policy_building import warm_policy_switches
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.source_registry import make_stream
from server.operators.streams import ReplayStream, SyntheticStream, ZenohPublisherThread
from server.operators.synthetic_operator import (
    MOTIONS,
    MotionCfg,
)


@dataclass(kw_only=True)
class ServeCfg:
    """The teleoperation server: loop, operator, zenoh, API, console and recorder.

    Attributes:
        loop: The loop (real time).
        operator: The synthetic operator, started when the source is "synthetic".
        zenoh: The server's zenoh session (listens on tcp/127.0.0.1:7447 by default).
        host: Interface for the API and console; anything but loopback needs `expose`.
        api_port: Port of the control API (OpenAPI at /docs).
        console_port: Port of the web console.
        console: Serve the web console.
        expose: Allow a non-loopback host; the API then requires a bearer token.
        token: The token (generated and printed if exposed without one).
        data_dir: Calibrations, episodes and reports live here.
        publish_state: Publish robot state and targets on zenoh at the policy rate.
        calibration_file: Load this calibration at start instead of calibrating.
        realtime_priority: SCHED_FIFO priority of the loop thread, the server's other threads
            one below, where the OS permits it (0: normal scheduling); see
            `server.app.scheduling` for why all of them.
        body_maps: Per source id, a body map file (docs/wire-format.md) mapping that source's
            rigid bodies or devices to the tracked links; other sources use their style's
            default map.
        recorder: The episode recorder's flush, batch and queue settings.
        console_cfg: The web console's rates and timings.
    """

    loop: LoopCfg = field(default_factory=LoopCfg)
    operator: OperatorCfg = field(default_factory=OperatorCfg)
    zenoh: ZenohCfg = field(default_factory=ZenohCfg)
    host: str = "127.0.0.1"
    api_port: int = 8081
    console_port: int = 8080
    console: bool = True
    expose: bool = False
    token: str | None = None
    data_dir: Path = Path("data")
    publish_state: bool = True
    calibration_file: str | None = None
    realtime_priority: int = 20
    body_maps: dict[str, str] = field(default_factory=dict)
    recorder: RecorderCfg = field(default_factory=RecorderCfg)
    console_cfg: ConsoleCfg = field(default_factory=ConsoleCfg)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class TeleopServer:
    """Owns every part of a running server; `start()`, then `stop()` (or use as a context)."""

    def __init__(self, cfg: ServeCfg):
        self.cfg = cfg
        if not _is_loopback(cfg.host) and not cfg.expose:
            raise ServerError(f"refusing to bind {cfg.host}: servers bind to 127.0.0.1 unless "
                              "told otherwise; pass --expose (the API then requires a token)")
        self.token = cfg.token or (secrets.token_urlsafe(16) if not _is_loopback(cfg.host)
                                   else None)
        self.store = FrameStore(body_maps=load_body_maps(cfg.body_maps),
                                stale_after_s=cfg.loop.safety.stale_after_s)
        self.calibrations = CalibrationStore(Path(cfg.data_dir) / "calibrations")
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.ingest: ZenohIngest | None = None
        self.publisher: ZenohPublisherThread | None = None
        self.loop: TeleopLoop | None = None
        self._api_server: uvicorn.Server | None = None
        self.console = None
        self.state_publisher: StatePublisher | None = None
        self.recorder: Recorder | None = None
        self.replay_publisher: ZenohPublisherThread | None = None
        self.replay_error = ""
        self.scheduling = Scheduling("normal", reason="not started")
        self.loop_thread_id: int | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> TeleopServer:
        # Every thread started from here on inherits the real-time policy (the caller's own
        # thread gets its policy back afterwards).
        with inherited_fifo(self.cfg.realtime_priority) as scheduling:
            self.scheduling = scheduling
            if scheduling.policy != "fifo" and self.cfg.realtime_priority:
                print(f"warning: {scheduling.reason}", file=sys.stderr)
            self._start_parts()
        return self

    def _start_parts(self) -> None:
        cfg = self.cfg
        stream = self._operator_stream()
        if stream is not None:
            cfg.loop.source = stream.source
            self.publisher = ZenohPublisherThread(stream, ZenohCfg(
                mode=cfg.zenoh.mode, listen=[], connect=list(cfg.zenoh.listen)))
        self.loop = TeleopLoop(cfg.loop, self.store, calibrations=self.calibrations)
        # Before the loop runs: compiling models and first imports hold the GIL for up to a
        # second, which a policy switch on the worker would otherwise do while the loop ticks.
        warm_policy_switches(cfg.loop.base_mode, cfg.loop.timestep,
                             (cfg.loop.scene,))
        self.loop.motion_handler = self.set_motion
        self.recorder = Recorder(Path(cfg.data_dir), cfg.recorder)
        recovered = self.recorder.recover()
        if recovered:
            print(f"recovered interrupted episode(s): {', '.join(recovered)}", file=sys.stderr)
        attach(self.loop, self.recorder)
        self.loop.recordings = self.recorder
        self.loop.status_extras["recording"] = self.recorder.status
        self.loop.status_extras["motion"] = lambda: (
            self.operator.motion.motion if getattr(self, "operator", None) else None)
        self.loop.source_handler = self.prepare_replay
        self.loop.replay_supported = True
        self.loop.status_extras["replay_error"] = lambda: self.replay_error
        self.loop.status_extras["scheduling"] = lambda: {
            **self.scheduling.as_dict(), "loop_thread_id": self.loop_thread_id}
        if cfg.calibration_file:
            self.loop.load_calibration_file(cfg.calibration_file)
        # Ingestion opens once the loop exists, so the loop sees a stream from its first frame.
        self.ingest = ZenohIngest(self.store, cfg.zenoh)
        if cfg.publish_state:
            self.state_publisher = StatePublisher(self.ingest.session, self.loop.sim.joint_names)
            self.loop.listeners.append(self.state_publisher.on_tick)
        if cfg.console:
            from console.app import ConsoleServer

            # Before the loop runs: building the 3D scene takes seconds of CPU that would
            # otherwise starve the stream and trip the safe hold right after calibration.
            self.console = ConsoleServer(self.loop, host=cfg.host, port=cfg.console_port,
                                         cfg=cfg.console_cfg, token=self.token)
            self.console.start()
        if self.publisher is not None:
            self.publisher.start()
        self._spawn("loop", self._run_loop)
        self._start_api()

    def _run_loop(self) -> None:
        self.loop_thread_id = threading.get_native_id()
        if self.scheduling.policy == "fifo":
            raise_current_thread(self.scheduling.loop_priority)
        self.loop.run_realtime(self._stop.is_set)

    def _operator_stream(self):
        """The in-process stream of the source (server/operators/source_registry.py), None for
        zenoh; a synthetic operator's motion can be switched later (`set_motion`)."""
        stream = make_stream(self.cfg.loop.source, self.cfg.operator)
        if isinstance(stream, SyntheticStream):
            self.operator = stream.operator
        return stream

    def set_motion(self, motion: str) -> dict:
        """Switch the synthetic operator's motion (called by the loop on a SetMotion command)."""
        if getattr(self, "operator", None) is None:
            raise ServerError("no synthetic operator runs in this server")
        if motion not in MOTIONS:
            raise ServerError(f"unknown motion {motion!r}; choose one of {', '.join(MOTIONS)}")
        current = self.operator.motion
        self.operator.switch(MotionCfg(motion=motion, frequency_hz=current.frequency_hz,
                                       amplitude_m=current.amplitude_m, calibration_s=0.0,
                                       blend_s=1.0))
        return {"motion": motion}

    def start_replay(self, path: str) -> str:
        """Publish a replay file over zenoh like a streamer; returns the source id it will use."""
        source, start = self.prepare_replay(path)
        start()
        return source

    def prepare_replay(self, path: str) -> tuple[str, Callable[[], None]]:
        """Check a replay file; returns the source id it will publish as and `start()`, which
        starts publishing it.

        The loop's `source_handler` (a SetSource("replay:FILE") command): this part touches the
        file (a regular file only: a FIFO would block the open) and runs on the loop's worker
        thread; `start()` runs in the loop thread once the switch takes effect, and only starts a
        thread of its own, which reads the file and publishes it.
        """
        from server.io.replay_format import read_replay_header

        read_replay_header(path)  # ValueError / OSError: not a replay file, not a regular file
        source = "replay_" + re.sub(r"[^A-Za-z0-9_.-]", "_", Path(path).stem)[:56]

        def run() -> None:
            try:
                with normal_priority():  # reading the file is long work, publishing is not
                    stream = ReplayStream(path, source=source)
                publisher = ZenohPublisherThread(stream, ZenohCfg(
                    mode=self.cfg.zenoh.mode, listen=[], connect=list(self.cfg.zenoh.listen)))
                previous, self.replay_publisher = self.replay_publisher, publisher
                if previous is not None:
                    previous.stop()
                publisher.start()
            except Exception as exc:  # noqa: BLE001 - reported in the status
                self.replay_error = f"{path}: {type(exc).__name__}: {exc}"

        def start() -> None:
            self.replay_error = ""
            threading.Thread(target=run, name="replay-start", daemon=True).start()

        return source, start

    def _spawn(self, name: str, target) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)

    def _start_api(self) -> None:
        app = create_app(self.loop, token=self.token, recordings=self.recorder)
        config = uvicorn.Config(app, host=self.cfg.host, port=self.cfg.api_port,
                                log_level="warning", access_log=False)
        self._api_server = uvicorn.Server(config)
        self._spawn("api", self._api_server.run)
        deadline = time.monotonic() + 10.0
        while not self._api_server.started and time.monotonic() < deadline:
            if not self._threads[-1].is_alive():
                raise ServerError(f"the API could not start on {self.cfg.host}:"
                                  f"{self.cfg.api_port} (is the port in use?)")
            time.sleep(0.02)

    def stop(self) -> None:
        self._stop.set()
        if self.console is not None:
            self.console.stop()
        if self._api_server is not None:
            self._api_server.should_exit = True
        for publisher in (self.publisher, self.replay_publisher):
            if publisher is not None:
                publisher.stop()
        for thread in self._threads:
            thread.join(timeout=5.0)
        if self.recorder is not None:
            self.recorder.close()  # finishes an open episode
        if self.ingest is not None:
            self.ingest.close()

    def __enter__(self) -> TeleopServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def serve_forever(self, out=sys.stdout) -> None:
        """Print where everything is and block until Ctrl-C."""
        cfg = self.cfg
        loop = self.loop
        lines = [f"ExtremControl server: policy {loop.policy.name}, base {loop.base_mode}, "
                 f"source {loop.source}, dt {cfg.loop.timestep * 1e3:g} ms, "
                 f"policy {cfg.loop.policy_hz:g} Hz",
                 f"  API      http://{cfg.host}:{cfg.api_port}/docs",
                 f"  zenoh    listening on {', '.join(cfg.zenoh.listen) or '(config file)'}"]
        if self.console is not None:
            lines.insert(1, f"  console  http://{cfg.host}:{cfg.console_port}")
        if self.token:
            lines.append(f"  token    {self.token}  (Authorization: Bearer <token>)")
        lines.append("Ctrl-C stops.")
        print("\n".join(lines), file=out, flush=True)
        # SIGTERM (a service manager, `kill`) stops it as cleanly as Ctrl-C: an open episode is
        # finished, sessions are closed.
        previous = signal.signal(signal.SIGTERM, lambda *_: self._stop.set())
        try:
            while not self._stop.wait(0.2):
                if not all(t.is_alive() for t in self._threads):
                    dead = [t.name for t in self._threads if not t.is_alive()]
                    raise ServerError(f"server thread(s) stopped: {', '.join(dead)}")
        except KeyboardInterrupt:
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
            print("stopping", file=out, flush=True)
