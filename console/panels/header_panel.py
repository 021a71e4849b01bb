"""Above the tabs: the robot's state in one line, who holds control, and "Take control"."""

from __future__ import annotations

import hmac

import viser

from console.format import status_line
from console.session import Panel


class HeaderPanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        self.state = gui.add_markdown("connecting…")
        self.control = gui.add_markdown("control: …")
        self.token = None
        if session.console.token is not None:
            self.token = gui.add_text("Token", "", hint="the token the server printed at start: "
                                      "an exposed server gives control only with it")
        self.take = gui.add_button("Take control", icon=viser.Icon.HAND_STOP,
                                   hint="Only the browser in control may send commands; taking "
                                        "it over tells the previous holder.")
        self.take.on_click(self._take)

    def _take(self, event) -> None:
        console = self.session.console
        if console.token is not None and not hmac.compare_digest(
                self.token.value.strip().encode(), console.token.encode()):
            self.session.notify("Control", "wrong or missing token: type the token the server "
                                           "printed at start", error=True)
            return
        previous = console.arbiter.take(self.session.client_id)
        if previous is not None and previous != self.session.client_id:
            console.tell(previous, "Control taken",
                         f"client {self.session.client_id} took control; your commands are "
                         "refused until you take it back")
        self.session.notify("Control", "you hold control now")
        console.refresh_soon()

    def refresh(self, view) -> None:
        put = self.session.put
        snap = view.snapshot
        put(self.state, "content", status_line(snap.safety, snap.safety_reason, view.status))
        arbiter = self.session.console.arbiter
        put(self.control, "content", arbiter.describe(self.session.client_id))
        put(self.take, "disabled", self.session.in_control())
