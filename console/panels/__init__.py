"""The console's panels, one module per job; each browser gets its own instances."""

from console.panels.calibration_panel import CalibrationPanel
from console.panels.header_panel import HeaderPanel
from console.panels.metrics_panel import MetricsPanel
from console.panels.recording_panel import RecordingPanel
from console.panels.scene_panel import ScenePanel
from console.panels.source_panel import SourcePanel
from console.panels.tuning_panel import TuningPanel
from console.panels.view_panel import ViewPanel

__all__ = ["CalibrationPanel", "HeaderPanel", "MetricsPanel", "RecordingPanel", "ScenePanel",
           "SourcePanel", "TuningPanel", "ViewPanel"]
