"""Datasets from recorded episodes: the LeRobot v3.0 layout and export, streaming feature
statistics, and video rendered after the fact from recorded states."""

from recordings.dataset.export_lerobot import ExportCfg, export_lerobot
from recordings.dataset.stats import StreamingStats, aggregate_stats

__all__ = ["ExportCfg", "StreamingStats", "aggregate_stats", "export_lerobot"]
