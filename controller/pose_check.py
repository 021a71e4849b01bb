"""The calibration frame and the plausibility checks run on a human calibration sample.

The checks use positions only, with generous tolerances: how the trackers are mounted (and so
what their orientations mean) is unknown, while the calibration pose (upright, feet under the
hips, both arms straight forward at shoulder height) fixes where the tracked points must roughly
be. Every message says what the operator should do.
"""

from __future__ import annotations

import numpy as np

from controller.errors import CalibrationError
from controller.links import LEFT_FOOT, LEFT_HAND, LINK_NAMES, PELVIS, RIGHT_FOOT, RIGHT_HAND

__all__ = ["calibration_frame", "check_calibration_pose", "check_stillness", "finite_problems",
           "mean_sample"]

# Plausible pelvis tracker heights [m], adults with the tracker on the hips or the belt.
PELVIS_HEIGHT_RANGE = (0.6, 1.3)
# Shoulder height over pelvis tracker height: ~0.82 H over 0.53-0.60 H (Drillis & Contini).
SHOULDER_OVER_PELVIS = 1.45
# Allowed hand height error around that estimate, as fractions of the pelvis height.
HAND_BELOW_TOLERANCE = 0.2
HAND_ABOVE_TOLERANCE = 0.3
# [m]; a real person holds this easily, and 5 cm over a 0.4 m hand spread tilts the operator's
# measured shoulder line (and so the arm mapping) by 7 degrees.
MAX_HAND_HEIGHT_DIFFERENCE = 0.05
MIN_HAND_FORWARD = 0.25  # [m] in front of the pelvis, arms straight forward
HAND_SPREAD_RANGE = (0.1, 0.9)  # [m] lateral distance between the hands
MAX_ARM_LENGTH_DIFFERENCE = 0.25  # relative to the longer arm
MAX_FOOT_HEIGHT = 0.3  # [m]; foot trackers sit on the instep or the ankle
MIN_FOOT_HEIGHT = -0.1  # [m]
MAX_FOOT_FORWARD = 0.3  # [m] from the pelvis, either way
MAX_FOOT_LATERAL = 0.4  # [m] from the pelvis, either side
QUAT_NORM_TOLERANCE = 1e-3
STILL_WINDOW_S = 0.5  # [s] of frames the stillness check looks at
# [m]: the farthest any link may stray from its mean over the window. Standing still, a person's
# hands sway ~1 cm; a hand that is still moving into the pose covers more in half a second.
MAX_STILL_DEVIATION = 0.03
MIN_WINDOW_COVERAGE = 0.8  # of STILL_WINDOW_S, for the check to judge at all

_MIN_HEADING_DISTANCE = 1e-6  # [m]


def calibration_frame(human_positions) -> tuple[np.ndarray, float]:
    """Origin and heading of the calibration frame C.

    The origin is the floor point (z = 0) under the pelvis tracker. The heading is the horizontal
    direction from the midpoint of the feet to the midpoint of the hands: in the calibration pose
    both arms point straight forward, and both midpoints lie on the body's centre line however
    the trackers are mounted, so neither a rotated tracker nor a pelvis tracker worn off the
    centre line turns it (the paper's code takes the pelvis tracker's own yaw, right only if its
    x axis points forward; the pelvis → hands direction turned ~1.2 degrees per cm of pelvis
    offset). One hand ahead of the other or one foot ahead moves its midpoint along the heading,
    not across it.

    Args:
        human_positions: Human link positions in the world frame, shape (6, 3), in [m].

    Returns:
        The origin, shape (3,), in [m], and the heading yaw about +z in [rad].

    Raises:
        CalibrationError: If the hands' midpoint is straight above or below the feet's.
    """
    p = np.asarray(human_positions, dtype=float)
    origin = np.array([p[PELVIS, 0], p[PELVIS, 1], 0.0])
    forward = 0.5 * (p[LEFT_HAND] + p[RIGHT_HAND]) - 0.5 * (p[LEFT_FOOT] + p[RIGHT_FOOT])
    if np.hypot(forward[0], forward[1]) < _MIN_HEADING_DISTANCE:
        raise CalibrationError(
            "cannot tell which way the operator faces: the hands are straight above or below the "
            "feet; stretch both arms straight forward at shoulder height"
        )
    return origin, float(np.arctan2(forward[1], forward[0]))


def mean_sample(positions, quats) -> tuple[np.ndarray, np.ndarray]:
    """The mean pose of a window of samples: positions averaged, each link's quaternions averaged
    after aligning their signs with the newest (q and −q are one rotation) and renormalised, a
    close approximation of the rotation mean for the small spread of a held pose.

    Args:
        positions: Shape (T, 6, 3), in [m].
        quats: Shape (T, 6, 4), (w, x, y, z).

    Returns:
        Positions (6, 3) and unit quaternions (6, 4).
    """
    p = np.asarray(positions, dtype=float)
    q = np.asarray(quats, dtype=float)
    signs = np.where(np.sum(q * q[-1:], axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    mean_q = (signs * q).mean(axis=0)
    norms = np.linalg.norm(mean_q, axis=-1, keepdims=True)
    return p.mean(axis=0), mean_q / np.where(norms > 0, norms, 1.0)


def check_stillness(times_s, positions, window_s: float = STILL_WINDOW_S) -> list[str]:
    """Problems with the operator's stillness over the last `window_s`; empty when still.

    Args:
        times_s: Arrival times of the samples, shape (T,), increasing, in [s] (any clock).
        positions: Link positions of the samples, shape (T, 6, 3), in [m].
        window_s: The span judged, ending at the newest sample [s]; 0 judges nothing.

    Returns:
        One sentence per problem: too short a history to judge, or the links that moved more than
        MAX_STILL_DEVIATION from their mean, by how much.
    """
    t = np.asarray(times_s, dtype=float)
    p = np.asarray(positions, dtype=float)
    if t.size == 0:
        return ["no frames yet: is the streamer running?"]
    if window_s <= 0.0:
        return []  # one frame judged: nothing to say about stillness
    inside = t >= t[-1] - window_s
    t, p = t[inside], p[inside]
    if t.size < 3 or t[-1] - t[0] < MIN_WINDOW_COVERAGE * window_s:
        return [f"hold the pose still for {window_s:g} s (only {t[-1] - t[0]:.2f} s of frames "
                "so far)"]
    deviation = np.linalg.norm(p - p.mean(axis=0), axis=-1).max(axis=0)  # (6,)
    moving = [f"{LINK_NAMES[i].replace('_', ' ')} {100 * deviation[i]:.1f} cm"
              for i in np.argsort(-deviation) if deviation[i] > MAX_STILL_DEVIATION]
    if not moving:
        return []
    return [f"hold still: in the last {window_s:g} s the " + ", ".join(moving) + " moved (at "
            f"most {100 * MAX_STILL_DEVIATION:g} cm allowed)"]


def finite_problems(p: np.ndarray, q: np.ndarray) -> list[str]:
    """One problem naming every link whose position or orientation is not finite, or none."""
    bad = [
        f"{name} {kind}"
        for i, name in enumerate(LINK_NAMES)
        for kind, arr in (("position", p[i]), ("orientation", q[i]))
        if not np.all(np.isfinite(arr))
    ]
    if not bad:
        return []
    return [
        "input contains NaN or infinite values (" + ", ".join(bad) + "): check that every "
        "tracker is visible and streaming"
    ]


def check_calibration_pose(human_positions, human_quats) -> list[str]:
    """List the problems with a human calibration sample; empty when it is usable.

    Args:
        human_positions: Link positions in the world frame (Z up, floor at z = 0), shape (6, 3),
            in [m], link order of ``LINK_NAMES``.
        human_quats: Link orientations (w, x, y, z), shape (6, 4).

    Returns:
        One sentence per problem, each saying what to fix.
    """
    p = np.asarray(human_positions, dtype=float)
    q = np.asarray(human_quats, dtype=float)
    if p.shape != (6, 3) or q.shape != (6, 4):
        return [
            f"expected positions of shape (6, 3) and quaternions of shape (6, 4) in the order "
            f"{', '.join(LINK_NAMES)}; got {p.shape} and {q.shape}"
        ]
    problems = finite_problems(p, q)
    if problems:
        return problems

    norms = np.linalg.norm(q, axis=-1)
    for name, norm in zip(LINK_NAMES, norms, strict=True):
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            problems.append(
                f"{name} quaternion has norm {norm:.3f}, not 1: check the quaternion order "
                "(w, x, y, z) and that the source sends unit quaternions"
            )

    z_p = p[PELVIS, 2]
    lo, hi = PELVIS_HEIGHT_RANGE
    pelvis_ok = lo <= z_p <= hi
    if not pelvis_ok:
        problems.append(
            f"pelvis height {z_p:.2f} m is implausible (expected {lo:g}-{hi:g} m): is the pelvis "
            "tracker assigned to the right body, and is the floor at z = 0?"
        )

    # Express the points in the calibration frame: x forward, y left, origin under the pelvis.
    try:
        origin, yaw = calibration_frame(p)
    except CalibrationError:
        origin, yaw = np.array([p[PELVIS, 0], p[PELVIS, 1], 0.0]), 0.0
    c, s = np.cos(yaw), np.sin(yaw)
    local = (p - origin) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rel = local - local[PELVIS] * np.array([1.0, 1.0, 0.0])
    lh, rh, lf, rf = rel[LEFT_HAND], rel[RIGHT_HAND], rel[LEFT_FOOT], rel[RIGHT_FOOT]

    if min(lh[0], rh[0]) < MIN_HAND_FORWARD:
        problems.append(
            f"hands are not in front of the body (left {lh[0]:.2f} m, right {rh[0]:.2f} m ahead "
            f"of the pelvis, expected at least {MIN_HAND_FORWARD:g} m): stretch both arms "
            "straight forward at shoulder height"
        )
    if pelvis_ok:
        shoulder_z = SHOULDER_OVER_PELVIS * z_p
        for side, hand in (("left", lh), ("right", rh)):
            if hand[2] < shoulder_z - HAND_BELOW_TOLERANCE * z_p:
                problems.append(
                    f"{side} hand is {shoulder_z - hand[2]:.2f} m below shoulder height (about "
                    f"{shoulder_z:.2f} m, estimated from the pelvis height): raise both arms "
                    "straight forward to shoulder height"
                )
            elif hand[2] > shoulder_z + HAND_ABOVE_TOLERANCE * z_p:
                problems.append(
                    f"{side} hand is {hand[2] - shoulder_z:.2f} m above shoulder height (about "
                    f"{shoulder_z:.2f} m, estimated from the pelvis height): lower both arms "
                    "straight forward to shoulder height"
                )
    if abs(lh[2] - rh[2]) > MAX_HAND_HEIGHT_DIFFERENCE:
        low, high = ("right", "left") if rh[2] < lh[2] else ("left", "right")
        problems.append(
            f"{low} hand {100 * abs(lh[2] - rh[2]):.1f} cm lower than the {high}: raise it, "
            f"both arms level at shoulder height (at most {100 * MAX_HAND_HEIGHT_DIFFERENCE:g} cm "
            "apart)"
        )
    if lh[0] > 0.0 and rh[0] > 0.0:
        difference = abs(lh[0] - rh[0]) / max(lh[0], rh[0])
        if difference > MAX_ARM_LENGTH_DIFFERENCE:
            problems.append(
                f"the two arm lengths differ by {100 * difference:.0f}% (left {lh[0]:.2f} m, "
                f"right {rh[0]:.2f} m): stretch both arms fully and equally straight forward"
            )
    spread = lh[1] - rh[1]
    if spread < 0.0:
        problems.append(
            "left hand is to the right of the right hand: are the hand trackers swapped?"
        )
    elif not HAND_SPREAD_RANGE[0] <= spread <= HAND_SPREAD_RANGE[1]:
        problems.append(
            f"hands are {spread:.2f} m apart: hold them about shoulder width apart "
            f"({HAND_SPREAD_RANGE[0]:g}-{HAND_SPREAD_RANGE[1]:g} m), arms parallel"
        )

    for side, foot in (("left", lf), ("right", rf)):
        if foot[2] > MAX_FOOT_HEIGHT:
            problems.append(
                f"{side} foot is {foot[2]:.2f} m above the floor: stand on both feet (is the "
                f"{side} foot tracker assigned to the right body?)"
            )
        elif foot[2] < MIN_FOOT_HEIGHT:
            problems.append(
                f"{side} foot is {-foot[2]:.2f} m below the floor: check the capture system's "
                "floor calibration (the floor must be z = 0)"
            )
    far = [
        f"{side} foot {foot[0]:+.2f} m forward, {foot[1]:+.2f} m left"
        for side, foot in (("left", lf), ("right", rf))
        if abs(foot[0]) > MAX_FOOT_FORWARD or abs(foot[1]) > MAX_FOOT_LATERAL
    ]
    if far:
        problems.append(
            "feet are not under the hips (" + "; ".join(far) + " of the pelvis): stand upright "
            "with the feet under the hips"
        )
    if lf[1] < rf[1]:
        problems.append(
            "left foot is to the right of the right foot: are the foot trackers swapped?"
        )
    return problems
