"""Above the tabs, always in sight: the robot's state, policy and source health; who calibrated and
when; recording (● REC and its time) and long work in progress; who holds control."""

from __future__ import annotations

import hmac
import time

import viser

from console.control import browser_name
from console.format import activity_line, calibration_line, status_line
from console.session import Panel


class HeaderPanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        self.state = gui.add_markdown("connecting…")
        self.calibration = gui.add_markdown("")
        self.activity = gui.add_markdown("")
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
                         f"{browser_name(self.session.client_id)} took control; your commands "
                         "are refused until you take it back")
        self.session.notify("Control", "you hold control now")
        console.refresh_soon()

    def refresh(self, view) -> None:
        put = self.session.put
        snap = view.snapshot
        put(self.state, "content", status_line(snap.safety, snap.safety_reason, view.status,
                                               view.health))
        put(self.calibration, "content", calibration_line(view.status, snap.time_s, time.time()))
        activity = activity_line(view.status)
        put(self.activity, "content", activity)
        put(self.activity, "visible", bool(activity))
        arbiter = self.session.console.arbiter
        put(self.control, "content", arbiter.describe(self.session.client_id))
        put(self.take, "disabled", self.session.in_control())
