"""The 3D view's layers and camera. The scene is shared by every browser, so these switches are
too: anyone watching may change them (they change no robot state), and every browser shows them.
"""

from __future__ import annotations

import viser

from console.scene import ViewState
from console.session import Panel

LABELS: dict[str, str] = {
    "robot": "Robot", "floor": "Floor", "operator": "Operator's tracked poses",
    "targets": "Mapped link targets (ghosts)", "follow": "Follow camera (pelvis at the centre)",
    "operator_beside": "Draw the operator 1 m to the side",
    "shadows": "Shadows (costly without a GPU)"}


class ViewPanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        state = session.console.view_state()
        self.boxes: dict[str, viser.GuiCheckboxHandle] = {}
        for name, label in LABELS.items():
            box = gui.add_checkbox(label, getattr(state, name))
            box.on_update(lambda event, n=name: self._toggled(event, n))
            self.boxes[name] = box
        self.rate = gui.add_slider("3D view rate (Hz)", min=0, max=60, step=5,
                                   initial_value=int(session.console.cfg.render_hz),
                                   hint="robot updates per second in every browser; lower it on "
                                        "a weak machine, 0 pauses the view (read-outs go on)")
        self.rate.on_update(self._rate)
        reset = gui.add_button("Reset camera", icon=viser.Icon.CAMERA)
        reset.on_click(lambda _: session.console.reset_camera(session.client))
        gui.add_markdown("Orange: the operator's trackers · blue ghosts: the mapped link "
                         "targets the policy tracks.")

    def _toggled(self, event, name: str) -> None:
        if event.client is None:  # set by refresh, not by the browser
            return
        self.session.forget(self.boxes[name], "value")
        self.session.console.set_view(**{name: bool(event.target.value)})

    def _rate(self, event) -> None:
        if event.client is None:
            return
        self.session.forget(self.rate, "value")
        self.session.console.cfg.render_hz = float(event.target.value)

    def refresh(self, view) -> None:
        self.session.put(self.rate, "value", int(self.session.console.cfg.render_hz))
        state: ViewState = self.session.console.view_state()
        for name, box in self.boxes.items():
            self.session.put(box, "value", getattr(state, name))
