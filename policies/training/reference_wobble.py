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
Limbs (`draw_wobble(..., limbs=L)`) move the hands and feet where the synthetic operator never
puts them: each arm turns about its shoulder from the motion's own pose, down to hanging at the
side or up above the head and out to the side, the elbow bends, the hand rolls about the
forearm; each foot tracker now and then rises (a kick) up to 0.9 L m and forwards. The
DeepMimic clips (`server.operators.deepmimic`: dancing, kicking, walking with swinging arms)
do all of that; the synthetic motions hold both arms forward at shoulder height and both feet
on the floor. The expert follows the hands (its arm IK) and reads no foot target.
Otherwise positions and the hands are the motion's own; the wobble fades in after the
calibration pose (which the mapping calibrates on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.engage import minimum_jerk
from controller.quaternion import quat_conjugate, quat_from_axis_angle, quat_mul, quat_to_matrix

__all__ = ["FACING_TURN_S_PER_RAD", "LimbDraw", "WobbleDraw", "ReferenceWobble",
           "draw_limbs", "draw_wobble"]

#: Rows of a tracker frame that wobble: pelvis, torso, left foot, right foot.
WOBBLING = (0, 1, 4, 5)

#: The facing turns in over this many seconds per radian (at least `fade_s`): a minimum-jerk
#: turn whose peak rate is 1.875 / 1.25 = 1.5 rad/s, within what the held-out person turns.
FACING_TURN_S_PER_RAD = 1.25


#: An arm's lowering from the motion's own direction stays within these [rad] (+: down).
ARM_LOWER_RANGE = (-1.2, 1.5)


@dataclass(frozen=True)
class LimbDraw:
    """How the hands and feet leave the synthetic motion's own (per side: left, right).

    Attributes:
        lower_rad: (2,) mean turn of each arm about its shoulder's left axis, down from the
            motion's own direction (+ down; hanging at the side is about +1.5).
        lower_amp_rad: (2,) amplitude of that turn's oscillation; the sum stays within
            `ARM_LOWER_RANGE`.
        out_rad: (2,) mean turn of each arm about the vertical through its shoulder, outwards.
        out_amp_rad: (2,) its amplitude.
        bend: (2,) largest share of the shoulder-hand distance an elbow bend takes away, [0, 0.5].
        roll_rad: (2,) amplitude of each hand's roll about the forearm.
        frequency_hz: (2,) frequency of each arm's movement [Hz].
        phase_rad: (2, 4) phases of lowering, outward turn, bend and roll.
        lift_m: (2,) highest rise of each foot tracker [m]; it rises as max(0, sin)^4 (now and
            then, briefly, as a kick) and moves forwards by half of it.
        lift_hz: (2,) frequency of the kicks [Hz].
        lift_phase_rad: (2,) their phases.
    """

    lower_rad: tuple[float, ...] = (0.0, 0.0)
    lower_amp_rad: tuple[float, ...] = (0.0, 0.0)
    out_rad: tuple[float, ...] = (0.0, 0.0)
    out_amp_rad: tuple[float, ...] = (0.0, 0.0)
    bend: tuple[float, ...] = (0.0, 0.0)
    roll_rad: tuple[float, ...] = (0.0, 0.0)
    frequency_hz: tuple[float, ...] = (0.3, 0.3)
    phase_rad: tuple[tuple[float, ...], ...] = ((0.0,) * 4,) * 2
    lift_m: tuple[float, ...] = (0.0, 0.0)
    lift_hz: tuple[float, ...] = (0.2, 0.2)
    lift_phase_rad: tuple[float, ...] = (0.0, 0.0)

    def __post_init__(self) -> None:
        sizes = {len(v) for v in (self.lower_rad, self.lower_amp_rad, self.out_rad,
                                  self.out_amp_rad, self.bend, self.roll_rad,
                                  self.frequency_hz, self.phase_rad, self.lift_m,
                                  self.lift_hz, self.lift_phase_rad)}
        if sizes != {2} or {len(p) for p in self.phase_rad} != {4}:
            raise ValueError("limbs name two sides (left, right), each with four phases")
        low, high = ARM_LOWER_RANGE
        for k in range(2):
            if not (low <= self.lower_rad[k] - abs(self.lower_amp_rad[k])
                    and self.lower_rad[k] + abs(self.lower_amp_rad[k]) <= high):
                raise ValueError(f"an arm's lowering must stay within {ARM_LOWER_RANGE} rad, "
                                 f"got {self.lower_rad[k]} ± {self.lower_amp_rad[k]}")
            if not abs(self.out_rad[k]) + abs(self.out_amp_rad[k]) <= 1.2:
                raise ValueError("an arm's outward turn must stay within 1.2 rad")
            if not 0.0 <= self.bend[k] <= 0.5 or not abs(self.roll_rad[k]) <= 1.5:
                raise ValueError("bend must be within [0, 0.5] and roll_rad within 1.5 rad")
            if not 0.0 <= self.lift_m[k] <= 1.0:
                raise ValueError(f"lift_m must be within [0, 1] m, got {self.lift_m[k]}")
        if min(*self.frequency_hz, *self.lift_hz) <= 0.0:
            raise ValueError("frequency_hz and lift_hz must be positive")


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
    limbs: How the hands and feet move off the motion's own (None: they do not).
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
    limbs: LimbDraw | None = None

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


def draw_limbs(rng: np.random.Generator, scale: float) -> LimbDraw:
    """Limbs of scale `scale` in (0, 1]: per arm a mean lowering uniform in [-0.5, 1.3] scale
    rad with an amplitude up to 0.5 scale (kept within `ARM_LOWER_RANGE`), an outward turn
    uniform in [-0.3, 0.6] scale with an amplitude up to 0.3 scale, an elbow bend up to 0.35
    scale, a roll up to 0.9 scale rad, at a frequency f of 0.1-0.6 Hz (the lowering at f, the
    outward turn, bend and roll at 0.7, 1.3 and 0.9 f); per foot, half of the time, kicks up
    to 0.9 scale m at 0.1-0.4 Hz."""
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"limbs must be within (0, 1], got {scale}")
    low, high = ARM_LOWER_RANGE
    lower = rng.uniform(-0.5, 1.3, 2) * scale
    amp = np.minimum(rng.uniform(0.0, 0.5, 2) * scale,
                     np.minimum(lower - low, high - lower))
    return LimbDraw(
        lower_rad=tuple(float(v) for v in lower), lower_amp_rad=tuple(float(v) for v in amp),
        out_rad=tuple(float(v) for v in rng.uniform(-0.3, 0.6, 2) * scale),
        out_amp_rad=tuple(float(v) for v in rng.uniform(0.0, 0.3, 2) * scale),
        bend=tuple(float(v) for v in rng.uniform(0.0, 0.35, 2) * scale),
        roll_rad=tuple(float(v) for v in rng.uniform(-0.9, 0.9, 2) * scale),
        frequency_hz=tuple(float(v) for v in rng.uniform(0.1, 0.6, 2)),
        phase_rad=tuple(tuple(float(v) for v in row)
                        for row in rng.uniform(0.0, 2.0 * math.pi, (2, 4))),
        lift_m=tuple(float(v) for v in rng.uniform(0.0, 0.9, 2) * scale
                     * (rng.random(2) < 0.5)),
        lift_hz=tuple(float(v) for v in rng.uniform(0.1, 0.4, 2)),
        lift_phase_rad=tuple(float(v) for v in rng.uniform(0.0, 2.0 * math.pi, 2)))


def draw_wobble(rng: np.random.Generator, scale: float = 1.0, twist: float = 0.0,
                swing: float = 0.0, facing: float = 0.0, limbs: float = 0.0) -> WobbleDraw:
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
    twist without a swing; with `facing` 0, those of the draw without a facing. `limbs` > 0
    (at most 1) adds `draw_limbs(rng, limbs)`; with `limbs` 0 the draw and the generator's
    state are those of the draw without limbs."""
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
    limb_draw = draw_limbs(rng, limbs) if limbs > 0.0 else None
    if limbs < 0.0:
        raise ValueError(f"limbs must be within [0, 1], got {limbs}")
    return WobbleDraw(
        roll_rad=tuple(float(v) for v in roll), pitch_rad=tuple(float(v) for v in pitch),
        frequency_hz=tuple(float(v) for v in frequency),
        phase_rad=tuple((float(a), float(b)) for a, b in phase),
        bend_rad=bend, bend_hz=bend_hz, yaw_rad=tuple(float(v) for v in yaw),
        yaw_phase_rad=tuple(float(v) for v in yaw_phase), pelvis_bend_share=min(share, 1.0),
        swing_rad=swing_rad, swing_hz=swing_hz, swing_phase_rad=swing_phase,
        facing_rad=facing_rad, limbs=limb_draw)


class ReferenceWobble:
    """A synthetic operator (`tracker_poses`, `body`, `motion`) whose trunk and feet wobble.

    `tracker_poses(t)` returns positions (7, 3) [m] and quats (7, 4) (w, x, y, z) in the world
    frame; rows `WOBBLING` are turned by R_h R_w R_h^T, R_h the operator's heading (the pelvis
    segment's yaw) and R_w the yaw (about z), roll (about x) then pitch (about y) of the draw
    at `t`; the draw's limbs move the hands (rows 2, 3) about their shoulders and lift the foot
    trackers (rows 4, 5) (`limb_moves`); then every row turns by the swing and the facing about
    the vertical through the pelvis.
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
        if self.draw.limbs is not None:
            positions, quats = self._move_limbs(t, positions, quats, heading)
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

    def limb_moves(self, t: float) -> dict[str, np.ndarray]:
        """The limbs' state at `t`, faded in: per side (left, right) the arm's lowering,
        outward turn [rad], the kept share of the shoulder-hand distance, the hand's roll
        [rad] and the foot's lift [m], each (2,)."""
        d = self.draw.limbs
        assert d is not None
        fade = self._fade(t)
        w = 2.0 * math.pi * np.asarray(d.frequency_hz) * t
        phase = np.asarray(d.phase_rad)
        lower = np.asarray(d.lower_rad) + np.asarray(d.lower_amp_rad) * np.sin(w + phase[:, 0])
        out = np.asarray(d.out_rad) + np.asarray(d.out_amp_rad) * np.sin(0.7 * w + phase[:, 1])
        keep = 1.0 - np.asarray(d.bend) * 0.5 * (1.0 - np.cos(1.3 * w + phase[:, 2]))
        roll = np.asarray(d.roll_rad) * np.sin(0.9 * w + phase[:, 3])
        kick = np.maximum(0.0, np.sin(2.0 * math.pi * np.asarray(d.lift_hz) * t
                                      + np.asarray(d.lift_phase_rad))) ** 4
        return {"lower": fade * lower, "out": fade * out, "keep": 1.0 - fade * (1.0 - keep),
                "roll": fade * roll, "lift": fade * np.asarray(d.lift_m) * kick}

    def _move_limbs(self, t: float, positions: np.ndarray, quats: np.ndarray,
                    heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hands turned about their shoulders, feet lifted (`limb_moves`), in the heading
        frame: R_h Rz(±out) Ry(lower) Rx(roll) R_h^T on the hand's orientation, and on its
        offset from the shoulder (without the roll) scaled by the kept share. The shoulder is
        taken upright over the pelvis: in `squat`'s forward lean the real one sits up to ~6 cm
        ahead, and the arm turns about that point instead."""
        moves, body = self.limb_moves(t), self.body
        r_h = quat_to_matrix(heading)
        positions, quats = positions.copy(), quats.copy()
        for k, side in enumerate((1.0, -1.0)):
            shoulder = positions[0] + r_h @ [0.0, side * body.shoulder_half_width_m,
                                             body.shoulder_height_m - body.pelvis_height_m]
            arm = quat_mul(quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), side * moves["out"][k]),
                           quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), moves["lower"][k]))
            offset = r_h.T @ (positions[2 + k] - shoulder)
            positions[2 + k] = shoulder + r_h @ (moves["keep"][k] * quat_to_matrix(arm) @ offset)
            turn = quat_mul(arm, quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), moves["roll"][k]))
            quats[2 + k] = quat_mul(quat_mul(quat_mul(heading, turn), quat_conjugate(heading)),
                                    quats[2 + k])
            positions[4 + k] += moves["lift"][k] * (r_h @ [0.5, 0.0, 1.0])
        return positions, quats
