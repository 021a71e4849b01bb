"""Latency and tracking: end-to-end latency and control delay, measured next to the theory, the
tracking errors they cost, per-stage timings, stream health, real-time factor and missed
deadlines, and live plots of the last minute (time axis −60…0 s, hover for values).
"""

from __future__ import annotations

import logging
import time

import numpy as np
from viser import uplot

from console.format import health_markdown, latency_tracking_markdown, stage_table
from console.session import Panel
from console.theory_readout import THEORY_OMEGA, fmt_ms, predicted_end_to_end_ms, settling_text

log = logging.getLogger(__name__)
# Stroke colours of the plotted series (the browser test finds the drawn lines by them).
LATENCY_COLOURS = ("#e8590c", "#1c7ed6")  # end-to-end, control delay
TRACKING_COLOURS = ("#2f9e44", "#ae3ec9")  # E_pos, E_l_pos


def _series(label: str, stroke: str, unit: str) -> uplot.Series:
    return uplot.Series(label=f"{label} ({unit})", stroke=stroke, width=2)


def _plot_options(y_label: str, window_s: float) -> dict:
    # A fixed time range: "now" at the right edge and the window to the left, whatever the data.
    return {"scales": {"x": uplot.Scale(time=False, auto=False, range=(-window_s, 0.0)),
                       "y": uplot.Scale(auto=True)},
            "axes": (uplot.Axis(label="time before now (s)"), uplot.Axis(label=y_label)),
            "legend": uplot.Legend(show=True, live=True),
            "cursor": uplot.Cursor(show=True), "height": 170, "aspect": 2.0}


def stream_rate_hz(view) -> float | None:
    """The active source's measured rate [Hz] (None before it sends)."""
    health = view.health.get(view.status.get("source", ""))
    rate = getattr(health, "rate_hz", None)
    return rate if isinstance(rate, int | float) and rate > 0 else None


class MetricsPanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        window = session.console.cfg.history_window_s
        self.theory = gui.add_markdown("")
        self.summary = gui.add_markdown("")
        empty = np.zeros(0)
        self.latency_plot = gui.add_uplot(
            (empty, empty, empty),
            (uplot.Series(label="t (s)"), _series("end-to-end", LATENCY_COLOURS[0], "ms"),
             _series("control delay", LATENCY_COLOURS[1], "ms")),
            title="latency, last minute", **_plot_options("ms", window))
        self.tracking_plot = gui.add_uplot(
            (empty, empty, empty),
            (uplot.Series(label="t (s)"), _series("E_pos", TRACKING_COLOURS[0], "mm"),
             _series("E_l_pos", TRACKING_COLOURS[1], "mm")),
            title="tracking error, last minute", **_plot_options("mm", window))
        self.plot_note = gui.add_markdown("")
        with gui.add_folder("Per-stage latency", expand_by_default=True):
            self.stages = gui.add_markdown("")
        with gui.add_folder("Stream health", expand_by_default=True):
            self.health = gui.add_markdown("")
        self._plotted_at = 0.0

    def refresh(self, view) -> None:
        # The plots first and on their own: a read-out that cannot be formatted must never
        # keep them from drawing.
        try:
            self._plot(view)
        except Exception:  # noqa: BLE001
            log.exception("updating the live plots")
        put = self.session.put
        console = self.session.console
        latency = view.status.get("latency") or {}
        predicted = predicted_end_to_end_ms(view.tuning, stream_rate_hz(view), THEORY_OMEGA,
                                            console.theory_velocity)
        put(self.theory, "content",
            f"Predicted end-to-end at ω = {THEORY_OMEGA:g} rad/s (the tuning, the "
            f"{1e3 * float(view.tuning['policy_period_s']):g} ms hold, the stream's rate): "
            f"**{fmt_ms(predicted)}** · "
            f"{settling_text(console.since_tuning_change_s(), console.latency_window_s)}")
        put(self.summary, "content", latency_tracking_markdown(view.status))
        put(self.stages, "content", stage_table(
            view.stages, f"last {view.stage_window_s:g} s of ticks with a frame"))
        put(self.health, "content", health_markdown(view.health, view.rejected,
                                                    view.status.get("source", "")))
        if latency.get("e2e_ms") is None and len(console.latency_history) == 0:
            put(self.plot_note, "content", "No latency estimate in the last minute: the "
                "estimates need the operator to move (see the reasons above).")
        else:
            put(self.plot_note, "content", "")

    def _plot(self, view) -> None:
        console = self.session.console
        now = time.monotonic()
        if now - self._plotted_at < 1.0 / console.cfg.plot_hz:
            return
        self._plotted_at = now
        for history, plot in ((console.latency_history, self.latency_plot),
                              (console.tracking_history, self.tracking_plot)):
            if len(history) >= 1:
                plot.data = history.arrays(relative_to=view.wall_s)
