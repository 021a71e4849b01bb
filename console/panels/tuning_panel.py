"""Tuning: η per joint group, the indirect drives' η, ω_n and ζ; the bound and the theoretical
and measured control delays next to them.

Edits are staged and sent together with *Apply*: a number field reports every keystroke, and
typing "25" must not pass through ω_n = 2 on the robot. A refused change (out of range, above
the bound, not in control) changes nothing, and the fields return to the values in force.
"""

from __future__ import annotations

import math
import threading

import viser

from console.panels.metrics_panel import stream_rate_hz
from console.session import Panel
from console.theory_readout import THEORY_OMEGA, tuning_markdown
from server.loop import commands as cmd
from server.loop.tuning import OMEGA_N_RANGE

FIELDS: tuple[tuple[str, str, float, str], ...] = (
    ("omega_n", "ω_n (rad/s)", 0.5, "natural frequency of every joint's PD loop; kp = M ω_n², "
     f"kd = 2 ζ M ω_n; allowed {OMEGA_N_RANGE[0]:g}–{OMEGA_N_RANGE[1]:g} rad/s"),
    ("zeta", "ζ", 0.05, "damping ratio (1: critically damped, as in the paper)"),
    ("eta_arms", "η arms", 0.01, "velocity feedforward ratio of the arm joints"),
    ("eta_legs", "η legs", 0.01, "velocity feedforward ratio of the hips and knees"),
    ("eta_waist", "η waist", 0.01, "velocity feedforward ratio of the waist yaw"),
)
INDIRECT_TEXT = "ankles, waist roll and pitch (driven through linkages)"
# The panel's own names for the fields, in messages too.
LABELS: dict[str, str] = {"omega_n": "ω_n", "zeta": "ζ", "eta_arms": "η arms",
                          "eta_legs": "η legs", "eta_waist": "η waist",
                          "eta_indirect": "η indirect"}


def _number(value) -> float | None:
    """A field's value as a finite float, None for a blank or garbage entry."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def in_force(tuning: dict) -> dict[str, float]:
    """The editable fields' values from `Tuning.as_dict()`."""
    eta = tuning["eta"]
    return {"omega_n": float(tuning["omega_n"]), "zeta": float(tuning["zeta"]),
            "eta_arms": float(eta["arms"]), "eta_legs": float(eta["legs"]),
            "eta_waist": float(eta["waist"]), "eta_indirect": float(tuning["eta_indirect"])}


def staged_changes(fields: dict[str, float], current: dict[str, float]) -> dict[str, float]:
    """The fields whose edited value differs from the value in force."""
    return {name: value for name, value in fields.items()
            if not math.isclose(value, current[name], rel_tol=0.0, abs_tol=1e-9)}


def indirect_label(eta_indirect: float) -> str:
    if eta_indirect == 0.0:
        return "fixed: η = 0 (no feedforward)"
    return f"overridden: η = {eta_indirect:g}"


class TuningPanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        self.inputs: dict[str, viser.GuiNumberHandle] = {}
        start = in_force(session.console.loop.tuning.as_dict())
        for name, label, step, hint in FIELDS:
            self.inputs[name] = gui.add_number(label, start[name], step=step, hint=hint)
            self.inputs[name].on_update(lambda event, n=name: self._edited(event, n))
        with gui.add_folder("Indirect drives", expand_by_default=False):
            self.indirect = gui.add_text("η indirect", indirect_label(start["eta_indirect"]),
                                         disabled=True, hint=INDIRECT_TEXT)
            self.inputs["eta_indirect"] = gui.add_number(
                "override η", start["eta_indirect"], step=0.01,
                hint=f"feedforward ratio of the {INDIRECT_TEXT}; 0 as in the paper")
        buttons = gui.add_button_group("Tuning", ("Apply", "Revert"))
        buttons.on_click(self._clicked)
        self.answer = gui.add_markdown("Edit the values, then press **Apply**.")
        self.theory = gui.add_markdown("")
        self._shown_in_force: dict[str, float] | None = None
        self._seen_in_force: dict[str, float] | None = None  # as the last refresh saw it
        self._pending_put: threading.Timer | None = None

    def _edited(self, event, name: str) -> None:
        if event.client is None:  # set by refresh, not typed
            return
        if self._pending_put is not None:
            # The operator typed after a forced show: its delayed second half must not
            # overwrite what they typed.
            self._pending_put.cancel()
        if _number(event.target.value) is None:
            self.session.put(self.answer, "content",
                             f"✖ **{LABELS[name]}** is not a number: type a value, then *Apply*")

    def _clicked(self, event) -> None:
        current = in_force(self.session.console.loop.tuning.as_dict())
        if event.target.value == "Revert":
            self._show(current, force=True)
            self.session.put(self.answer, "content", "reverted to the values in force")
            return
        typed = {n: _number(h.value) for n, h in self.inputs.items()}
        bad = [LABELS[n] for n, v in typed.items() if v is None]
        if bad:
            self._show(current, force=True)
            self.session.put(self.answer, "content",
                             f"✖ **not a number:** {', '.join(bad)} — nothing changed; the "
                             "fields show the values in force again")
            return
        changes = staged_changes({n: float(v) for n, v in typed.items() if v is not None},
                                 current)
        if not changes:
            self._show(current, force=True)
            self.session.put(self.answer, "content",
                             "nothing to apply: the fields hold the values in force")
            return
        self.session.put(self.answer, "content", "⏳ applying…")
        self.session.send(cmd.SetTuning(**changes), on_ok=lambda r: self._applied(changes, r),
                          on_refused=self._refused, quiet=True)

    def _applied(self, changes: dict[str, float], result: dict) -> None:
        self._show(in_force(result), force=True)
        text = ", ".join(f"{LABELS[n]} = {v:g}" for n, v in changes.items())
        self.session.put(self.answer, "content", f"✔ applied: {text}")
        self.session.notify("Tuning applied", text)

    def _refused(self, message: str) -> None:
        self._show(in_force(self.session.console.loop.tuning.as_dict()), force=True)
        self.session.put(self.answer, "content",
                         f"✖ **refused:** {message} — nothing changed")

    def _show(self, values: dict[str, float], force: bool = False) -> None:
        """Put the values in force in the fields (`force`: also over the browser's edits)."""
        for name, handle in self.inputs.items():
            if force:
                self.session.forget(handle, "value")
                # viser sends nothing when the value it holds is unchanged, yet the browser
                # may show something else (a field of garbage that never became a number, which
                # the browser never sent): send another value first, the right one a moment
                # later (sent together, the browser's React merges them into no change).
                handle.value = values[name] + 1.0
            else:
                self.session.put(handle, "value", values[name])
        if force:
            if self._pending_put is not None:
                self._pending_put.cancel()
            timer = threading.Timer(0.3, self._put_values, args=(values,))
            timer.daemon = True
            timer.start()
            self._pending_put = timer
        self.session.put(self.indirect, "value", indirect_label(values["eta_indirect"]))
        self._shown_in_force = values

    def _put_values(self, values: dict[str, float]) -> None:
        for name, handle in self.inputs.items():
            self.session.forget(handle, "value")
            self.session.put(handle, "value", values[name])

    def refresh(self, view) -> None:
        current = in_force(view.tuning)
        if current != self._seen_in_force:
            self._seen_in_force = current
            if current != self._shown_in_force:
                # Changed elsewhere (API, another browser): show what is in force now. Only
                # on a change: a view taken before this panel's own Apply still holds the old
                # values, and showing them would overwrite what the operator types next.
                self._show(current, force=True)
        latency = view.status.get("latency") or {}
        console = self.session.console
        self.session.put(self.theory, "content", tuning_markdown(
            view.tuning, latency.get("control_delay_ms"), THEORY_OMEGA,
            measured_e2e_ms=latency.get("e2e_ms"), stream_rate_hz=stream_rate_hz(view),
            since_change_s=console.since_tuning_change_s(), window_s=console.latency_window_s,
            velocity=console.theory_velocity))
