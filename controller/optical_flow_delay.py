"""Latency from video, the paper's way (Sec. VI-D "Latency Analysis", appendix "Optical Flow
Latency Estimation"): the signal math after the optical flow, numpy only.

The pipeline, one video per side (the operator's, the robot's; both may be one video with two
regions):

1. dense optical flow between consecutive frames (Farneback; `sim.optical_flow` calls OpenCV);
2. the flow vectors averaged in a region of each video (:func:`region_mean_flow`);
3. the mean vector projected on a motion direction (:func:`project_flow`): one sample per pair
   of consecutive frames, a velocity-like motion signal in [px/frame];
4. each signal standardised, zero mean and unit standard deviation (:func:`standardise`), so
   that the alignment is blind to the amplitudes (camera distance, region size, robot scale);
5. the two waveforms aligned (:func:`align_waveforms`): the lag ``L`` maximising the Pearson
   correlation of ``operator[n]`` and ``robot[n + L]`` over their overlap, searched over whole
   frames in ``[min_lag, max_lag]`` and refined below a frame by a parabola through the peak
   and its two neighbours (`controller.delay.estimate_delay_with_confidence`, the project's one
   cross-correlation law, which also gives a confidence and refuses a weak or ambiguous peak).

Uncertainty (:func:`estimate_video_latency`): the same alignment in non-overlapping windows of
``window_s`` seconds of the operator's signal, each slid along the robot's signal (so every lag
is judged over the whole window); ``uncertainty_s`` is the standard deviation of the window
estimates (the spread of one window's estimate, the "±" of the paper's 54 ± 4 ms) and
``standard_error_s`` that over the square root of their number. The latency itself comes from
the whole clip.

Image coordinates throughout: x to the right, y down, in pixels; a direction ``(dx, dy)`` is in
the same axes, so "up" is ``(0, -1)``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from controller.delay import MIN_CONFIDENCE, estimate_delay_with_confidence
from controller.errors import DelayEstimationError, ParameterError, ShapeError

__all__ = [
    "DIRECTIONS",
    "Region",
    "VideoLatency",
    "WaveformAlignment",
    "align_waveforms",
    "estimate_video_latency",
    "parse_direction",
    "project_flow",
    "region_mean_flow",
    "standardise",
]

#: Named motion directions, unit vectors in image coordinates (x right, y down).
DIRECTIONS: dict[str, tuple[float, float]] = {
    "up": (0.0, -1.0), "down": (0.0, 1.0), "left": (-1.0, 0.0), "right": (1.0, 0.0)}
MIN_WINDOWS = 2  # fewest windows that give a spread


@dataclass(frozen=True)
class Region:
    """A rectangle of a frame in pixels: top-left corner ``(x, y)``, ``width`` x ``height``."""

    x: int
    y: int
    width: int
    height: int

    @classmethod
    def parse(cls, text: str) -> Region:
        """``"x,y,w,h"`` (integers, pixels) to a Region.

        Raises:
            ParameterError: If it is not four integers or the size is not positive.
        """
        parts = [p.strip() for p in str(text).split(",")]
        if len(parts) != 4 or not all(re.fullmatch(r"[+-]?\d+", p) for p in parts):
            raise ParameterError(f"a region is 'x,y,w,h' in whole pixels, got {text!r}")
        x, y, w, h = (int(p) for p in parts)
        if w < 1 or h < 1:
            raise ParameterError(f"a region needs a positive width and height, got {text!r}")
        return cls(x, y, w, h)

    def check_inside(self, width: int, height: int, name: str = "region") -> None:
        """Raise ParameterError unless the region lies inside a ``width`` x ``height`` frame."""
        if (self.x < 0 or self.y < 0 or self.width < 1 or self.height < 1
                or self.x + self.width > width or self.y + self.height > height):
            raise ParameterError(
                f"{name} {self} reaches outside the {width}x{height} frame: x + width must be "
                f"<= {width} and y + height <= {height}, x and y >= 0")

    def __str__(self) -> str:
        return f"{self.x},{self.y},{self.width},{self.height}"


def parse_direction(text: str | tuple[float, float]) -> np.ndarray:
    """A motion direction as a (2,) unit vector in image coordinates (x right, y down).

    Accepts a name (up, down, left, right), ``"dx,dy"`` or a pair.

    Raises:
        ParameterError: For an unknown name, a malformed pair or a zero vector.
    """
    if isinstance(text, str):
        name = text.strip().lower()
        if name in DIRECTIONS:
            return np.array(DIRECTIONS[name])
        try:
            vector = np.array([float(p) for p in name.split(",")])
        except ValueError:
            vector = np.zeros(0)
    else:
        vector = np.asarray(text, dtype=float)
    if vector.shape != (2,) or not np.all(np.isfinite(vector)) or not np.hypot(*vector) > 0:
        raise ParameterError(f"a direction is one of {', '.join(DIRECTIONS)} or 'dx,dy' (image "
                             f"axes: x right, y down; not both zero), got {text!r}")
    return vector / np.hypot(*vector)


def region_mean_flow(flow: np.ndarray, region: Region | None = None) -> np.ndarray:
    """Mean flow vector (2,) [px/frame] of a dense flow field (H, W, 2) inside `region`.

    ``flow[y, x] = (dx, dy)``; None averages the whole field.
    """
    flow = np.asarray(flow)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ShapeError(f"a dense flow field has shape (H, W, 2), got {flow.shape}")
    if region is not None:
        region.check_inside(flow.shape[1], flow.shape[0])
        flow = flow[region.y:region.y + region.height, region.x:region.x + region.width]
    return flow.reshape(-1, 2).mean(axis=0)


def project_flow(mean_flows: ArrayLike, direction) -> np.ndarray:
    """Mean flow vectors (N, 2) projected on a direction: the 1-D motion signal (N,)."""
    flows = np.asarray(mean_flows, dtype=float)
    if flows.ndim != 2 or flows.shape[1] != 2:
        raise ShapeError(f"mean flow vectors have shape (N, 2), got {flows.shape}")
    return flows @ parse_direction(direction)


def standardise(signal, name: str = "signal") -> np.ndarray:
    """``(s - mean) / std``: zero mean, unit standard deviation, shape (N,).

    Raises:
        DelayEstimationError: For a non-finite or flat signal (nothing moved in the region).
    """
    s = np.asarray(signal, dtype=float)
    if s.ndim != 1 or s.size < 2:
        raise ShapeError(f"{name} must be 1-D with at least 2 samples, got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise DelayEstimationError(f"{name} contains NaN or infinite values")
    std = float(np.std(s))
    if not std > 1e-9 * max(1.0, float(np.max(np.abs(s)))):
        raise DelayEstimationError(
            f"{name} is flat: nothing moves along the direction in its region; check the "
            "region (x,y,w,h in pixels) and the direction")
    return (s - s.mean()) / std


@dataclass(frozen=True)
class WaveformAlignment:
    """The lag of the robot's waveform behind the operator's.

    Attributes:
        lag_s: The delay [s], None ("no estimate") when the peak is not trusted.
        peak_lag_s: The best lag found, trusted or not [s] (None when nothing correlates).
        correlation: Pearson correlation at the best lag, in [-1, 1].
        confidence: `controller.delay.DelayEstimate.confidence`, in [0, 1].
        reason: Why there is no estimate; None when ``lag_s`` is set.
    """

    lag_s: float | None
    peak_lag_s: float | None
    correlation: float
    confidence: float
    reason: str | None


def align_waveforms(operator, robot, fps: float, *, max_lag_s: float, min_lag_s: float = 0.0,
                    min_confidence: float = MIN_CONFIDENCE) -> WaveformAlignment:
    """Align two standardised motion signals (N,) sampled at `fps` [Hz]; see the module doc.

    The search runs over ``[min_lag_s, max_lag_s]`` [s]. Through a causal system the robot
    cannot lead the operator, so the default lower end is 0: a best lag at an end of the range,
    a negative correlation (wrong direction on one side) or a weak or ambiguous peak (a motion
    period shorter than the range) is "no estimate" with a reason, never a number.
    """
    if not fps > 0:
        raise ParameterError(f"fps must be positive, got {fps}")
    x, y = standardise(operator, "operator signal"), standardise(robot, "robot signal")
    if x.shape != y.shape:
        raise ShapeError(f"the two signals differ in length: {x.size} and {y.size} samples")
    estimate = estimate_delay_with_confidence(
        x, y, 1.0 / fps, max_lag_s, min_lag_s=min_lag_s, min_confidence=min_confidence)
    return WaveformAlignment(estimate.lag_s, estimate.peak_lag_s, estimate.correlation,
                             estimate.confidence, estimate.reason)


@dataclass(frozen=True)
class VideoLatency:
    """A latency from two motion signals, with its uncertainty.

    Attributes:
        latency_s: Delay of the robot behind the operator over the whole clip [s], or None
            ("no estimate", see ``reason``).
        uncertainty_s: Standard deviation (ddof 1) of the window estimates [s]; None with fewer
            than two windows that gave an estimate.
        standard_error_s: ``uncertainty_s / sqrt(windows estimated)`` [s], or None.
        window_s: Length of each window [s].
        window_latencies_s: One entry per window, in order: its delay [s] or None.
        correlation: Pearson correlation at the whole clip's best lag.
        confidence: The whole clip's confidence, in [0, 1].
        reason: Why there is no estimate, or None.
        operator, robot: The standardised signals (N,), one sample per pair of frames.
        fps: Frame rate [Hz].
    """

    latency_s: float | None
    uncertainty_s: float | None
    standard_error_s: float | None
    window_s: float
    window_latencies_s: tuple[float | None, ...]
    correlation: float
    confidence: float
    reason: str | None
    operator: np.ndarray
    robot: np.ndarray
    fps: float

    def as_dict(self) -> dict:
        """JSON-ready, in milliseconds (the signals left out)."""

        def ms(v: float | None) -> float | None:
            return None if v is None else 1e3 * v

        return {"estimated_ms": ms(self.latency_s), "uncertainty_ms": ms(self.uncertainty_s),
                "standard_error_ms": ms(self.standard_error_s), "window_s": self.window_s,
                "window_estimates_ms": [ms(v) for v in self.window_latencies_s],
                # JSON has no NaN: an undefined correlation is null.
                "correlation": self.correlation if math.isfinite(self.correlation) else None,
                "confidence": self.confidence,
                "reason": self.reason, "samples": int(self.operator.size), "fps": self.fps}


def _template_lag(x: np.ndarray, y: np.ndarray, start: int, length: int, k_lo: int, k_hi: int,
                  min_confidence: float) -> float | None:
    """Lag [samples] of ``y`` behind the window ``x[start:start + length]``, or None.

    The operator's window is a template slid along the robot's whole signal: the Pearson
    correlation of ``x[n]`` and ``y[n + L]`` for ``n`` in the window, every lag over the same
    ``length`` samples (cutting both signals to the window instead would shrink the overlap with
    the lag and bias a window of one period by a few ms), refined by a parabola through the peak
    and its neighbours. None when the peak is at an end of the range or explains less than
    `min_confidence` of the variance (r² below it).
    """
    template = x[start:start + length] - x[start:start + length].mean()
    segments = np.lib.stride_tricks.sliding_window_view(y, length)[start + k_lo:start + k_hi + 1]
    centred = segments - segments.mean(axis=1, keepdims=True)
    norms = np.linalg.norm(centred, axis=1) * np.linalg.norm(template)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(norms > 0, centred @ template / norms, -np.inf)
    i = int(np.argmax(r))
    if i == 0 or i == r.size - 1 or not r[i] > 0 or r[i] ** 2 < min_confidence:
        return None
    curvature = r[i - 1] - 2.0 * r[i] + r[i + 1]
    shift = 0.5 * (r[i - 1] - r[i + 1]) / curvature if curvature < 0 else 0.0
    return float(k_lo + i + shift)


def estimate_video_latency(operator, robot, fps: float, *, max_lag_s: float = 0.5,
                           min_lag_s: float = 0.0, window_s: float = 4.0,
                           min_confidence: float = MIN_CONFIDENCE) -> VideoLatency:
    """Latency [s] of the robot's motion signal behind the operator's, with its uncertainty.

    Args:
        operator, robot: Projected flow signals (N,) [px/frame], sample n between frames n and
            n + 1 of each video (the half-frame offset is the same on both sides).
        fps: Frame rate of both videos [Hz].
        max_lag_s, min_lag_s: The lag range searched [s]; keep ``max_lag_s`` under half the
            motion's period, or the peak is ambiguous (and refused).
        window_s: Length of the non-overlapping windows the uncertainty comes from [s], at
            least twice ``max_lag_s``; windows start where every lag of the range fits.
        min_confidence: Confidence below which an alignment is "no estimate".

    Raises:
        DelayEstimationError: For signals too short for the lag range, flat or non-finite.
        ParameterError: For a window shorter than twice the largest lag or a bad lag range.
    """
    if not (fps > 0 and max_lag_s > min_lag_s and window_s > 0):
        raise ParameterError(f"need fps > 0, max_lag_s > min_lag_s and window_s > 0, got fps "
                             f"{fps}, lags [{min_lag_s}, {max_lag_s}] s, window {window_s} s")
    x = np.asarray(operator, dtype=float)
    y = np.asarray(robot, dtype=float)
    if x.ndim != 1 or x.shape != y.shape:
        raise ShapeError(f"the two signals must be 1-D of equal length, got {x.shape} and "
                         f"{y.shape}")
    reach = max(abs(min_lag_s), abs(max_lag_s))
    needed = 2 * math.ceil(reach * fps - 1e-9)
    if x.size < max(needed, 16):
        raise DelayEstimationError(
            f"the clip gives {x.size} flow samples ({x.size + 1} frames, {x.size / fps:.2f} s "
            f"at {fps:g} fps); lags up to {1e3 * reach:g} ms need at least {max(needed, 16)}: "
            "use a longer clip or a smaller lag range")
    per_window = int(round(window_s * fps))
    if per_window < needed:
        raise ParameterError(f"window_s = {window_s:g} s must be at least twice the largest lag "
                             f"({2 * reach:g} s)")
    whole = align_waveforms(x, y, fps, max_lag_s=max_lag_s, min_lag_s=min_lag_s,
                            min_confidence=min_confidence)
    k_lo = math.ceil(min_lag_s * fps - 1e-9)
    k_hi = math.floor(max_lag_s * fps + 1e-9)
    windows: list[float | None] = []
    start = max(0, -k_lo)
    while start + per_window + max(k_hi, 0) <= x.size:
        lag = _template_lag(x, y, start, per_window, k_lo, k_hi, min_confidence)
        windows.append(None if lag is None else lag / fps)
        start += per_window
    found = np.array([w for w in windows if w is not None])
    spread = float(np.std(found, ddof=1)) if found.size >= MIN_WINDOWS else None
    error = None if spread is None else spread / math.sqrt(found.size)
    return VideoLatency(whole.lag_s, spread, error, per_window / fps, tuple(windows),
                        whole.correlation, whole.confidence, whole.reason,
                        standardise(x, "operator signal"), standardise(y, "robot signal"), fps)
