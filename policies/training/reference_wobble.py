"""Roll and pitch a person has and the synthetic operator lacks: the reference's trunk and feet.

The synthetic operator's pelvis, torso and feet only ever turn about the vertical; a person's
feet pitch heel to toe with every step and roll on uneven weight, the pelvis and chest sway.
The `loco-ik` expert reads none of that (the locomotion net steps by its own clock, the IK
follows the hands), so its labels do not depend on it; a student that has only seen it
constant reads a new person's as a large, meaningful input. `ReferenceWobble` rotates those
four links of a synthetic operator by smooth, independent roll and pitch oscillations about
the operator's heading axes, so the student learns that they carry nothing. A draw with a
twist (`draw_wobble(..., twist=T)`) also turns them about the vertical, each on its own (a
person's feet point out and turn ahead of the hips, the chest turns against them), leans the
torso sideways further and lets the pelvis take a larger share of a bend: the held-out clip's
feet turn up to 0.87 rad from the pelvis, its torso leans 0.53 rad, its pelvis pitches 0.78 rad.
A swing (`draw_wobble(..., swing=A)`) turns the whole operator back and forth about the
vertical through its pelvis, up to A rad at 0.1-0.35 Hz: the held-out clip's person swings their
heading over 2.4 rad at up to 1.9 rad/s carrying the box, the synthetic motions turn one way.
A facing (`draw_wobble(..., facing=F)`) turns the whole operator, after calibration, to a
constant angle of up to F rad from the way it moves, so that a walk becomes a walk backwards or
sideways: the held-out clip's person steps backwards with the box, and the synthetic motions
only ever walk forwards (`pace` turns round at each end).
Otherwise positions and the hands are the motion's own; the wobble fades in after the
calibration pose (which the mapping calibrates on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.engage import minimum_jerk
from controller.quaternion import quat_conjugate, quat_from_axis_angle, quat_mul, quat_to_matrix

__all__ = ["FACING_TURN_S_PER_RAD", "WobbleDraw", "ReferenceWobble", "draw_wobble"]

#: Rows of a tracker frame that wobble: pelvis, torso, left foot, right foot.
WOBBLING = (0, 1, 4, 5)

#: The facing turns in over this many seconds per radian (at least `fade_s`): a minimum-jerk
#: turn whose peak rate is 1.875 / 1.25 = 1.5 rad/s, within what the held-out person turns.
FACING_TURN_S_PER_RAD = 1.25


@dataclass(frozen=True)
class WobbleDraw:
    """Attributes:
    roll_rad: (4,) amplitude of each wobbling link's roll about the heading's forward axis.
    pitch_rad: (4,) amplitude of its pitch about the heading's left axis.
    frequency_hz: (4,) frequency of each link's oscillation [Hz].
    phase_rad: (4, 2) phases of roll and pitch.
    bend_rad: How far the torso bends forward at most, on top (a person reaching down to a box:
        the held-out clip's torso pitches tens of training deviations out); the pelvis bends
        `pelvis_bend_share` as far. It rises and falls as (1 - cos) / 2 at `bend_hz`.
    bend_hz: Frequency of the bend [Hz].
    fade_s: Time to fade the wobble in after the calibration hold and blend [s].
    yaw_rad: (4,) amplitude of each link's turn about the vertical, at its `frequency_hz`.
    yaw_phase_rad: (4,) phases of the turns.
    pelvis_bend_share: The pelvis's bend as a fraction of the torso's, in [0, 1].
    swing_rad: Amplitude of the whole operator's turn about the vertical through its pelvis:
        every tracker, hands included, turns by swing_rad sin(2π swing_hz t + swing_phase_rad).
    swing_hz: Frequency of the swing [Hz].
    swing_phase_rad: Its phase.
    facing_rad: A constant turn of the whole operator about the vertical through its pelvis,
        on top of the swing, reached after the calibration hold over
        max(fade_s, FACING_TURN_S_PER_RAD |facing_rad|) seconds; within [-π, π].
    """

    roll_rad: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    pitch_rad: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    frequency_hz: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    phase_rad: tuple[tuple[float, float], ...] = ((0.0, 0.0),) * 4
    bend_rad: float = 0.0
    bend_hz: float = 0.2
    fade_s: float = 1.0
    yaw_rad: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    yaw_phase_rad: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    pelvis_bend_share: float = 1.0 / 3.0
    swing_rad: float = 0.0
    swing_hz: float = 0.2
    swing_phase_rad: float = 0.0
    facing_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (len(self.roll_rad) == len(self.pitch_rad) == len(self.frequency_hz)
                == len(self.phase_rad) == len(self.yaw_rad) == len(self.yaw_phase_rad)
                == len(WOBBLING)):
            raise ValueError(f"a wobble names {len(WOBBLING)} links: pelvis, torso, feet")
        if not 0.0 <= self.pelvis_bend_share <= 1.0:
            raise ValueError(f"pelvis_bend_share must be within [0, 1], got "
                             f"{self.pelvis_bend_share}")
        if not 0.0 <= self.swing_rad <= 1.6 or self.swing_hz <= 0.0:
            raise ValueError(f"swing_rad must be within [0, 1.6] rad and swing_hz positive, got "
                             f"{self.swing_rad}, {self.swing_hz}")
        if not abs(self.facing_rad) <= math.pi:
            raise ValueError(f"facing_rad must be within [-pi, pi], got {self.facing_rad}")
        if max(map(abs, (*self.roll_rad, *self.pitch_rad, *self.yaw_rad))) > 0.8:
            raise ValueError("wobble amplitudes must be within 0.8 rad")
        if not 0.0 <= self.bend_rad <= 1.2:
            raise ValueError(f"bend_rad must be within [0, 1.2] rad, got {self.bend_rad}")
        if min(self.frequency_hz) <= 0.0 or self.fade_s <= 0.0 or self.bend_hz <= 0.0:
            raise ValueError("frequency_hz, bend_hz and fade_s must be positive")


def draw_wobble(rng: np.random.Generator, scale: float = 1.0, twist: float = 0.0,
                swing: float = 0.0, facing: float = 0.0) -> WobbleDraw:
    """A wobble: trunk (pelvis, torso) roll and pitch up to 0.12 rad, feet up to 0.2 rad roll and
    0.5 rad pitch, each amplitude uniform from zero, at 0.3-2 Hz; half of the time a bend of the
    torso up to 0.7 rad at 0.1-0.4 Hz; `scale` multiplies the amplitudes.

    `twist` > 0 adds, each amplitude uniform from zero and multiplied by `twist`: turns about
    the vertical up to 0.1 rad (pelvis), 0.2 rad (torso), 0.35 rad (each foot); a sideways
    lean of the torso up to 0.25 rad more; a pelvis share of the bend from 1/3 up to
    1/3 + 0.25 `twist`. `swing` > 0 adds a swing of the whole operator, its amplitude uniform
    up to `swing` [rad], at 0.1-0.35 Hz. `facing` > 0 [rad, at most π] turns the operator to a
    constant angle uniform in [-facing, facing]. With `twist`, `swing` and `facing` 0 the draw
    and the generator's state are those of a wobble without them; with `swing` 0, those of a
    twist without a swing; with `facing` 0, those of the draw without a facing."""
    trunk, feet_roll, feet_pitch = 0.12 * scale, 0.2 * scale, 0.5 * scale
    bend = float(rng.uniform(0.0, 0.7 * scale)) if rng.random() < 0.5 else 0.0
    roll = rng.uniform(0, 1, 4) * [trunk, trunk, feet_roll, feet_roll]
    pitch = rng.uniform(0, 1, 4) * [trunk, trunk, feet_pitch, feet_pitch]
    frequency = rng.uniform(0.3, 2.0, 4)
    phase = rng.uniform(0, 2 * math.pi, (4, 2))
    bend_hz = float(rng.uniform(0.1, 0.4))
    yaw, yaw_phase, share = np.zeros(4), np.zeros(4), 1.0 / 3.0
    if twist > 0.0:
        yaw = rng.uniform(0, 1, 4) * np.array([0.1, 0.2, 0.35, 0.35]) * twist
        yaw_phase = rng.uniform(0, 2 * math.pi, 4)
        roll[1] += float(rng.uniform(0.0, 0.25 * twist))
        share = float(rng.uniform(1.0 / 3.0, 1.0 / 3.0 + 0.25 * twist))
    swing_rad, swing_hz, swing_phase = 0.0, 0.2, 0.0
    if swing > 0.0:
        swing_rad = float(rng.uniform(0.0, swing))
        swing_hz = float(rng.uniform(0.1, 0.35))
        swing_phase = float(rng.uniform(0.0, 2.0 * math.pi))
    if not 0.0 <= facing <= math.pi:
        raise ValueError(f"facing must be within [0, pi] rad, got {facing}")
    facing_rad = float(rng.uniform(-facing, facing)) if facing > 0.0 else 0.0
    return WobbleDraw(
        roll_rad=tuple(float(v) for v in roll), pitch_rad=tuple(float(v) for v in pitch),
        frequency_hz=tuple(float(v) for v in frequency),
        phase_rad=tuple((float(a), float(b)) for a, b in phase),
        bend_rad=bend, bend_hz=bend_hz, yaw_rad=tuple(float(v) for v in yaw),
        yaw_phase_rad=tuple(float(v) for v in yaw_phase), pelvis_bend_share=min(share, 1.0),
        swing_rad=swing_rad, swing_hz=swing_hz, swing_phase_rad=swing_phase,
        facing_rad=facing_rad)


class ReferenceWobble:
    """A synthetic operator (`tracker_poses`, `body`, `motion`) whose trunk and feet wobble.

    `tracker_poses(t)` returns positions (7, 3) [m] and quats (7, 4) (w, x, y, z) in the world
    frame; rows `WOBBLING` are turned by R_h R_w R_h^T, R_h the operator's heading (the pelvis
    segment's yaw) and R_w the yaw (about z), roll (about x) then pitch (about y) of the draw
    at `t`; then every row turns by the swing and the facing about the vertical through the
    pelvis.
    """

    def __init__(self, operator, draw: WobbleDraw) -> None:
        self.operator, self.draw = operator, draw
        self.body, self.motion = operator.body, operator.motion

    def angles(self, t: float) -> np.ndarray:
        """(4, 3) roll, pitch and yaw of the wobbling links at time `t` [rad]."""
        d = self.draw
        w = 2.0 * math.pi * np.asarray(d.frequency_hz) * t
        phases = np.column_stack([np.asarray(d.phase_rad), d.yaw_phase_rad])
        angles = np.stack([d.roll_rad, d.pitch_rad, d.yaw_rad], axis=1) * np.sin(w[:, None]
                                                                                + phases)
        bend = d.bend_rad * 0.5 * (1.0 - math.cos(2.0 * math.pi * d.bend_hz * t))
        angles[:2, 1] += (d.pelvis_bend_share * bend, bend)  # forward is +pitch about y
        return self._fade(t) * angles

    def swing(self, t: float) -> float:
        """The whole operator's turn about the vertical at time `t` [rad]: swing and facing."""
        d = self.draw
        swing = self._fade(t) * d.swing_rad * math.sin(2.0 * math.pi * d.swing_hz * t
                                                        + d.swing_phase_rad)
        turn_s = max(d.fade_s, FACING_TURN_S_PER_RAD * abs(d.facing_rad))
        return swing + self._fade(t, turn_s) * d.facing_rad

    def _fade(self, t: float, fade_s: float | None = None) -> float:
        """0 until the calibration hold and blend end, then up to 1 over `fade_s` (None: the
        draw's)."""
        m = self.motion
        length = self.draw.fade_s if fade_s is None else fade_s
        return float(minimum_jerk((t - m.calibration_s - m.blend_s) / length))

    def tracker_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        positions, segments = self.operator.body_poses(t)
        quats = quat_mul(segments, self.body.mounts)  # what the trackers report, as the operator
        heading = segments[0] * [1.0, 0.0, 0.0, 1.0]  # the pelvis segment is pure yaw
        heading /= np.linalg.norm(heading)
        angles = self.angles(t)
        roll = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), angles[:, 0])
        pitch = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), angles[:, 1])
        yaw = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), angles[:, 2])
        local = quat_mul(yaw, quat_mul(roll, pitch))
        turn = quat_mul(quat_mul(heading, local), quat_conjugate(heading))
        quats[list(WOBBLING)] = quat_mul(turn, quats[list(WOBBLING)])
        swing = self.swing(t)
        if swing != 0.0:
            swing_q = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), swing)
            pivot = positions[0] * [1.0, 1.0, 0.0]
            positions = pivot + (positions - pivot) @ quat_to_matrix(swing_q).T
            quats = quat_mul(swing_q, quats)
        return positions, quats

    def link_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        positions, quats = self.tracker_poses(t)
        return positions[:6], quats[:6]
