"""The active source's recent frames, for a calibration that judges half a second, not one frame.

The loop adds each new frame it sees (at most one per tick, the newest); calibration checks that
the operator held still over the window (controller.pose_check.check_stillness) and calibrates
on the window's mean pose.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from server.io.frames import PoseFrame

__all__ = ["PoseWindow"]


class PoseWindow:
    """Frames of one source over the last `span_s` of arrival time.

    Args:
        span_s: How much history to keep [s]; at least the stillness window.
    """

    def __init__(self, span_s: float = 1.0) -> None:
        self._span_ns = round(span_s * 1e9)
        self._frames: deque[PoseFrame] = deque()

    def add(self, frame: PoseFrame) -> None:
        """Keep `frame`; a frame of another source than the kept ones starts a new window."""
        if self._frames and self._frames[-1].source != frame.source:
            self._frames.clear()
        self._frames.append(frame)
        while self._frames[0].receive_ns < frame.receive_ns - self._span_ns:
            self._frames.popleft()

    def clear(self) -> None:
        self._frames.clear()

    def arrays(self, window_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The frames of the last `window_s` [s]: arrival times (T,) [s], positions (T, 6, 3)
        [m] and quaternions (T, 6, 4); T may be 0."""
        frames = list(self._frames)
        if frames:
            newest = frames[-1].receive_ns
            frames = [f for f in frames if f.receive_ns >= newest - round(window_s * 1e9)]
        if not frames:
            return np.zeros(0), np.zeros((0, 6, 3)), np.zeros((0, 6, 4))
        return (np.array([f.receive_ns * 1e-9 for f in frames]),
                np.stack([f.positions for f in frames]), np.stack([f.quats for f in frames]))
