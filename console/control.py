"""Who holds control of the robot among the browsers watching the console.

Several browsers may watch; one at a time holds control, and only its commands reach the loop.
The first browser to connect while nobody holds control gets it (a lone operator never has to
ask); anyone may take it over with "Take control", and the previous holder is told. When the
holder leaves, nobody holds control until someone takes it: control never moves to a watcher
who did not ask for it. A server exposed beyond loopback grants nothing by itself: taking
control then needs the server's token (checked by the console before `take`).
"""

from __future__ import annotations

import threading

from console.errors import NotInControl


def browser_name(client_id: int) -> str:
    """What the panels call a browser: "browser 1" for viser's client 0."""
    return f"browser {client_id + 1}"


class ControlArbiter:
    """Thread-safe record of the connected clients and the one in control (viser client ids).

    Args:
        auto_grant: Give control to a browser that connects while nobody holds it.
    """

    def __init__(self, auto_grant: bool = True) -> None:
        self.auto_grant = auto_grant
        self._lock = threading.Lock()
        self._clients: list[int] = []
        self._holder: int | None = None

    @property
    def holder(self) -> int | None:
        return self._holder

    @property
    def clients(self) -> tuple[int, ...]:
        with self._lock:
            return tuple(self._clients)

    def connect(self, client_id: int) -> bool:
        """Register a client; True if it was given control (nobody held it)."""
        with self._lock:
            if client_id not in self._clients:
                self._clients.append(client_id)
            if self._holder is None and self.auto_grant:
                self._holder = client_id
                return True
            return False

    def disconnect(self, client_id: int) -> bool:
        """Forget a client; True if it held control (now nobody does)."""
        with self._lock:
            if client_id in self._clients:
                self._clients.remove(client_id)
            if self._holder == client_id:
                self._holder = None
                return True
            return False

    def take(self, client_id: int) -> int | None:
        """Give control to `client_id`; returns the previous holder (None, or itself)."""
        with self._lock:
            if client_id not in self._clients:
                self._clients.append(client_id)
            previous, self._holder = self._holder, client_id
            return previous

    def release(self, client_id: int) -> bool:
        """The holder gives control up; False if `client_id` did not hold it."""
        with self._lock:
            if self._holder != client_id:
                return False
            self._holder = None
            return True

    def check(self, client_id: int | None) -> None:
        """Raise NotInControl, saying who holds it, unless `client_id` holds control."""
        holder = self._holder
        if client_id is not None and client_id == holder:
            return
        if holder is None:
            raise NotInControl("nobody holds control: press 'Take control' first")
        raise NotInControl(f"{browser_name(holder)} holds control: press 'Take control' to take "
                           "it over")

    def describe(self, viewer_id: int | None) -> str:
        """The control line a viewer sees, e.g. "control: this browser (you) · 2 watching"."""
        holder = self._holder
        if holder is None:
            who = "nobody (press Take control)"
        elif holder == viewer_id:
            who = f"{browser_name(holder)} (you)"
        else:
            who = browser_name(holder)
        watching = len(self.clients)
        return f"control: {who} · {watching} browser{'s' if watching != 1 else ''} watching"
