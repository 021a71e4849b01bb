"""Variants of a real clip for training: the same captured person, moving a little otherwise.

Two OMOMO clips ship offline and one is held out, so the student sees one real recording. A
`ClipVariant` plays it mirrored left for right, faster or slower, scaled and turned, from a
later start (the robot meets each part of the motion in another state), forwards then backwards
(`ClipOperator(ping_pong=True)`): the kinematics stay a real person's, the student does not
learn one trajectory by heart. The calibration pose at the start is varied with the clip (the
mapping calibrates on it), and the mirror keeps the link order: the left hand's motion,
mirrored, becomes the right hand's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.quaternion import quat_from_yaw, quat_mul, quat_to_matrix

__all__ = ["ClipVariant", "VariantDraw", "draw_variant"]

#: Link order of a tracker frame (pelvis, head, left hand, right hand, left foot, right foot)
#: with left and right swapped.
_MIRRORED_LINKS = (0, 1, 3, 2, 5, 4)


@dataclass(frozen=True)
class VariantDraw:
    """Attributes:
    mirror: Reflect y -> -y and swap left and right links.
    time_scale: The captured motion plays this many times as fast (the calibration hold and
        the move into the first frame keep their length).
    scale: Positions scaled about the world origin (a taller or shorter person).
    yaw_rad: The whole scene turned about the world's vertical axis [rad].
    start_s: Where in the captured motion the variant begins [s of clip time]: after the
        calibration hold it blends into that frame instead of the first.
    """

    mirror: bool = False
    time_scale: float = 1.0
    scale: float = 1.0
    yaw_rad: float = 0.0
    start_s: float = 0.0

    def __post_init__(self) -> None:
        if not (0.25 <= self.time_scale <= 4.0 and 0.5 <= self.scale <= 2.0):
            raise ValueError(f"time_scale must be within [0.25, 4] and scale within [0.5, 2], "
                             f"got {self.time_scale}, {self.scale}")
        if not self.start_s >= 0.0:
            raise ValueError(f"start_s must be at least 0 s, got {self.start_s}")


def draw_variant(rng: np.random.Generator, motion_s: float = 0.0) -> VariantDraw:
    """A variant: mirrored half of the time, 0.7-1.3x as fast, 0.9-1.1x as tall, any heading,
    and half of the time starting up to halfway into the `motion_s` seconds of captured motion."""
    later = rng.random() < 0.5
    return VariantDraw(mirror=bool(rng.random() < 0.5),
                       time_scale=float(rng.uniform(0.7, 1.3)),
                       scale=float(rng.uniform(0.9, 1.1)),
                       yaw_rad=float(rng.uniform(-math.pi, math.pi)),
                       start_s=float(rng.uniform(0.0, 0.5 * motion_s)) if later else 0.0)


class ClipVariant:
    """An operator (`tracker_poses(t)` in the world frame) playing `clip` as `draw` says.

    Args:
        clip: A `server.bench.floor_bench.ClipOperator` (ping-pong or not) started at
            `draw.start_s` (`start_at`: it holds the calibration pose, then moves into that
            frame).
        draw: The variant.

    Attributes:
        duration_s: One pass of the captured motion at this speed, with the lead-in [s].
        ping_pong: The clip's own (whether it plays on after its last frame).

    Raises:
        ValueError: The clip starts elsewhere than `draw.start_s`.
    """

    def __init__(self, clip, draw: VariantDraw) -> None:
        if clip.start_s != draw.start_s:
            raise ValueError(f"the clip starts at {clip.start_s} s, the variant at "
                             f"{draw.start_s} s")
        self.clip, self.draw = clip, draw
        self.ping_pong = bool(clip.ping_pong)
        start = clip.motion_start_s
        self.duration_s = start + (clip.duration_s - start) / draw.time_scale
        self._turn = quat_from_yaw(draw.yaw_rad)
        self._rotation = quat_to_matrix(self._turn)

    def _clip_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The clip's poses at variant time `t`, before mirroring, scaling and turning."""
        start = self.clip.motion_start_s
        return self.clip.tracker_poses(t if t < start else
                                       start + (t - start) * self.draw.time_scale)

    def tracker_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        positions, quats = self._clip_poses(t)
        positions, quats = np.array(positions, float), np.array(quats, float)
        if self.draw.mirror:
            # Reflection through the x-z plane: p -> M p, R -> M R M with M = diag(1, -1, 1),
            # which for (w, x, y, z) negates x and z.
            positions = positions[list(_MIRRORED_LINKS)] * np.array([1.0, -1.0, 1.0])
            quats = quats[list(_MIRRORED_LINKS)] * np.array([1.0, -1.0, 1.0, -1.0])
        positions = self.draw.scale * positions @ self._rotation.T
        return positions, quat_mul(self._turn, quats)
