"""Play a recorded episode back into the server as an operator source.

`EpisodeReplay` turns an episode's raw input file into the lock-step stream the loop pumps
(`payloads_until(t_s)`), with the recorded calibration (`.calibration`, load it before the first
tick so the replay maps exactly as the live run did), the source to select (`.source`) and the
length (`.duration_s`). Time 0 of the replay is the loop's clock when the episode started
(`meta["clock_ns"]`, which `recordings.integration` records), else the first recorded message;
receive times keep their recorded spacing, so replay tick j sees the frames the recorded tick
j saw. The file is read lazily, one message ahead. A payload the recorder kept only the head of
(a long rejected one, `recordings.raw_input.TruncatedPayload`) comes back as that head plus a
NUL byte, so the replay rejects it (as malformed) as the live server rejected the whole.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from recordings.errors import RecordingError
from recordings.raw_input import read_raw_input
from recordings.reader import EpisodeReader, open_episode

__all__ = ["EpisodeReplay"]


class EpisodeReplay:
    """Args:
    episode: An episode folder, or an id under `root`.
    root: The data folder (for ids).
    source: The source to drive the robot; default the episode's own (its meta's "source",
        else the source of most recorded messages).
    offset_s: Shift of the whole stream in replay time [s] (e.g. to let the robot settle).
    """

    def __init__(self, episode: str | Path, root: str | Path = "data",
                 source: str | None = None, offset_s: float = 0.0):
        self.reader: EpisodeReader = open_episode(root, str(episode))
        path = self.reader.raw_path
        if not path.is_file():
            raise RecordingError(f"episode {self.reader.id} has no raw input file")
        first = last = None
        count = 0
        for receive_ns, _ in read_raw_input(path):  # one streaming pass for the extent
            first = receive_ns if first is None else first
            last = receive_ns
            count += 1
        if first is None:
            raise RecordingError(f"episode {self.reader.id} recorded no operator messages")
        self.messages = count
        start = self.reader.meta.get("clock_ns")
        self._first_ns = int(start) if isinstance(start, int) else first
        self._offset_ns = round(offset_s * 1e9)
        self.duration_s = (last - self._first_ns) * 1e-9 + offset_s
        self.calibration: dict | None = self.reader.calibration
        self.source = source or self.reader.meta.get("source") or self._main_source()
        self._iter = read_raw_input(path)
        self._next: tuple[int, bytes] | None = next(self._iter, None)

    def _main_source(self) -> str:
        by_source = (self.reader.manifest or {}).get("raw_by_source") or {}
        if by_source:
            return Counter(by_source).most_common(1)[0][0]
        raise RecordingError(f"episode {self.reader.id}: no source recorded; pass source=")

    def payloads_until(self, t_s: float) -> list[tuple[int, bytes]]:
        """Messages whose replay time is ≤ t_s, as (receive ns on the replay clock, payload)."""
        limit = round(t_s * 1e9)
        out = []
        while self._next is not None:
            stamp = self._next[0] - self._first_ns + self._offset_ns
            if stamp > limit:
                break
            out.append((stamp, self._next[1]))
            self._next = next(self._iter, None)
        return out

    @property
    def finished(self) -> bool:
        return self._next is None
