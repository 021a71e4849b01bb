"""Demonstration recording: the crash-safe episode recorder, episode storage and readers,
export to LeRobot v3 datasets, video rendering and replay of recorded operator input."""

from recordings.compare import compare_reports, episode_report
from recordings.dataset.export_lerobot import ExportCfg, export_lerobot
from recordings.dataset.stats import StreamingStats, aggregate_stats
from recordings.episode_replay import EpisodeReplay
from recordings.errors import EpisodeNotFoundError, RecorderBusyError, RecordingError
from recordings.integration import attach, loop_meta
from recordings.raw_input import RawInputWriter, read_raw_header, read_raw_input
from recordings.reader import EpisodeReader, open_episode
from recordings.recorder import Recorder, RecorderCfg
from recordings.replay_compare import replay_episode

__all__ = [
    "EpisodeNotFoundError",
    "EpisodeReader",
    "EpisodeReplay",
    "ExportCfg",
    "RawInputWriter",
    "Recorder",
    "RecorderBusyError",
    "RecorderCfg",
    "RecordingError",
    "StreamingStats",
    "aggregate_stats",
    "attach",
    "compare_reports",
    "episode_report",
    "export_lerobot",
    "loop_meta",
    "open_episode",
    "read_raw_header",
    "read_raw_input",
    "replay_episode",
]
