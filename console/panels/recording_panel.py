"""Recording: start, stop and discard an episode with its task text, the episode list, export.

The recorder (the recordings issue) answers `Recording` commands; until the loop supports them it
refuses, and the refusal is shown like any other.
"""

from __future__ import annotations

import viser

from console.session import Panel
from server.loop import commands as cmd

ACTIONS = ("start", "stop", "discard", "export")


def episodes_markdown(episodes: list | None, limit: int = 12) -> str:
    """The newest episodes, one line each (dicts or plain names)."""
    if episodes is None:
        return "This server records no episodes yet."
    if not episodes:
        return "No episodes recorded yet."
    lines = []
    for episode in list(episodes)[-limit:][::-1]:
        if isinstance(episode, dict):
            name = episode.get("name") or episode.get("id") or episode.get("episode", "?")
            task = episode.get("task", "")
            length = episode.get("duration_s")
            extra = f" · {length:.1f} s" if isinstance(length, int | float) else ""
            lines.append(f"- **{name}** {task}{extra}")
        else:
            lines.append(f"- {episode}")
    return "\n".join(lines)


class RecordingPanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        self.task = gui.add_text("Task", "", hint="what the operator demonstrates, stored with "
                                 "the episode")
        icons = {"start": viser.Icon.PLAYER_RECORD, "stop": viser.Icon.PLAYER_STOP,
                 "discard": viser.Icon.TRASH, "export": viser.Icon.DOWNLOAD}
        colors = {"start": "red", "stop": None, "discard": "gray", "export": None}
        for action in ACTIONS:
            button = gui.add_button(action.capitalize(), icon=icons[action],
                                    color=colors[action])
            button.on_click(lambda _, a=action: self._send(a))
        self.answer = gui.add_markdown("")
        self.state = gui.add_markdown("")
        with gui.add_folder("Episodes"):
            self.episodes = gui.add_markdown("")

    def _send(self, action: str) -> None:
        self.session.send(cmd.Recording(action, task=self.task.value.strip()),
                          on_ok=lambda r: self.session.put(self.answer, "content",
                                                           f"✔ {action}: {r}"),
                          on_refused=lambda m: self.session.put(self.answer, "content",
                                                                f"✖ **{action} refused:** {m}"))

    def refresh(self, view) -> None:
        recording = view.status.get("recording")
        self.session.put(self.state, "content",
                         f"Recorder: {recording}" if recording else "Recorder: idle")
        self.session.put(self.episodes, "content", episodes_markdown(view.episodes))
