"""Dense optical flow (Farneback, OpenCV) between consecutive frames, averaged in a region and
projected on a direction: the paper's 1-D motion signal of a video (Sec. VI-D).

The only module that calls OpenCV's flow; the math around it lives in
`controller.optical_flow_delay`. Flow is computed on the region with a margin around it rather
than on the whole frame: the region's mean is what counts, and the margin (default 32 px, more
than the coarsest pyramid level's window reaches at the default settings) keeps the region's
border away from the crop's edge, where Farneback extrapolates. ``margin_px=None`` uses the whole
frame.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from controller.optical_flow_delay import Region, parse_direction, region_mean_flow
from sim.errors import SimError

__all__ = ["FarnebackCfg", "farneback_flow", "flow_signal", "to_gray"]


@dataclass(frozen=True, kw_only=True)
class FarnebackCfg:
    """`cv2.calcOpticalFlowFarneback`'s parameters (OpenCV's documented example values).

    Attributes:
        pyr_scale: Scale between pyramid levels (< 1).
        levels: Pyramid levels, the full image included.
        winsize: Averaging window [px]; larger is smoother and sees faster motion.
        iterations: Iterations per pyramid level.
        poly_n: Pixel neighbourhood of the polynomial expansion (5 or 7).
        poly_sigma: Gaussian sigma of that expansion (1.1 for poly_n 5, 1.5 for 7).
        margin_px: Pixels kept around the region when cropping; None: the whole frame.
    """

    pyr_scale: float = 0.5
    levels: int = 3
    winsize: int = 15
    iterations: int = 3
    poly_n: int = 5
    poly_sigma: float = 1.2
    margin_px: int | None = 32

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("pyr_scale", "levels", "winsize", "iterations",
                                              "poly_n", "poly_sigma", "margin_px")}


def _cv2():
    try:
        import cv2
    except ImportError:
        raise SimError("optical flow needs OpenCV: pip install opencv-python-headless") from None
    return cv2


def to_gray(frame: np.ndarray) -> np.ndarray:
    """A frame (H, W) or (H, W, 3) RGB, uint8, as (H, W) uint8 gray."""
    frame = np.asarray(frame)
    if frame.ndim == 2:
        gray = frame
    elif frame.ndim == 3 and frame.shape[2] == 3:
        gray = _cv2().cvtColor(np.ascontiguousarray(frame), _cv2().COLOR_RGB2GRAY)
    else:
        raise SimError(f"a frame has shape (H, W) or (H, W, 3), got {frame.shape}")
    return np.ascontiguousarray(gray, dtype=np.uint8)


def farneback_flow(previous: np.ndarray, current: np.ndarray,
                   cfg: FarnebackCfg | None = None) -> np.ndarray:
    """Dense flow (H, W, 2) [px/frame] from gray `previous` to `current` (H, W) uint8."""
    cfg = cfg or FarnebackCfg()
    return _cv2().calcOpticalFlowFarneback(previous, current, None, cfg.pyr_scale, cfg.levels,
                                           cfg.winsize, cfg.iterations, cfg.poly_n,
                                           cfg.poly_sigma, 0)


def _crop(region: Region, width: int, height: int, margin: int | None
          ) -> tuple[tuple[slice, slice], Region]:
    """The crop around `region` and the region in the crop's coordinates."""
    if margin is None:
        return (slice(0, height), slice(0, width)), region
    x0, y0 = max(region.x - margin, 0), max(region.y - margin, 0)
    x1 = min(region.x + region.width + margin, width)
    y1 = min(region.y + region.height + margin, height)
    inner = Region(region.x - x0, region.y - y0, region.width, region.height)
    return (slice(y0, y1), slice(x0, x1)), inner


def flow_signal(frames: Iterable[np.ndarray], region: Region | None, direction,
                cfg: FarnebackCfg | None = None, *, name: str = "video",
                progress: bool = False) -> np.ndarray:
    """The motion signal (N - 1,) [px/frame] of N frames: Farneback flow between consecutive
    frames, its mean in `region` (None: the whole frame), projected on `direction`.

    Args:
        frames: (H, W) gray or (H, W, 3) RGB uint8 frames, all the same size.
        region: Where the motion is, in pixels.
        direction: A name or (dx, dy) in image axes (`controller.optical_flow_delay`).
        cfg: Flow parameters.
        name: The video's name in messages and on the progress bar.
        progress: Show a tqdm bar on stderr.

    Raises:
        SimError: For frames of changing size or fewer than two frames.
        ParameterError: For a region outside the frame or a bad direction.
    """
    from tqdm import tqdm

    cfg = cfg or FarnebackCfg()
    unit = parse_direction(direction)
    samples: list[float] = []
    previous = None
    crop: tuple[slice, slice] = (slice(None), slice(None))
    inner: Region | None = None
    shape: tuple[int, ...] = ()
    bar = tqdm(desc=f"optical flow ({name})", unit="frame", disable=not progress,
               file=sys.stderr, leave=False)
    try:
        for frame in frames:
            gray = to_gray(frame)
            if previous is None:
                shape = gray.shape
                height, width = shape
                area = region or Region(0, 0, width, height)
                area.check_inside(width, height, f"the {name} region")
                crop, inner = _crop(area, width, height, cfg.margin_px)
            elif gray.shape != shape:
                raise SimError(f"{name}: frames change size from {shape} to {gray.shape}")
            else:
                flow = farneback_flow(previous, np.ascontiguousarray(gray[crop]), cfg)
                samples.append(float(region_mean_flow(flow, inner) @ unit))
            previous = np.ascontiguousarray(gray[crop])
            bar.update()
    finally:
        bar.close()
    if not samples:
        raise SimError(f"{name} has fewer than two frames: optical flow needs consecutive frames")
    return np.array(samples)
