"""Latency and tracking: end-to-end latency and control delay next to the tracking errors they
cost, per-stage timings, stream health, real-time factor and missed deadlines, live plots.
"""

from __future__ import annotations

import time

import numpy as np
from viser import uplot

from console.format import health_markdown, latency_tracking_markdown, stage_table
from console.session import Panel


def _series(label: str, stroke: str) -> uplot.Series:
    return uplot.Series(label=label, stroke=stroke, width=2)


def _plot_options(y_label: str) -> dict:
    return {"scales": {"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
            "axes": (uplot.Axis(label="t − now (s)"), uplot.Axis(label=y_label)),
            "legend": uplot.Legend(show=True), "height": 150, "aspect": 2.0}


class MetricsPanel(Panel):
    def __init__(self, session):
        super().__init__(session)
        gui = self.gui
        self.summary = gui.add_markdown("")
        empty = np.zeros(2)
        self.latency_plot = gui.add_uplot(
            (np.array([-1.0, 0.0]), empty, empty),
            (uplot.Series(label="t"), _series("end-to-end", "#e8590c"),
             _series("control delay", "#1c7ed6")),
            title="latency over the last minute (ms)", **_plot_options("ms"))
        self.tracking_plot = gui.add_uplot(
            (np.array([-1.0, 0.0]), empty, empty),
            (uplot.Series(label="t"), _series("E_pos", "#2f9e44"),
             _series("E_l_pos", "#ae3ec9")),
            title="tracking error over the last minute (mm)", **_plot_options("mm"))
        with gui.add_folder("Per-stage latency", expand_by_default=True):
            self.stages = gui.add_markdown("")
        with gui.add_folder("Stream health", expand_by_default=True):
            self.health = gui.add_markdown("")
        self._plotted_at = 0.0

    def refresh(self, view) -> None:
        put = self.session.put
        put(self.summary, "content", latency_tracking_markdown(view.status))
        put(self.stages, "content", stage_table(
            view.stages, f"last {view.stage_window_s:g} s of ticks with a frame"))
        put(self.health, "content", health_markdown(view.health, view.rejected,
                                                    view.status.get("source", "")))
        console = self.session.console
        now = time.monotonic()
        if now - self._plotted_at < 1.0 / console.cfg.plot_hz:
            return
        self._plotted_at = now
        for history, plot in ((console.latency_history, self.latency_plot),
                              (console.tracking_history, self.tracking_plot)):
            if len(history) >= 2:
                plot.data = history.arrays(relative_to=view.wall_s)
