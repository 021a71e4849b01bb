"""Recording: start, stop and discard an episode with its task text, the recorder's state in words
(● REC and the elapsed time), the episodes as a table, and the export with its progress.
"""

from __future__ import annotations

import viser

from console.format import episodes_markdown, export_markdown, recorder_markdown
from console.session import Panel
from server.loop import commands as cmd

ACTIONS = ("start", "stop", "discard", "export")
ANSWERS = {"start": "recording started", "stop": "episode saved", "discard": "episode discarded",
           "export": "export started: progress below"}


class RecordingPanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        self.task = gui.add_text("Task", "", hint="what the operator demonstrates, stored with "
                                 "the episode")
        icons = {"start": viser.Icon.PLAYER_RECORD, "stop": viser.Icon.PLAYER_STOP,
                 "discard": viser.Icon.TRASH, "export": viser.Icon.DOWNLOAD}
        colors = {"start": "red", "stop": None, "discard": "gray", "export": None}
        hints = {"start": "start an episode (the task text goes with it)",
                 "stop": "finish the episode and keep it", "discard": "drop the open episode",
                 "export": "write every finished episode as one LeRobot v3.0 dataset "
                           "(data/datasets/lerobot-<time>)"}
        for action in ACTIONS:
            button = gui.add_button(action.capitalize(), icon=icons[action],
                                    color=colors[action], hint=hints[action])
            button.on_click(lambda _, a=action: self._send(a))
        self.answer = gui.add_markdown("")
        self.state = gui.add_markdown("")
        self.export = gui.add_markdown("")
        with gui.add_folder("Episodes"):
            self.episodes = gui.add_markdown("")
        self._export_state: str | None = None

    def _send(self, action: str) -> None:
        self.session.put(self.answer, "content", "")
        self.session.send(cmd.Recording(action, task=self.task.value.strip()),
                          on_ok=lambda r: self._done(action, r),
                          on_refused=lambda m: self.session.put(self.answer, "content",
                                                                f"✖ **{action} refused:** {m}"))

    def _done(self, action: str, result) -> None:
        text = ANSWERS[action]
        if action in ("start", "stop") and isinstance(result, dict) and result.get("episode"):
            text += f" as **{result['episode']}**"
        self.session.put(self.answer, "content", f"✔ {text}")

    def refresh(self, view) -> None:
        status = view.status
        self.session.put(self.state, "content", recorder_markdown(status.get("recording")))
        export = status.get("export")
        self.session.put(self.export, "content", export_markdown(export))
        state = (export or {}).get("state")
        if state != self._export_state:
            if self._export_state == "exporting" and state == "done":
                self.session.notify("Export done", f"dataset written to {export.get('out')}")
            elif self._export_state == "exporting" and state == "failed":
                self.session.notify("Export failed", str(export.get("error")), error=True)
            self._export_state = state
        self.session.put(self.episodes, "content", episodes_markdown(view.episodes))
