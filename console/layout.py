"""The panel layout every browser gets: the header, then one tab per job."""

from __future__ import annotations

import viser

from console.panels.calibration_panel import CalibrationPanel
from console.panels.header_panel import HeaderPanel
from console.panels.metrics_panel import MetricsPanel
from console.panels.recording_panel import RecordingPanel
from console.panels.source_panel import SourcePanel
from console.panels.tuning_panel import TuningPanel
from console.panels.view_panel import ViewPanel
from console.session import ClientSession

TABS = (("Calibrate", CalibrationPanel), ("Tune", TuningPanel), ("Latency", MetricsPanel),
        ("Source", SourcePanel), ("Record", RecordingPanel), ("View", ViewPanel))


def build_session(console, client: viser.ClientHandle) -> ClientSession:
    """Build one browser's GUI and return its session."""
    session = ClientSession(console, client)
    gui = client.gui
    gui.configure_theme(control_width="large", show_share_button=False, dark_mode=True,
                        brand_color=(28, 110, 190))
    session.panels.append(HeaderPanel(session))
    tabs = gui.add_tab_group()
    # No tab icons: with them the six tabs wrap onto two rows.
    for label, panel in TABS:
        with tabs.add_tab(label):
            session.panels.append(panel(session))
    return session
