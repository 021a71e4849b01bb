"""The panel layout every browser gets: the header, then one tab per job."""

from __future__ import annotations

import viser

from console.panels.calibration import CalibrationPanel
from console.panels.header import HeaderPanel
from console.panels.metrics import MetricsPanel
from console.panels.recording import RecordingPanel
from console.panels.source import SourcePanel
from console.panels.tuning import TuningPanel
from console.panels.view import ViewPanel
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
