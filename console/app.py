"""The operator's web console (viser): a 3D view of the robot and the panels that drive the loop.

`ConsoleServer(loop, host, port).start()` serves it; the server runtime does this when
`ServeCfg.console` is set. Four kinds of threads, none of them the loop's:

- viser's thread pool runs GUI callbacks; they only submit commands (`ClientSession.send`);
- the console's workers wait for the loop's answers and show them (and run no GUI callback);
- a render thread draws the newest snapshot at `render_hz` (only while a browser watches), and a
  refresh thread updates every browser's read-outs at `refresh_hz` from one `gather(loop)`;
- a head-camera thread renders the G1's head camera from the newest snapshot at
  `head_camera_hz` (only while a browser watches) and shows it on every Scene tab. It has its
  own thread because a picture costs ~0.1 s of CPU without a GPU: on the render thread it would
  hold the 3D view back every time, and its OpenGL context must stay on one thread.

The console never touches the simulation: it reads `loop.snapshot`, the tuning in force, the
timings and the stream health, and it draws the model's meshes and the head camera's pictures
from its own MjData (console/scene.py, console/head_view.py).
"""

from __future__ import annotations

import contextlib
import io
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import viser

from console.config import ConsoleCfg
from console.control import ControlArbiter, browser_name
from console.head_view import HeadView
from console.history import RollingSeries
from console.layout import build_session, warm_icons
from console.panels.scene_panel import ScenePanel
from console.picture import calibration_pose_image
from console.scene import RobotScene, ViewState
from console.session import ClientSession
from console.view import gather
from server.errors import ServerError

log = logging.getLogger(__name__)
LATENCY_SERIES = ("e2e_ms", "control_delay_ms")
TRACKING_SERIES = ("E_pos_mm", "E_l_pos_mm")


class ConsoleServer:
    """Args:
    loop: The running TeleopLoop (read and sent commands, never mutated).
    host: Interface to bind (127.0.0.1 unless the server was told otherwise).
    port: HTTP/websocket port of the console.
    cfg: Rates and timings.
    token: The server's token when it is exposed beyond loopback: taking control then needs it,
        and no browser gets control by connecting first.
    """

    def __init__(self, loop, host: str = "127.0.0.1", port: int = 8080,
                 cfg: ConsoleCfg | None = None, token: str | None = None):
        self.loop = loop
        self.host, self.port = host, port
        self.cfg = cfg or ConsoleCfg()
        self.token = token
        self.arbiter = ControlArbiter(auto_grant=token is None)
        self.latency_history = RollingSeries(LATENCY_SERIES, self.cfg.history_window_s)
        self.tracking_history = RollingSeries(TRACKING_SERIES, self.cfg.history_window_s)
        self.workers = ThreadPoolExecutor(max_workers=4, thread_name_prefix="console")
        self.server: viser.ViserServer | None = None
        self.scene: RobotScene | None = None
        self.picture: tuple[np.ndarray, str] | None = None
        self._sessions: dict[int, ClientSession] = {}
        self._sessions_lock = threading.Lock()
        self._scene_lock = threading.RLock()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._threads: list[threading.Thread] = []
        self.render_ms: list[float] = []
        # Made, used and closed on the head-camera thread only (an OpenGL context is a thread's).
        self.head = HeadView()
        self.head_picture: np.ndarray | None = None  # the newest, for a browser that connects
        self._tuning_seen = loop.tuning
        self._tuning_changed_at: float | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> ConsoleServer:
        # viser prints a banner of its own; the server prints the console's URL itself.
        with contextlib.redirect_stdout(io.StringIO()):
            self.server = viser.ViserServer(host=self.host, port=self.port,
                                            label="ExtremControl", verbose=False)
        if self.server.get_port() != self.port:
            self.server.stop()
            raise ServerError(f"the console could not bind {self.host}:{self.port} (is the port "
                              "in use?)")
        self.picture = calibration_pose_image(self.loop.sim.model)
        warm_icons()
        self.scene = RobotScene(self.server, self.loop.sim.model)
        self.scene.update(self.loop.snapshot)
        self._aim_new_cameras()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        for name, target in (("console-render", self._render_loop),
                             ("console-refresh", self._refresh_loop),
                             ("console-head", self._head_loop)):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self.workers.shutdown(wait=False, cancel_futures=True)
        if self.server is not None:
            with contextlib.redirect_stdout(io.StringIO()):
                self.server.stop()

    # ------------------------------------------------------------------ browsers
    def _connect(self, client: viser.ClientHandle) -> None:
        got_control = self.arbiter.connect(client.client_id)
        session = build_session(self, client)
        with self._sessions_lock:
            self._sessions[client.client_id] = session
        self.reset_camera(client)
        if got_control:
            session.notify("Control", "you hold control (the first browser to connect)")
        self.refresh_soon()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._sessions_lock:
            session = self._sessions.pop(client.client_id, None)
        if session is not None:
            session.closed = True
        if self.arbiter.disconnect(client.client_id):
            for session in self.sessions():
                session.notify("Control", f"{browser_name(client.client_id)} left: nobody "
                                          "holds control")
        self.refresh_soon()

    def sessions(self) -> list[ClientSession]:
        with self._sessions_lock:
            return list(self._sessions.values())

    def tell(self, client_id: int, title: str, body: str, error: bool = True) -> None:
        with self._sessions_lock:
            session = self._sessions.get(client_id)
        if session is not None:
            session.notify(title, body, error=error)

    def refresh_soon(self) -> None:
        self._wake.set()

    # ------------------------------------------------------------------ shared view
    def view_state(self) -> ViewState:
        return self.scene.view

    def set_view(self, **changes: bool) -> None:
        """Change the shared view's layers or follow mode (any browser may)."""
        with self._scene_lock:
            follow_before = self.scene.view.follow
            for name, value in changes.items():
                setattr(self.scene.view, name, value)
            self.scene.apply_view()
        if self.scene.view.follow != follow_before:
            self._aim_new_cameras()
            # The world moved under the cameras: point them at the robot again.
            for session in self.sessions():
                self.reset_camera(session.client)
        self.refresh_soon()

    def camera_target(self) -> np.ndarray:
        """Where the cameras look: the tracked body (the pelvis) as drawn [m]."""
        with self._scene_lock:
            return np.asarray(self.scene.data.xpos[self.scene.tracked] + self.scene.offset())

    def reset_camera(self, client: viser.ClientHandle) -> None:
        target = self.camera_target()
        client.camera.up_direction = (0.0, 0.0, 1.0)
        # Position first: viser moves look_at along with the position.
        client.camera.position = target + np.asarray(self.cfg.camera_offset_m)
        client.camera.look_at = target

    def _aim_new_cameras(self) -> None:
        target = self.camera_target()
        self.server.initial_camera.position = target + np.asarray(self.cfg.camera_offset_m)
        self.server.initial_camera.look_at = target

    # ------------------------------------------------------------------ threads
    def _render_loop(self) -> None:
        deadline = time.monotonic()
        last_tick = -1
        while not self._stop.is_set():
            # Read every frame: the View panel changes the rate live (0 pauses the view).
            rate = self.cfg.render_hz
            period = 1.0 / rate if rate > 0 else 0.25
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -period:
                deadline = time.monotonic()  # fell behind: re-anchor, never burst
            if not self._sessions or rate <= 0:
                continue
            snapshot = self.loop.snapshot
            if snapshot.tick == last_tick:
                continue
            last_tick = snapshot.tick
            try:
                self._render(snapshot)
            except Exception:  # noqa: BLE001 - the view must outlive one bad frame
                log.exception("console render failed")

    def _render(self, snapshot) -> None:
        start = time.perf_counter()
        with self._scene_lock:
            model = self.loop.sim.model
            if model is not self.scene.source_model and self.scene.can_draw(model):
                self.scene.source_model = model
            elif model is not self.scene.source_model:
                # The loop rebuilt its simulation with other joints (a fixed base): rebuild the
                # scene. Between the harness and the free base only the harness's own (mocap,
                # geometry-less) body differs: the drawn robot stays, sparing every browser a
                # reload of the meshes and the loop seconds of a busy interpreter.
                view = self.scene.view
                self.scene.remove()
                marks = self.scene.marks
                self.scene = RobotScene(self.server, model)
                self.scene.view, self.scene.marks = view, marks
                self.scene.apply_view()
            self.scene.update(snapshot)
        self.render_ms.append(1e3 * (time.perf_counter() - start))
        del self.render_ms[:-1000]

    def _head_loop(self) -> None:
        last_tick = -1
        try:
            while not self._stop.is_set():
                rate = self.cfg.head_camera_hz  # read each time: settable live
                due = time.monotonic() + (1.0 / rate if rate > 0 else 0.5)
                if rate > 0 and self._sessions:
                    snapshot = self.loop.snapshot
                    if snapshot.tick != last_tick:
                        last_tick = snapshot.tick
                        try:
                            self.render_head(snapshot)
                        except Exception:  # noqa: BLE001 - the console outlives a bad picture
                            log.exception("head camera picture failed")
                self._stop.wait(max(0.0, due - time.monotonic()))
        finally:
            self.head.close()

    def render_head(self, snapshot) -> np.ndarray | None:
        """Render `snapshot` from the head camera and show it on every Scene tab (the
        head-camera thread; None when there is no picture: `self.head.note` says why)."""
        picture = self.head.render(self.loop.sim.model, snapshot)
        if picture is None:
            return None
        self.head_picture = picture
        for session in self.sessions():
            for panel in session.panels:
                if isinstance(panel, ScenePanel):
                    panel.show_head(picture)
        return picture

    def _refresh_loop(self) -> None:
        sampled_at = 0.0
        while not self._stop.is_set():
            self._wake.wait(1.0 / max(self.cfg.refresh_hz, 0.1))
            self._wake.clear()
            if self._stop.is_set():
                return
            try:
                now = time.monotonic()
                if now - sampled_at >= 1.0 / self.cfg.history_hz:
                    sampled_at = now
                    self._sample_history(now)
                sessions = self.sessions()
                if not sessions:
                    continue
                view = gather(self.loop, self.cfg.stage_window_ticks)
                self._mark_scene(view)
                for session in sessions:
                    session.refresh(view)
            except Exception:  # noqa: BLE001 - read-outs must keep coming
                log.exception("console refresh failed")

    @property
    def latency_window_s(self) -> float:
        """The rolling latency estimates' window [s]."""
        return float(getattr(self.loop.cfg, "latency_window_s", 10.0))

    @property
    def theory_velocity(self) -> str:
        """How the loop makes q̇_t, in `controller.theory.zoh_delay`'s terms: "backward" (the
        difference of held targets) or "sampled" (at the newest operator sample)."""
        method = getattr(self.loop.cfg, "target_velocity", "backward")
        return "backward" if method == "backward" else "sampled"

    def since_tuning_change_s(self) -> float | None:
        """Seconds since the tuning in force last changed (None: not since the console started)."""
        if self._tuning_changed_at is None:
            return None
        return time.monotonic() - self._tuning_changed_at

    def _mark_scene(self, view) -> None:
        health = view.health.get(view.status.get("source", ""))
        marks = self.scene.marks
        marks.stale = health is None or bool(getattr(health, "stale", True))
        marks.recording = bool((view.status.get("recording") or {}).get("recording"))

    def _sample_history(self, now: float) -> None:
        if self.loop.tuning is not self._tuning_seen:  # Tuning is immutable: a new one
            self._tuning_seen = self.loop.tuning
            self._tuning_changed_at = now
        status = self.loop.snapshot.status
        latency = status.get("latency") or {}
        tracking = status.get("tracking") or {}

        def mm(value):
            return None if value is None else 1e3 * value

        # Only positive delays are estimates (console.format shows "no estimate" for others).
        self.latency_history.add(now, {key: value if isinstance(value, int | float) and value > 0
                                       else None for key, value in latency.items()
                                       if key in LATENCY_SERIES})
        self.tracking_history.add(now, {"E_pos_mm": mm(tracking.get("E_pos")),
                                        "E_l_pos_mm": mm(tracking.get("E_l_pos"))})
