"""The task scene and the head camera: which scene is in force (sim/scenes.py), the catch scene's
throw speed, Reset, the task's success and tally, and the G1's head camera drawn live.

Switching scene rebuilds the simulation off the loop thread (like a policy switch): the robot
restarts standing and the 3D view redraws itself for the new model, objects included. Choosing
the scene in force resets it. A throw speed that is not a number or out of range is refused
here, in words, and nothing is sent.
"""

from __future__ import annotations

import threading

import numpy as np
import viser

from console.head_view import blank_picture
from console.scene_readout import (
    THROW_HINT,
    scene_markdown,
    scene_summary,
    switching_to,
    throw_speed_or_refusal,
)
from console.session import Panel
from server.loop import commands as cmd
from sim.scenes import SCENES, THROW_SPEED_MPS

HEAD_TEXT = "the G1's head camera (the RealSense D435i's mount, 16:9)"


def head_note(hz: float, note: str, frames: int, render_ms: list[float]) -> str:
    """The line under the head camera's picture: what it shows, its rate and cost, or why
    there is no picture."""
    if hz <= 0:
        return "The head camera view is off (`--console.head-camera-hz` is 0)."
    if note:
        return f"⚠ {note}"
    if not frames:
        return f"{HEAD_TEXT}: waiting for the first picture…"
    cost = f", {float(np.median(render_ms[-20:])):.0f} ms each to render" if render_ms else ""
    return f"{HEAD_TEXT}: {hz:g} pictures/s{cost}"


class ScenePanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        console = session.console
        scene = console.loop.snapshot.status.get("scene") or {}
        in_force = scene.get("scene") if scene.get("scene") in SCENES else "none"
        speed = scene.get("throw_speed_mps")
        with gui.add_folder("Task scene"):
            self.state = gui.add_markdown("")
            self.scene = gui.add_dropdown(
                "Scene", tuple(SCENES), initial_value=in_force,
                hint=" · ".join(f"{s.name}: {s.summary}" for s in SCENES.values()))
            self.throw = gui.add_number("Throw speed (m/s)", float(speed or THROW_SPEED_MPS),
                                        step=0.5, hint=THROW_HINT)
            self.use_scene = gui.add_button(
                "Use this scene", icon=viser.Icon.CUBE,
                hint="rebuilds the simulation with the scene's objects: the robot restarts "
                     "standing; the scene in force is only reset")
            self.use_scene.on_click(self._use_scene)
            self.reset = gui.add_button(
                "Reset scene", icon=viser.Icon.REFRESH,
                hint="puts the objects where the task starts (catch: throws again); the robot "
                     "stays where it is")
            self.reset.on_click(self._reset)
            self.answer = gui.add_markdown("")
        with gui.add_folder("Head camera"):
            picture = console.head_picture
            self.head = gui.add_image(picture if picture is not None else blank_picture(),
                                      format="jpeg", jpeg_quality=80)
            self.head_note = gui.add_markdown("")
        self._scene_shown: str | None = in_force
        self._speed_shown: float | None = speed

    # ------------------------------------------------------------------ callbacks
    def _use_scene(self, event) -> None:
        scene = str(self.scene.value)
        speed = None
        if scene == "catch":
            speed = self._typed_speed()
            if speed is None:
                return
        if scene == self._in_force().get("scene"):
            self.session.put(self.answer, "content", f"⏳ resetting **{scene}**…")
        else:
            self.session.put(self.answer, "content",
                             f"⏳ switching to **{scene}**: building it off the loop; the robot "
                             "restarts standing")
        self.session.send(cmd.SetScene(scene, throw_speed_mps=speed), on_ok=self._done,
                          on_refused=self._refused, quiet=True)

    def _reset(self, event) -> None:
        speed = None
        if self._in_force().get("scene") == "catch":
            speed = self._typed_speed()
            if speed is None:
                return
        self.session.put(self.answer, "content", "⏳ resetting…")
        self.session.send(cmd.ResetScene(throw_speed_mps=speed), on_ok=self._done,
                          on_refused=self._refused, quiet=True)

    def _typed_speed(self) -> float | None:
        """The throw speed typed [m/s], or None after refusing it in words."""
        speed, why = throw_speed_or_refusal(self.throw.value)
        if speed is None:
            self.session.notify("Scene refused", why, error=True)
            self._refused(why)
        return speed

    def _done(self, result) -> None:
        name = str(result.get("scene", "?")) if isinstance(result, dict) else "?"
        speed = result.get("throw_speed_mps") if isinstance(result, dict) else None
        throw = f" · throws at {speed:g} m/s" if name == "catch" and speed is not None else ""
        self.session.put(self.answer, "content", f"✔ scene **{name}** in force, reset{throw}")
        self.session.notify("Scene", f"{name}: {scene_summary(name)}{throw}")
        if speed is not None:
            self._show_speed(float(speed))

    def _refused(self, message: str) -> None:
        self.session.put(self.answer, "content", f"✖ **refused:** {message} — nothing changed")
        speed = self._in_force().get("throw_speed_mps")
        if isinstance(speed, int | float):
            self._show_speed(float(speed))

    def _in_force(self) -> dict:
        return self.session.console.loop.snapshot.status.get("scene") or {}

    def _show_speed(self, speed: float) -> None:
        """Put the throw speed in force in its field, also over what the browser holds."""
        # As the tuning fields do: a browser holding garbage never sent it, so viser believes
        # the field unchanged; another value first, the right one a moment later.
        self.session.forget(self.throw, "value")
        self.session.put(self.throw, "value", speed + 1.0)
        timer = threading.Timer(0.3, self._put_speed, args=(speed,))
        timer.daemon = True
        timer.start()
        self._speed_shown = speed

    def _put_speed(self, speed: float) -> None:
        self.session.forget(self.throw, "value")
        self.session.put(self.throw, "value", speed)

    # ------------------------------------------------------------------ read-outs
    def show_head(self, picture: np.ndarray) -> None:
        """Show a head camera picture (the console's head-camera thread)."""
        if not self.session.closed:
            self.head.image = picture

    def refresh(self, view) -> None:
        put = self.session.put
        scene = view.status.get("scene") or {}
        name = scene.get("scene")
        # The dropdown shows the scene in force whenever it changes (here, elsewhere, at start);
        # in between it keeps what the operator picked, not yet applied.
        if name in SCENES and name != self._scene_shown:
            self.session.forget(self.scene, "value")
            put(self.scene, "value", name)
            self._scene_shown = name
        speed = scene.get("throw_speed_mps")
        if isinstance(speed, int | float) and speed != self._speed_shown:
            self._show_speed(float(speed))
        target = switching_to(view.status)
        if target is not None:
            put(self.state, "content", f"⏳ switching to **{target}**: building it off the loop; "
                                       "the robot restarts standing")
        else:
            put(self.state, "content", scene_markdown(scene))
        put(self.throw, "disabled", "catch" not in (name, self.scene.value))
        put(self.reset, "disabled", name in (None, "none") or target is not None)
        console = self.session.console
        head = console.head
        put(self.head_note, "content", head_note(console.cfg.head_camera_hz, head.note,
                                                 head.frames, head.render_ms))
