"""The panel layout every browser gets: the header, then one tab per job."""

from __future__ import annotations

import viser

from console.panels.calibration_panel import CalibrationPanel
from console.panels.header_panel import HeaderPanel
from console.panels.metrics_panel import MetricsPanel
from console.panels.recording_panel import RecordingPanel
from console.panels.scene_panel import ScenePanel
from console.panels.source_panel import SourcePanel
from console.panels.tuning_panel import TuningPanel
from console.panels.view_panel import ViewPanel
from console.session import ClientSession

TABS = (("Calibrate", CalibrationPanel), ("Tune", TuningPanel), ("Latency", MetricsPanel),
        ("Source", SourcePanel), ("Scene", ScenePanel), ("Record", RecordingPanel),
        ("View", ViewPanel))
PANEL_WIDTH_PX = 520  # wide enough for the tables and the tab row on one line
# Every icon the panels use. viser reads each from a zip of ~5000 icons the first time (opening
# the zip costs ~30 ms of the interpreter lock); reading them when the console starts, before
# the loop runs, keeps that out of the first page load (tests/console check the list is whole).
ICONS: tuple[str, ...] = (
    "USER", "DEVICE_FLOPPY", "FOLDER_OPEN", "HAND_STOP", "PLAYER_RECORD", "PLAYER_STOP", "TRASH",
    "DOWNLOAD", "PLUG", "ROUTE", "PLAYER_PLAY", "ROBOT", "CAMERA", "CUBE", "REFRESH")


def warm_icons() -> None:
    """Read the panels' icons into viser's cache (see ICONS)."""
    from viser._icons import svg_from_icon

    for name in ICONS:
        svg_from_icon(getattr(viser.Icon, name))


def tab_order(calibrated: bool) -> tuple:
    """Calibrate first while nobody is calibrated; once calibrated (by the server itself, a file
    or another browser), Latency first and Calibrate after the others' daily work."""
    if not calibrated:
        return TABS
    first = dict(TABS)
    order = ("Latency", "Tune", "Source", "Scene", "Record", "Calibrate", "View")
    return tuple((label, first[label]) for label in order)


def build_session(console, client: viser.ClientHandle) -> ClientSession:
    """Build one browser's GUI and return its session."""
    session = ClientSession(console, client)
    gui = client.gui
    gui.configure_theme(control_width="large", show_share_button=False, dark_mode=True,
                        brand_color=(28, 110, 190))
    gui.main_panel.dock_right()
    gui.main_panel.set_width(PANEL_WIDTH_PX)
    session.panels.append(HeaderPanel(session))
    tabs = gui.add_tab_group()
    calibrated = bool(console.loop.snapshot.status.get("calibrated"))
    for label, panel in tab_order(calibrated):
        with tabs.add_tab(label):
            session.panels.append(panel(session))
    return session
