"""One browser's console: its own GUI (viser's per-client GUI), its commands and notifications.

Every browser gets its own copy of the panels, so each sees "(you)" on its own control line and
a refused edit reverts only where it was made. Callbacks run in viser's thread pool; they only
submit commands. The loop's answer is awaited on the console's worker threads (never on the loop
thread, never in a GUI callback) and shown as a notification and in the panel that asked.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from typing import TYPE_CHECKING, Any

import viser

from console.errors import NotInControl
from server.errors import CommandRejected
from server.loop.commands import Command

if TYPE_CHECKING:
    from console.app import ConsoleServer
    from console.view import ConsoleView

log = logging.getLogger(__name__)

OnOk = Callable[[Any], None]
OnRefused = Callable[[str], None]
# Notification titles in the panels' words, not the loop's class names.
COMMAND_TITLES: dict[str, str] = {
    "Calibrate": "Calibration", "SaveCalibration": "Save calibration",
    "LoadCalibration": "Load calibration", "SetTuning": "Tuning", "SetSource": "Source",
    "SetPolicy": "Policy", "SetMotion": "Synthetic motion", "Resume": "Resume",
    "Recording": "Recording", "SetScene": "Scene", "ResetScene": "Scene reset"}


def command_title(command: Command) -> str:
    """What the panels call `command` ("Tuning" for SetTuning)."""
    name = type(command).__name__
    if name == "Recording":
        return f"Recording {getattr(command, 'action', '')}".strip()
    return COMMAND_TITLES.get(name, name)


class Panel:
    """A part of one browser's GUI; `refresh(view)` brings it up to date (refresh thread)."""

    def __init__(self, session: ClientSession):
        self.session = session
        self.gui = session.client.gui

    def refresh(self, view: ConsoleView) -> None:
        """Show the newest state; only changed values are sent to the browser."""


class ClientSession:
    """Args:
    console: The console server (loop, control arbiter, shared view, workers, settings).
    client: The browser's viser client.
    """

    def __init__(self, console: ConsoleServer, client: viser.ClientHandle):
        self.console = console
        self.client = client
        self.client_id = client.client_id
        self.panels: list[Panel] = []
        self._shown: dict[tuple[int, str], Any] = {}
        self._lock = threading.Lock()
        self.closed = False  # the browser left: late answers are dropped

    # ------------------------------------------------------------------ display helpers
    def put(self, handle, attr: str, value) -> None:
        """Set `handle.attr` only when it differs from what was last set (saves messages)."""
        if self.closed:
            return
        key = (id(handle), attr)
        with self._lock:
            if key in self._shown and self._shown[key] == value:
                return
            self._shown[key] = value
        setattr(handle, attr, value)

    def forget(self, handle, attr: str) -> None:
        """The browser changed `handle.attr` itself: the next `put` must send."""
        with self._lock:
            self._shown.pop((id(handle), attr), None)

    def notify(self, title: str, body: str, *, error: bool = False) -> None:
        if self.closed:
            return
        try:
            self.client.add_notification(title, body, auto_close_seconds=8.0 if error else 4.0,
                                         color="red" if error else "green")
        except Exception:  # noqa: BLE001 - the browser may have gone away meanwhile
            log.debug("notification to client %s failed", self.client_id, exc_info=True)

    # ------------------------------------------------------------------ commands
    def in_control(self) -> bool:
        return self.console.arbiter.holder == self.client_id

    def check_control(self) -> str | None:
        """None if this browser holds control, else the refusal message (also notified)."""
        try:
            self.console.arbiter.check(self.client_id)
        except NotInControl as exc:
            self.notify("Not in control", str(exc), error=True)
            return str(exc)
        return None

    def send(self, command: Command, *, on_ok: OnOk | None = None,
             on_refused: OnRefused | None = None, quiet: bool = False) -> Future | None:
        """Submit `command` if this browser holds control; answer later on a worker thread.

        Returns the loop's Future, or None when refused here (not in control).
        """
        refusal = self.check_control()
        if refusal is not None:
            if on_refused is not None:
                on_refused(refusal)
            return None
        future = self.console.loop.submit(command)
        self.console.workers.submit(self._answer, command, future, on_ok, on_refused, quiet)
        return future

    def _answer(self, command: Command, future: Future, on_ok: OnOk | None,
                on_refused: OnRefused | None, quiet: bool) -> None:
        name = command_title(command)
        try:
            result = future.result(timeout=self.console.cfg.command_timeout_s)
        except CommandRejected as exc:
            self._refused(name, str(exc), on_refused)
        except FutureTimeout:
            self._refused(name, "the loop did not answer in time: is it running?", on_refused)
        except Exception as exc:  # noqa: BLE001 - shown, never raised into a worker
            self._refused(name, f"{type(exc).__name__}: {exc}", on_refused)
        else:
            if not quiet:
                self.notify(f"{name}: done", _short(result))
            if on_ok is not None:
                _safely(on_ok, result)

    def _refused(self, name: str, message: str, on_refused: OnRefused | None) -> None:
        self.notify(f"{name} refused", message, error=True)
        if on_refused is not None:
            _safely(on_refused, message)

    def refresh(self, view: ConsoleView) -> None:
        for panel in self.panels:
            try:
                panel.refresh(view)
            except Exception:  # noqa: BLE001 - one broken read-out must not stop the others
                log.exception("refreshing %s for client %s", type(panel).__name__,
                              self.client_id)


def _safely(callback: Callable, value) -> None:
    try:
        callback(value)
    except Exception:  # noqa: BLE001
        log.exception("console callback failed")


def _short(result: Any, limit: int = 160) -> str:
    """An answer in a line of words: "policy: ik, base mode: harness", never a Python repr."""
    if isinstance(result, dict):
        text = ", ".join(f"{str(k).replace('_', ' ')}: {_plain(v)}" for k, v in result.items()
                         if isinstance(v, str | int | float | bool))
    elif result is None:
        text = "done"
    else:
        text = _plain(result)
    return text if len(text) <= limit else text[:limit - 1] + "…"


def _plain(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
