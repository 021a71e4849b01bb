"""Source, policy and safety: the zenoh sources seen and the active one, the synthetic operator's
motion, replay of a file, the policy and base mode, and the safe hold with its Resume button.
"""

from __future__ import annotations

import viser

from console.session import Panel
from server.loop import commands as cmd
from server.operators.synthetic_operator import MOTIONS

POLICIES = ("ik", "loco-ik", "checkpoint")
NO_SOURCE = "(none seen)"


class SourcePanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        with gui.add_folder("Operator source"):
            self.sources = gui.add_markdown("")
            self.source = gui.add_dropdown("Source", (NO_SOURCE,))
            self.use_source = gui.add_button("Use this source", icon=viser.Icon.PLUG)
            self.use_source.on_click(self._set_source)
            self.motion = gui.add_dropdown("Synthetic motion", MOTIONS, initial_value="reciprocate",
                                           hint="the synthetic operator's motion (blended in)")
            self.set_motion = gui.add_button("Set motion", icon=viser.Icon.ROUTE)
            self.set_motion.on_click(self._set_motion)
            self.replay_file = gui.add_text("Replay file", "", hint="a replay recording to "
                                            "stream as the operator")
            self.replay = gui.add_button("Replay", icon=viser.Icon.PLAYER_PLAY, disabled=True,
                                         hint="needs a server that takes replay:FILE sources")
            self.replay.on_click(self._replay)
        with gui.add_folder("Policy"):
            self.policy_now = gui.add_markdown("")
            self.policy = gui.add_dropdown("Policy", POLICIES)
            self.checkpoint = gui.add_text("Checkpoint", "", hint="path of a trained checkpoint "
                                           "(for the 'checkpoint' policy)")
            self.use_policy = gui.add_button("Use this policy", icon=viser.Icon.ROBOT,
                                             hint="rebuilds the simulation: the robot restarts "
                                                  "standing")
            self.use_policy.on_click(self._set_policy)
        with gui.add_folder("Safety"):
            self.safety = gui.add_markdown("")
            self.resume = gui.add_button("Resume", icon=viser.Icon.PLAYER_PLAY, color="orange",
                                         disabled=True)
            self.resume.on_click(lambda _: self.session.send(cmd.Resume()))

    def _set_source(self, event) -> None:
        if self.source.value == NO_SOURCE:
            self.session.notify("Source", "no source seen yet", error=True)
            return
        self.session.send(cmd.SetSource(self.source.value))

    def _set_motion(self, event) -> None:
        self.session.send(cmd.SetMotion(self.motion.value))

    def _replay(self, event) -> None:
        path = self.replay_file.value.strip()
        if not path:
            self.session.notify("Replay", "enter the replay file's path first", error=True)
            return
        self.session.send(cmd.SetSource(f"replay:{path}"))

    def _set_policy(self, event) -> None:
        policy = self.policy.value
        if policy == "checkpoint":
            path = self.checkpoint.value.strip()
            if not path:
                self.session.notify("Policy", "enter the checkpoint's path first", error=True)
                return
            policy = f"checkpoint:{path}"
        self.session.send(cmd.SetPolicy(policy))

    def refresh(self, view) -> None:
        put = self.session.put
        status = view.status
        active = status.get("source", "")
        seen = ", ".join(f"**{s}** (active)" if s == active else s for s in view.sources)
        put(self.sources, "content", f"Sources seen: {seen or 'none yet'}")
        put(self.source, "options", tuple(view.sources) or (NO_SOURCE,))
        put(self.replay, "disabled", not view.replay_supported)
        put(self.policy_now, "content", f"Policy **{status.get('policy', '?')}**, base mode "
                                        f"**{status.get('base_mode', '?')}** (set by the policy)")
        snap = view.snapshot
        reason = f": {snap.safety_reason}" if snap.safety_reason else ""
        put(self.safety, "content", f"Safety **{snap.safety}**{reason} · safe holds so far: "
                                    f"{status.get('holds', 0)}")
        put(self.resume, "disabled", snap.safety not in ("hold", "damped"))
