"""A synthetic human operator: procedural motions of the tracked bodies, in our world frame.

It stands in for a person in a capture volume, so the whole stack runs and is tested without
hardware. Every motion starts in the calibration pose of DESIGN.md (upright, feet under the hips,
both arms straight forward at shoulder height) and blends into the motion afterwards.

Body proportions follow common anthropometric ratios of stature (pelvis at 0.53 H, shoulders at
0.82 H, arm reach 0.36 H); each can be overridden. Trackers sit on the body with fixed, non-trivial
mounting rotations, as real ones do, so the mapping's per-link offsets are exercised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from controller.quaternion import quat_from_axis_angle, quat_mul

Motion = Literal["calibration", "reciprocate", "reach", "squat", "step", "walk", "turn",
                 "walk_turn", "pace"]
MOTIONS: tuple[str, ...] = ("calibration", "reciprocate", "reach", "squat", "step", "walk", "turn",
                            "walk_turn", "pace")

# Bodies the synthetic operator produces; the first six are the project's tracked links.
BODY_NAMES: tuple[str, ...] = ("pelvis", "torso", "left_hand", "right_hand", "left_foot",
                               "right_foot", "head")


def _mount(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    return quat_from_axis_angle(np.asarray(axis, float) / np.linalg.norm(axis), angle)


# Tracker orientation relative to the body segment (w, x, y, z): arbitrary but fixed.
DEFAULT_MOUNTS = np.stack([
    _mount((0, 0, 1), 0.3),      # pelvis: belt marker set turned a little
    _mount((1, 0, 0), -0.2),     # torso: chest plate tilted
    _mount((1, 1, 0), 1.2),      # left hand
    _mount((1, -1, 0), -1.2),    # right hand
    _mount((0, 1, 0), 0.5),      # left foot: on the instep
    _mount((0, 1, 0), 0.5),      # right foot
    _mount((0, 1, 0), 0.15),     # head
])


@dataclass(kw_only=True)
class HumanBody:
    """A parametric operator. Lengths in [m]; None derives the value from `height_m`.

    Attributes:
        height_m: Stature.
        pelvis_height_m: Pelvis tracker height when standing.
        shoulder_height_m: Shoulder joint height when standing.
        shoulder_half_width_m: Lateral distance of each shoulder from the body's midline.
        arm_length_m: Shoulder to hand tracker, arm straight.
        foot_half_spread_m: Lateral distance of each foot from the midline when standing.
        foot_tracker_height_m: Height of the foot trackers above the floor.
        mounts: (7, 4) tracker mounting rotations (w, x, y, z) in BODY_NAMES order.
    """

    height_m: float = 1.75
    pelvis_height_m: float | None = None
    shoulder_height_m: float | None = None
    shoulder_half_width_m: float | None = None
    arm_length_m: float | None = None
    foot_half_spread_m: float | None = None
    foot_tracker_height_m: float = 0.08
    mounts: np.ndarray = field(default_factory=lambda: DEFAULT_MOUNTS.copy())

    def __post_init__(self) -> None:
        h = self.height_m
        if not (1.0 <= h <= 2.3):
            raise ValueError(f"height_m must be within [1.0, 2.3] m, got {h}")
        self.pelvis_height_m = self.pelvis_height_m or 0.53 * h
        self.shoulder_height_m = self.shoulder_height_m or 0.82 * h
        self.shoulder_half_width_m = self.shoulder_half_width_m or 0.105 * h
        self.arm_length_m = self.arm_length_m or 0.36 * h
        self.foot_half_spread_m = self.foot_half_spread_m or 0.06 * h
        if not (0.2 <= self.arm_length_m <= 1.2):
            raise ValueError(f"arm_length_m must be within [0.2, 1.2] m, got {self.arm_length_m}")


@dataclass(kw_only=True)
class MotionCfg:
    """Which motion, and its parameters.

    Attributes:
        motion: One of MOTIONS.
        calibration_s: Time held in the calibration pose first, in [s].
        blend_s: Time to blend from the calibration pose into the motion, in [s].
        frequency_hz: Frequency of periodic motions (reciprocate, squat, step).
        amplitude_m: Amplitude of the reciprocating hand motion (vertical, right hand).
        speed_mps: Forward walking speed.
        yaw_rate: Turning rate in [rad/s].
        start_xy: Where the operator stands in the capture volume, in [m].
        start_yaw: Which way the operator faces, in [rad].
        pace_speed_mps: `pace`: the peak speed of each straight leg [m/s] (a person walking
            briskly: 1.4 m/s).
        pace_length_m: `pace`: the length of each leg [m] (a 4 m capture volume, less a step at
            each end).
        pace_turn_s: `pace`: how long each 180° turn at the ends takes [s].
    """

    motion: Motion = "reciprocate"
    calibration_s: float = 2.0
    blend_s: float = 1.0
    frequency_hz: float = 0.5
    amplitude_m: float = 0.1
    speed_mps: float = 0.3
    yaw_rate: float = 0.3
    start_xy: tuple[float, float] = (0.0, 0.0)
    start_yaw: float = 0.0
    pace_speed_mps: float = 1.4
    pace_length_m: float = 3.0
    pace_turn_s: float = 2.0

    def __post_init__(self) -> None:
        if self.motion not in MOTIONS:
            raise ValueError(f"unknown motion {self.motion!r}; choose one of {', '.join(MOTIONS)}")
        if not (0.01 <= self.frequency_hz <= 5.0):
            raise ValueError(f"frequency_hz must be within [0.01, 5] Hz, got {self.frequency_hz}")
        if not (0.1 <= self.pace_speed_mps <= 3.0 and 0.5 <= self.pace_length_m <= 20.0
                and 0.3 <= self.pace_turn_s <= 10.0):
            raise ValueError("pace needs pace_speed_mps in [0.1, 3] m/s, pace_length_m in "
                             "[0.5, 20] m and pace_turn_s in [0.3, 10] s")


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class SyntheticOperator:
    """Poses of a `HumanBody` performing a `MotionCfg` at time t (seconds from the start)."""

    STEP_PERIOD_S = 1.0  # a full gait cycle; each foot swings for half of it

    def __init__(self, body: HumanBody | None = None, motion: MotionCfg | None = None):
        self.body = body or HumanBody()
        self.motion = motion or MotionCfg()

    # -------------------------------------------------------------------- path of the pelvis
    def _envelope(self, t: float) -> float:
        m = self.motion
        return _smoothstep((t - m.calibration_s) / m.blend_s) if m.blend_s > 0 else float(
            t >= m.calibration_s)

    def _moving_time(self, t: float) -> float:
        """Time integral of the envelope: how far a ramped-in constant velocity has carried."""
        m = self.motion
        t0, tb = m.calibration_s, max(m.blend_s, 1e-9)
        if t <= t0:
            return 0.0
        if t >= t0 + tb:
            return tb / 2.0 + (t - t0 - tb)
        x = (t - t0) / tb  # integral of 3x^2 - 2x^3 over [0, x], times tb
        return tb * (x**3 - x**4 / 2.0)

    def _path(self, t: float) -> tuple[float, float, float]:
        """Heading-frame origin (x, y) and yaw of the walking path at time t."""
        m = self.motion
        speed = m.speed_mps if m.motion in ("walk", "walk_turn") else 0.0
        rate = m.yaw_rate if m.motion in ("turn", "walk_turn") else 0.0
        s = self._moving_time(t)
        yaw = m.start_yaw + rate * s
        if m.motion == "pace":
            dx, turned = self._pace(s)
            dy, yaw = 0.0, m.start_yaw + turned
        elif abs(rate) < 1e-9:
            dx, dy = speed * s, 0.0
        else:  # an arc of radius speed / rate
            dx = speed / rate * (math.sin(rate * s))
            dy = speed / rate * (1.0 - math.cos(rate * s))
        c, si = math.cos(m.start_yaw), math.sin(m.start_yaw)
        return m.start_xy[0] + c * dx - si * dy, m.start_xy[1] + si * dx + c * dy, yaw

    def _pace(self, s: float) -> tuple[float, float]:
        """`pace` at moving time s: distance along the start heading [m] and yaw turned [rad].

        Back and forth on a line: a leg of `pace_length_m` whose speed rises and falls as
        (1 - cos) to `pace_speed_mps` at its middle, a 180° turn in place (smoothstep in
        `pace_turn_s`), the leg back, a turn; then again.
        """
        m = self.motion
        walk_s = 2.0 * m.pace_length_m / m.pace_speed_mps  # (1 - cos) profile: mean = peak / 2
        cycle = 2.0 * (walk_s + m.pace_turn_s)
        laps, tau = divmod(s, cycle)
        turned = 2.0 * math.pi * laps

        def along(x: float) -> float:
            return 0.5 * m.pace_speed_mps * (x - walk_s / (2 * math.pi) * math.sin(
                2 * math.pi * x / walk_s))

        if tau < walk_s:
            return along(tau), turned
        tau -= walk_s
        if tau < m.pace_turn_s:
            return m.pace_length_m, turned + math.pi * _smoothstep(tau / m.pace_turn_s)
        tau -= m.pace_turn_s
        if tau < walk_s:
            return m.pace_length_m - along(tau), turned + math.pi
        tau -= walk_s
        return 0.0, turned + math.pi * (1.0 + _smoothstep(tau / m.pace_turn_s))

    def _gait(self) -> bool:
        return self.motion.motion in ("step", "walk", "turn", "walk_turn", "pace")

    def _foot(self, t: float, side: int) -> tuple[np.ndarray, float]:
        """World position of a foot tracker and its yaw; side +1 left, -1 right."""
        b, m = self.body, self.motion
        lateral = side * b.foot_half_spread_m
        if not self._gait() or t < m.calibration_s:
            x, y, yaw = self._path(t)
            return np.array([x - math.sin(yaw) * lateral, y + math.cos(yaw) * lateral,
                             b.foot_tracker_height_m]), yaw
        period = self.STEP_PERIOD_S if m.motion != "step" else 1.0 / m.frequency_hz
        phase0 = 0.0 if side > 0 else 0.5
        tau = (t - m.calibration_s) / period - phase0
        cycle = math.floor(tau)
        frac = tau - cycle

        def landing(n: int) -> tuple[float, float, float]:
            # Each swing lands where the path will be a quarter cycle after touchdown.
            t_land = m.calibration_s + (n + phase0 + 0.5 + 0.25) * period
            x, y, yaw = self._path(max(t_land, m.calibration_s))
            return x - math.sin(yaw) * lateral, y + math.cos(yaw) * lateral, yaw

        if frac < 0.5:  # swing from the previous landing to the next
            start = landing(cycle - 1) if cycle >= 0 else self._stand_foot(side)
            end = landing(cycle)
            s = _smoothstep(frac / 0.5)
            lift = 0.08 * math.sin(math.pi * frac / 0.5) * self._envelope(t)
            x = start[0] + (end[0] - start[0]) * s
            y = start[1] + (end[1] - start[1]) * s
            yaw = start[2] + (end[2] - start[2]) * s
            return np.array([x, y, b.foot_tracker_height_m + lift]), yaw
        x, y, yaw = landing(cycle) if cycle >= 0 else self._stand_foot(side)
        return np.array([x, y, b.foot_tracker_height_m]), yaw

    def _stand_foot(self, side: int) -> tuple[float, float, float]:
        x, y, yaw = self._path(0.0)
        lateral = side * self.body.foot_half_spread_m
        return x - math.sin(yaw) * lateral, y + math.cos(yaw) * lateral, yaw

    # -------------------------------------------------------------------- the whole body
    def body_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Segment poses without tracker mountings: positions (7, 3), quats (7, 4), BODY_NAMES."""
        b, m = self.body, self.motion
        e = self._envelope(t)
        w = 2.0 * math.pi * m.frequency_hz
        tm = max(t - m.calibration_s, 0.0)
        x, y, yaw = self._path(t)
        left_foot, left_yaw = self._foot(t, +1)
        right_foot, right_yaw = self._foot(t, -1)

        pelvis_h = b.pelvis_height_m
        lean = 0.0
        sway = 0.0
        if m.motion == "squat":
            depth = 0.5 * (1.0 - math.cos(w * tm)) * 0.2 * b.height_m / 1.75
            pelvis_h -= e * depth
            lean = e * 0.6 * depth
        if self._gait():
            # The pelvis sits over the feet; it sways towards the stance foot.
            mid = 0.5 * (left_foot[:2] + right_foot[:2])
            x, y = 0.5 * (x + mid[0]), 0.5 * (y + mid[1])
            sway = 0.02 * e * math.sin(w * tm if m.motion == "step" else
                                       2 * math.pi * tm / self.STEP_PERIOD_S)
        # Scalar arithmetic: this runs for every message of a 120 Hz stream.
        c, si = math.cos(yaw), math.sin(yaw)
        px, py, pz = x - si * sway, y + c * sway, pelvis_h

        def world(fx: float, fy: float, fz: float) -> tuple[float, float, float]:
            """A point given in the heading frame at the pelvis, in the world."""
            return px + c * fx - si * fy, py + si * fx + c * fy, pz + fz

        up_x, up_z = math.sin(lean), math.cos(lean)
        chest = world(0.10 + up_x * 0.19 * b.height_m, 0.0, up_z * 0.19 * b.height_m)
        head = world(0.08 + up_x * 0.40 * b.height_m, 0.0, up_z * 0.40 * b.height_m)
        shoulder_z = b.shoulder_height_m - b.pelvis_height_m
        hands = []
        for side in (+1, -1):
            ox, oy, oz = b.arm_length_m, 0.0, 0.0
            if m.motion == "reciprocate" and side < 0:
                oz += e * m.amplitude_m * math.sin(w * tm)
            elif m.motion == "reach":
                f0, f1 = (0.23, 0.31) if side > 0 else (0.27, 0.19)
                ox += e * -0.12 * (1 - math.cos(2 * math.pi * f0 * tm))
                oy += e * side * 0.08 * math.sin(2 * math.pi * f1 * tm)
                oz += e * 0.10 * math.sin(2 * math.pi * f0 * tm + side)
            hands.append(world(up_x * shoulder_z + ox, side * b.shoulder_half_width_m + oy,
                               up_z * shoulder_z + oz))

        positions = np.array([(px, py, pz), chest, hands[0], hands[1], left_foot, right_foot,
                              head])
        hw, hz = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        lw, ly = math.cos(0.5 * lean), math.sin(0.5 * lean)
        heading = (hw, 0.0, 0.0, hz)
        torso = (hw * lw, -hz * ly, hw * ly, hz * lw)  # heading * rotation about y by lean
        quats = np.array([heading, torso, heading, heading,
                          (math.cos(0.5 * left_yaw), 0.0, 0.0, math.sin(0.5 * left_yaw)),
                          (math.cos(0.5 * right_yaw), 0.0, 0.0, math.sin(0.5 * right_yaw)),
                          torso])
        return positions, quats

    def tracker_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """What trackers report: positions (7, 3) [m], quats (7, 4) with the mountings applied."""
        positions, quats = self.body_poses(t)
        return positions, quat_mul(quats, self.body.mounts)

    def link_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The six tracked links only: positions (6, 3), quats (6, 4)."""
        positions, quats = self.tracker_poses(t)
        return positions[:6], quats[:6]


class SwitchableOperator:
    """A synthetic operator whose motion can change while it streams.

    The new motion starts from its calibration pose at the switch time; the poses blend from the
    old motion over `blend_s` so the robot never sees a jump.

    Args:
        operator: The starting operator.
        blend_s: Blend duration in [s].
    """

    def __init__(self, operator: SyntheticOperator, blend_s: float = 1.0):
        self.body = operator.body
        # (current operator, its start time, (previous operator, its start) or None, switch time)
        self._state: tuple = (operator, 0.0, None, -np.inf)
        self.blend_s = blend_s
        self._last_t = 0.0

    @property
    def motion(self) -> MotionCfg:
        return self._state[0].motion

    def switch(self, motion: MotionCfg, at_s: float | None = None) -> None:
        """Start `motion` at stream time `at_s` (default: the last time poses were asked for)."""
        at = self._last_t if at_s is None else at_s
        # One assignment, so a publisher thread asking for poses meanwhile sees the old motion or
        # the new one, never a mix of the two.
        self._state = (SyntheticOperator(self.body, motion), at, (self._state[0], self._state[1]),
                       at)

    def tracker_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        current, start_s, previous, switch_s = self._state
        self._last_t = max(self._last_t, t)
        positions, quats = current.tracker_poses(max(t - start_s, 0.0))
        w = (t - switch_s) / self.blend_s if self.blend_s > 0 else 1.0
        if previous is None or w >= 1.0:
            return positions, quats
        old, old_start = previous
        old_positions, old_quats = old.tracker_poses(t - old_start)
        w = _smoothstep(w)
        # Normalised linear blend of quaternions on the same hemisphere (close to slerp here).
        sign = np.sign(np.sum(old_quats * quats, axis=-1, keepdims=True))
        blended = (1 - w) * old_quats * np.where(sign == 0, 1, sign) + w * quats
        blended /= np.linalg.norm(blended, axis=-1, keepdims=True)
        return (1 - w) * old_positions + w * positions, blended

    def link_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        positions, quats = self.tracker_poses(t)
        return positions[:6], quats[:6]
