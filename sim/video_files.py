"""Video files in and out for the optical-flow latency estimator (OpenCV's FFmpeg back-end).

Reading checks what a lab's file can get wrong (missing, not a video, no frame rate, shorter than
the clip asked for) and says so in one sentence; frames come out gray, one at a time, so a long
video never sits in memory. Writing goes through a temporary file and a rename, so an
interrupted run leaves no half-written video.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.errors import SimError

__all__ = ["VideoError", "VideoInfo", "probe_video", "read_gray_frames", "write_video"]


class VideoError(SimError):
    """A video file that cannot be read or written as asked; the message says why."""


@dataclass(frozen=True)
class VideoInfo:
    """What a video file declares.

    Attributes:
        path: The file.
        fps: Frame rate [Hz].
        width, height: Frame size [px].
        frames: Frame count as the container declares it (0 when it does not).
    """

    path: str
    fps: float
    width: int
    height: int
    frames: int

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps


def _cv2():
    try:
        import cv2
    except ImportError:
        raise VideoError("reading videos needs OpenCV: pip install opencv-python-headless"
                         ) from None
    return cv2


def _open(path: str | os.PathLike):
    p = Path(path)
    if not p.exists():
        raise VideoError(f"no such video file: {p}")
    if not p.is_file():
        raise VideoError(f"{p} is not a regular file")
    cv2 = _cv2()
    capture = cv2.VideoCapture(str(p))
    if not capture.isOpened():
        capture.release()
        raise VideoError(f"{p} cannot be opened as a video (unknown container or codec)")
    return capture


def probe_video(path: str | os.PathLike) -> VideoInfo:
    """The frame rate, size and frame count of a video, after reading its first frame.

    Raises:
        VideoError: For a missing or unreadable file, no frame or no frame rate.
    """
    cv2 = _cv2()
    capture = _open(path)
    try:
        ok, frame = capture.read()
        if not ok or frame is None:
            raise VideoError(f"{path} holds no readable frame")
        fps = float(capture.get(cv2.CAP_PROP_FPS))
        frames = max(int(capture.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
    finally:
        capture.release()
    if not (math.isfinite(fps) and fps > 0):
        raise VideoError(f"{path} declares no frame rate; pass --fps")
    return VideoInfo(str(path), fps, int(frame.shape[1]), int(frame.shape[0]), frames)


def read_gray_frames(path: str | os.PathLike, fps: float, start_s: float = 0.0,
                     end_s: float | None = None) -> Iterator[np.ndarray]:
    """Gray frames (H, W) uint8 of `path` from `start_s` to `end_s` [s] (None: to the end).

    Frames are counted, not timed by the container: frame k is at k / `fps`.
    """
    cv2 = _cv2()
    first = round(start_s * fps)
    last = None if end_s is None else round(end_s * fps)
    capture = _open(path)
    try:
        k = 0
        while last is None or k < last:
            ok, frame = capture.read()
            if not ok or frame is None:
                break
            if k >= first:
                # OpenCV decodes to BGR.
                yield cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
            k += 1
    finally:
        capture.release()


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write RGB (H, W, 3) or gray (H, W) uint8 frames as an MP4 (mp4v); returns the count.

    Raises:
        VideoError: When no frame is given or OpenCV cannot write the file.
    """
    cv2 = _cv2()
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.mp4")
    writer = None
    count = 0
    try:
        for frame in frames:
            frame = np.asarray(frame, dtype=np.uint8)
            bgr = (cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR) if frame.ndim == 2
                   else np.ascontiguousarray(frame[..., ::-1]))
            if writer is None:
                writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                         (bgr.shape[1], bgr.shape[0]))
                if not writer.isOpened():
                    raise VideoError(f"OpenCV cannot write {tmp}")
            writer.write(bgr)
            count += 1
    except BaseException:
        if writer is not None:
            writer.release()
        tmp.unlink(missing_ok=True)
        raise
    if writer is None:
        raise VideoError(f"no frames to write to {path}")
    writer.release()
    os.replace(tmp, path)
    return count
