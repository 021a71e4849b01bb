"""Source, policy and safety: the zenoh sources seen and the active one, the synthetic operator's
motion, replay of a file, the policy and base mode, and the safe hold with its Resume button.
"""

from __future__ import annotations

import viser

from console.session import Panel
from policies.policy_registry import registered_policies
from server.loop import commands as cmd
from server.operators.source_registry import registered_sources
from server.operators.synthetic_operator import MOTIONS

NO_SOURCE = "(none seen)"


def _policy_choices() -> tuple[str, ...]:
    """The registered policies by name (policies/policy_registry.py)."""
    return tuple(spec.name for spec in registered_policies())


def _policy_argument(name: str) -> tuple[str | None, bool]:
    """The argument placeholder (`PATH`) of registered policy `name` (None if it takes none) and
    whether the policy needs it."""
    for spec in registered_policies():
        if spec.name == name:
            return spec.argument, spec.argument_required
    return None, False


def _sources_help() -> str:
    """One line on what can drive the robot, from the source registry."""
    own = ", ".join(f"{spec.usage} ({spec.summary})" for spec in registered_sources())
    return f"in-process: {own}; any other source arrives over zenoh"


class SourcePanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        with gui.add_folder("Operator source"):
            self.sources = gui.add_markdown("")
            self.source = gui.add_dropdown("Source", (NO_SOURCE,), hint=_sources_help())
            self.use_source = gui.add_button("Use this source", icon=viser.Icon.PLUG)
            self.use_source.on_click(self._set_source)
            self.motion = gui.add_dropdown("Synthetic motion", MOTIONS, initial_value="reciprocate",
                                           hint="the synthetic operator's motion (blended in)")
            self.set_motion = gui.add_button("Set motion", icon=viser.Icon.ROUTE)
            self.set_motion.on_click(self._set_motion)
            self.motion_note = gui.add_markdown("")
            self.replay_file = gui.add_text("Replay file", "", hint="a replay recording to "
                                            "stream as the operator")
            self.replay = gui.add_button("Replay", icon=viser.Icon.PLAYER_PLAY, disabled=True,
                                         hint="needs a server that takes replay:FILE sources")
            self.replay.on_click(self._replay)
        self._source_shown: str | None = None
        self._motion_shown: str | None = None
        self._policy_shown: str | None = None
        with gui.add_folder("Policy"):
            self.policy_now = gui.add_markdown("")
            choices = _policy_choices()
            self.policy = gui.add_dropdown("Policy", choices, hint=" · ".join(
                f"{spec.usage}: {spec.summary}" for spec in registered_policies()))
            self.checkpoint = gui.add_text("Checkpoint", "", hint="the argument of a policy that "
                                           "takes one: a checkpoint's path, loco-ik's network")
            self.use_policy = gui.add_button("Use this policy", icon=viser.Icon.ROBOT,
                                             hint="rebuilds the simulation: the robot restarts "
                                                  "standing")
            self.use_policy.on_click(self._set_policy)
        with gui.add_folder("Safety"):
            self.safety = gui.add_markdown("")
            self.resume = gui.add_button("Resume", icon=viser.Icon.PLAYER_PLAY, color="orange",
                                         disabled=True)
            self.resume.on_click(lambda _: self.session.send(cmd.Resume()))
            # Resume refuses while the operator's hands map far from the robot's; this one
            # engages anyway, the targets travelling there over the soft-engage time.
            self.resume_anyway = gui.add_button(
                "Resume anyway (far pose)", icon=viser.Icon.PLAYER_PLAY, disabled=True,
                hint="engage even though the operator's hands are far from the robot's: the "
                     "robot moves there smoothly over the soft-engage time")
            self.resume_anyway.on_click(lambda _: self.session.send(cmd.Resume(confirm=True)))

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
        argument, required = _policy_argument(policy)
        if argument is not None:
            value = self.checkpoint.value.strip()
            if value:
                policy = f"{policy}:{value}"
            elif required:
                self.session.notify("Policy", f"enter the {policy}'s {argument} first",
                                    error=True)
                return
        self.session.put(self.policy_now, "content",
                         f"⏳ switching to **{policy}**: building it off the loop (up to ~30 s "
                         "the first time); the robot restarts standing")
        self.session.send(cmd.SetPolicy(policy), on_ok=lambda r: self.session.notify(
            "Policy", f"now running {r.get('policy', policy) if isinstance(r, dict) else policy}"),
            quiet=True)

    def refresh(self, view) -> None:
        put = self.session.put
        status = view.status
        active = status.get("source", "")
        seen = ", ".join(f"**{s}** (active)" if s == active else s for s in view.sources)
        put(self.sources, "content", f"Sources seen: {seen or 'none yet'}")
        put(self.source, "options", tuple(view.sources) or (NO_SOURCE,))
        # The dropdowns show what is in force whenever it changes (here, elsewhere, at start);
        # in between they keep what the operator picked, not yet applied.
        if active and active != self._source_shown and active in view.sources:
            self.session.forget(self.source, "value")
            put(self.source, "value", active)
            self._source_shown = active
        motion = status.get("motion")
        synthetic = active == "synthetic"
        if motion and motion != self._motion_shown and motion in self.motion.options:
            self.session.forget(self.motion, "value")
            put(self.motion, "value", motion)
            self._motion_shown = motion
        put(self.motion, "disabled", not synthetic)
        put(self.set_motion, "disabled", not synthetic)
        put(self.motion_note, "content", "" if synthetic else
            f"The synthetic motion is not in use: the source is **{active or 'none'}**.")
        policy = str(status.get("policy", ""))
        name = policy.split(":", 1)[0]
        if name and policy != self._policy_shown and name in self.policy.options:
            self.session.forget(self.policy, "value")
            put(self.policy, "value", name)
            if ":" in policy:
                self.session.forget(self.checkpoint, "value")
                put(self.checkpoint, "value", policy.split(":", 1)[1])
            self._policy_shown = policy
        preparing = [p for p in (status.get("commands") or {}).get("preparing", ())
                     if p.startswith("policy ")]
        if preparing:
            put(self.policy_now, "content", f"⏳ switching to **{preparing[0][7:]}**: building "
                "it off the loop; the robot restarts standing")
        else:
            put(self.policy_now, "content", f"Policy **{policy or '?'}**, base mode "
                                            f"**{status.get('base_mode', '?')}** (set by the "
                                            "policy)")
        snap = view.snapshot
        reason = f": {snap.safety_reason}" if snap.safety_reason else ""
        engage = status.get("engage") or {}
        progress = engage.get("progress", 1.0)
        engaging = (f" · engaging {100 * progress:.0f} %"
                    if snap.safety == "running" and progress < 1.0 else "")
        put(self.safety, "content", f"Safety **{snap.safety}**{reason}{engaging} · safe holds "
                                    f"so far: {status.get('holds', 0)}")
        put(self.resume, "disabled", snap.safety not in ("hold", "damped"))
        put(self.resume_anyway, "disabled", snap.safety not in ("hold", "damped"))
