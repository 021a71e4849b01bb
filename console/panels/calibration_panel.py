"""Calibration: the pose to take (a picture of the G1 in it), a Calibrate button with a countdown,
the measured anthropometrics and scales, refusals that say what to fix, save and load by name.
"""

from __future__ import annotations

import threading
import time

import viser

from console.countdown import countdown_html, measuring_html, result_html
from console.format import calibration_markdown
from console.session import Panel
from server.loop import commands as cmd

POSE_TEXT = ("**Calibration pose** — stand upright, feet under the hips, both arms stretched "
             "straight forward at shoulder height. Press *Calibrate*, take the pose during the "
             "countdown and hold it until the answer comes. Recalibrate at any time.")
NO_SAVED = "(none saved)"


class CalibrationPanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui, console = self.gui, session.console
        gui.add_markdown(POSE_TEXT)
        image, _ = console.picture
        gui.add_image(image, label="the G1 in the calibration pose", format="jpeg",
                      jpeg_quality=85)
        self.operator = gui.add_text("Operator", "", hint="the operator's name, used to save "
                                     "the calibration (letters, digits, _ - .)")
        self.button = gui.add_button("Calibrate", icon=viser.Icon.USER, color="green")
        self.button.on_click(self._calibrate)
        self.check = gui.add_markdown("")  # the pose check, live, before Calibrate
        self.answer = gui.add_markdown("")
        self.result = gui.add_markdown("Not calibrated yet.")
        with gui.add_folder("Saved calibrations"):
            self.save = gui.add_button("Save under the operator's name",
                                       icon=viser.Icon.DEVICE_FLOPPY)
            self.save.on_click(self._save)
            self.saved = gui.add_dropdown("Saved", (NO_SAVED,))
            self.load = gui.add_button("Load", icon=viser.Icon.FOLDER_OPEN)
            self.load.on_click(self._load)
        self._counting = threading.Lock()
        self._modal = None
        self._overlay = None

    # ------------------------------------------------------------------ actions
    def _calibrate(self, event) -> None:
        if self.session.check_control() is not None:
            return
        if not self._counting.acquire(blocking=False):
            return  # a countdown is already running
        threading.Thread(target=self._countdown, name="calibrate-countdown", daemon=True).start()

    def _countdown(self) -> None:
        put = self.session.put
        try:
            self._open_overlay()
            seconds = int(self.session.console.cfg.countdown_s)
            for step, left in enumerate(range(seconds, 0, -1)):
                put(self.button, "label", f"Calibrating in {left}…")
                put(self.answer, "content", f"**{left}** — take the calibration pose and hold it")
                self._overlay_shows(countdown_html(left, step))
                time.sleep(1.0)
            put(self.button, "label", "Calibrating…")
            self._overlay_shows(measuring_html())
            name = self.operator.value.strip() or None
        except Exception:
            self._counting_done()
            self._close_overlay()
            raise
        # The answer (or the refusal) ends the countdown, on a console worker thread.
        self.session.send(cmd.Calibrate(operator=name), on_ok=self._calibrated,
                          on_refused=self._calibration_refused, quiet=True)

    # ------------------------------------------------------------------ the overlay
    def _open_overlay(self) -> None:
        if self.session.closed:
            return
        try:
            self._modal = self.session.client.gui.add_modal("Calibration")
            with self._modal:
                self._overlay = self.session.client.gui.add_html("")
        except Exception:  # noqa: BLE001 - the browser may have gone; the countdown goes on
            self._modal = self._overlay = None

    def _overlay_shows(self, html: str) -> None:
        if self._overlay is not None and not self.session.closed:
            self._overlay.content = html

    def _close_overlay(self, after_s: float = 0.0) -> None:
        modal, self._modal, self._overlay = self._modal, None, None
        if modal is None:
            return

        def close() -> None:
            try:
                modal.close()
            except Exception:  # noqa: BLE001 - gone with its browser
                pass

        if after_s > 0:
            timer = threading.Timer(after_s, close)
            timer.daemon = True
            timer.start()
        else:
            close()

    def _counting_done(self) -> None:
        if self._counting.locked():
            self.session.put(self.button, "label", "Calibrate")
            self._counting.release()

    def _calibrated(self, result: dict) -> None:
        self._counting_done()
        self._overlay_shows(result_html(True, f"scale s = {result.get('scale', float('nan')):.3f}"))
        self._close_overlay(after_s=1.5)
        self.session.put(self.answer, "content", "✔ calibrated")
        self.session.put(self.result, "content",
                         calibration_markdown(result, self.operator.value.strip() or None))
        self.session.notify("Calibrated", f"scale s = {result.get('scale', float('nan')):.3f}")

    def _calibration_refused(self, message: str) -> None:
        self._counting_done()
        self._overlay_shows(result_html(False, message))
        self._close_overlay(after_s=4.0)
        self._refused(message)

    def _refused(self, message: str) -> None:
        self.session.put(self.answer, "content", f"✖ **refused:** {message}")

    def _save(self, event) -> None:
        name = self.operator.value.strip()
        self.session.send(cmd.SaveCalibration(name),
                          on_ok=lambda r: self.session.put(self.answer, "content",
                                                           f"✔ saved as **{name}**"),
                          on_refused=self._refused)

    def _load(self, event) -> None:
        name = self.saved.value
        if name == NO_SAVED:
            self.session.notify("Load", "no calibration saved yet", error=True)
            return
        self.session.send(cmd.LoadCalibration(name),
                          on_ok=lambda r: self.session.put(self.answer, "content",
                                                           f"✔ loaded **{name}**"),
                          on_refused=self._refused)

    # ------------------------------------------------------------------ read-outs
    def refresh(self, view) -> None:
        put = self.session.put
        status = view.status
        put(self.result, "content", calibration_markdown(status.get("calibration"),
                                                         status.get("calibration_name")))
        check = status.get("calibration_check") or {}
        if check.get("ready"):
            put(self.check, "content", "**Pose check:** ✔ in the pose and still: ready to "
                                       "calibrate")
        elif check:
            put(self.check, "content", "**Pose check:**\n" + "\n".join(
                f"- {problem}" for problem in check.get("problems", ())))
        error = status.get("calibration_error")
        if error and not status.get("calibrated"):
            put(self.answer, "content", f"✖ **automatic calibration refused:** {error}")
        options = tuple(view.calibrations) or (NO_SAVED,)
        put(self.saved, "options", options)
