"""The console's panels, one module per job; each browser gets its own instances."""

from console.panels.calibration import CalibrationPanel
from console.panels.header import HeaderPanel
from console.panels.metrics import MetricsPanel
from console.panels.recording import RecordingPanel
from console.panels.source import SourcePanel
from console.panels.tuning import TuningPanel
from console.panels.view import ViewPanel

__all__ = ["CalibrationPanel", "HeaderPanel", "MetricsPanel", "RecordingPanel", "SourcePanel",
           "TuningPanel", "ViewPanel"]
