"""Training variants of a real clip (policies/training/clip_variants.py).

The clip is a hand-made OMOMO-layout file: a person standing with hips, shoulders and arms where
a person's are, who walks off diagonally while turning and raises the left hand, so left and
right differ. The expected values come from elsewhere than the variant's code: the mirror is
checked through the server's mapping (mapping a mirrored person must give the mirrored robot
targets, the G1 being left-right symmetric), the rotations through their matrices, time and
size through the clip played as it is.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from controller.calibration import calibrate  # noqa: E402
from controller.mapping import map_reference  # noqa: E402
from controller.quaternion import (  # noqa: E402
    quat_from_yaw,
    quat_mul,
    quat_to_matrix,
    quat_to_xyzw,
)
from policies.training.clip_variants import ClipVariant, VariantDraw, draw_variant  # noqa: E402
from policies.training.config import quick_cfg  # noqa: E402
from policies.training.motions import MotionSource  # noqa: E402
from server.bench.floor_bench import ClipOperator  # noqa: E402
from sim.calibration_pose import robot_calibration_pose  # noqa: E402

_BODIES = {  # OMOMO body index: position of a 1.7 m person standing at the origin, facing +x
    0: (0.0, 0.0, 0.95), 1: (0.0, 0.09, 0.90), 3: (0.0, 0.10, 0.08), 5: (0.0, -0.09, 0.90),
    7: (0.0, -0.10, 0.08), 11: (0.0, 0.0, 1.30), 15: (0.0, 0.18, 1.42), 16: (0.0, 0.20, 1.14),
    17: (0.0, 0.21, 0.88), 34: (0.0, -0.18, 1.42), 35: (0.0, -0.20, 1.14),
    36: (0.0, -0.21, 0.88)}


def _clip_file(tmp_path, frames: int = 61):
    """Two seconds at 30 fps of the person walking off at (0.4, 0.2) m/s, turning at 0.5 rad/s,
    the left wrist rising by 0.3 m and twisting."""
    data = np.zeros((frames, 600), np.float32)
    t = np.arange(frames) / 30.0
    positions = np.zeros((frames, 52, 3))
    quats = np.zeros((frames, 52, 4))
    for k in range(frames):
        yaw = quat_from_yaw(0.5 * t[k])
        rotation = quat_to_matrix(yaw)
        for body, p in _BODIES.items():
            positions[k, body] = rotation @ np.array(p) + [0.4 * t[k], 0.2 * t[k], 0.0]
        positions[k, 17, 2] += 0.15 * t[k]
        quats[k, :] = quat_to_xyzw(yaw)
        twist = np.array([np.cos(0.3 * t[k]), np.sin(0.3 * t[k]), 0.0, 0.0])  # about x
        quats[k, 17] = quat_to_xyzw(quat_mul(yaw, twist))
    data[:, 162:318] = positions.reshape(frames, -1)
    data[:, 383:591] = quats.reshape(frames, -1)
    path = tmp_path / "clip.pt"
    torch.save(torch.from_numpy(data), path)
    return path


def _mapped(operator, t: float):
    """The robot targets the server's mapping makes of `operator` at `t`, calibrated on its
    pose at 1 s (as the loop does), in the calibration frame."""
    calibration = calibrate(*operator.tracker_poses(1.0), robot_calibration_pose())
    return map_reference(calibration, *operator.tracker_poses(t))


def test_a_mirrored_clip_maps_to_the_mirrored_robot_motion(tmp_path):
    clip = ClipOperator(_clip_file(tmp_path))
    mirrored = ClipVariant(clip, VariantDraw(mirror=True))
    swap = [0, 1, 3, 2, 5, 4]
    for t in (1.0, 4.0, 5.2, 6.4):
        p, q = _mapped(clip, t)
        pm, qm = _mapped(mirrored, t)
        np.testing.assert_allclose(pm[swap], p * [1.0, -1.0, 1.0], atol=2e-3)
        r, rm = quat_to_matrix(q), quat_to_matrix(qm[swap])
        reflect = np.diag([1.0, -1.0, 1.0])
        np.testing.assert_allclose(rm, reflect @ r @ reflect, atol=2e-3)
    # It is a different motion: the raised hand is now the right one.
    p, _ = _mapped(clip, 6.4)
    pm, _ = _mapped(mirrored, 6.4)
    assert pm[3, 2] == pytest.approx(p[2, 2], abs=2e-3)
    assert abs(pm[3, 2] - p[3, 2]) > 0.1


def test_a_turned_scaled_faster_variant_is_the_clip_at_its_own_time_rotated_and_scaled(
        tmp_path):
    clip = ClipOperator(_clip_file(tmp_path))
    draw = VariantDraw(time_scale=1.25, scale=1.1, yaw_rad=0.7)
    variant = ClipVariant(clip, draw)
    start = clip.motion_start_s
    turn = quat_to_matrix(quat_from_yaw(0.7))
    for t in (0.5, start - 0.1, start + 0.4, start + 1.2):
        clip_t = t if t < start else start + 1.25 * (t - start)
        p, q = clip.tracker_poses(clip_t)
        pv, qv = variant.tracker_poses(t)
        np.testing.assert_allclose(pv, 1.1 * p @ turn.T, atol=1e-9)
        np.testing.assert_allclose(quat_to_matrix(qv), turn @ quat_to_matrix(q), atol=1e-9)
    assert variant.duration_s == pytest.approx(start + (clip.duration_s - start) / 1.25)


def test_a_later_start_holds_the_calibration_pose_then_blends_into_the_later_frame(tmp_path):
    clip = ClipOperator(_clip_file(tmp_path))
    later = ClipOperator(_clip_file(tmp_path), start_s=0.8)
    variant = ClipVariant(later, VariantDraw(start_s=0.8))
    start, hold = clip.motion_start_s, clip.hold_s
    for t in (0.5, hold - 0.01):  # the calibration pose, as the clip holds it
        np.testing.assert_allclose(variant.tracker_poses(t)[0], clip.tracker_poses(t)[0])
        np.testing.assert_allclose(variant.tracker_poses(t)[1], clip.tracker_poses(t)[1])
    for t in (start, start + 0.6):  # then the clip 0.8 s later than it plays itself
        for got, want in zip(variant.tracker_poses(t), clip.tracker_poses(t + 0.8),
                             strict=True):
            np.testing.assert_allclose(got, want, atol=1e-9)
    # The blend is continuous at both ends, positions and orientations.
    for got, want in ((variant.tracker_poses(hold + 1e-4), clip.tracker_poses(0.0)),
                      (variant.tracker_poses(start - 1e-4), clip.tracker_poses(start + 0.8))):
        np.testing.assert_allclose(got[0], want[0], atol=1e-3)
        np.testing.assert_allclose(np.abs(np.sum(got[1] * want[1], axis=-1)), 1.0, atol=1e-4)
    assert variant.duration_s == pytest.approx(clip.duration_s - 0.8)
    with pytest.raises(ValueError, match="past the clip"):
        later.start_at(clip.captured_s)
    assert later.start_s == 0.8  # refused: nothing changed
    with pytest.raises(ValueError, match="starts at"):
        ClipVariant(clip, VariantDraw(start_s=0.8))


def test_training_plays_clip_variants_for_an_episode_and_evaluation_the_clip_once(tmp_path):
    source = MotionSource("clip", "clip", _clip_file(tmp_path))
    as_captured = source.operator(None)
    assert isinstance(as_captured, ClipOperator) and not as_captured.ping_pong
    assert source.duration_s(as_captured, 15.0) == pytest.approx(as_captured.duration_s)
    draws = [source.operator(np.random.default_rng(seed)) for seed in range(40)]
    assert all(isinstance(v, ClipVariant) and v.ping_pong for v in draws)
    assert all(source.duration_s(v, 15.0) == pytest.approx(15.0) for v in draws)
    assert source.duration_s(draws[0], 1.0) == pytest.approx(draws[0].duration_s)
    mirrors = sum(v.draw.mirror for v in draws)
    assert 8 <= mirrors <= 32  # half of the time
    assert all(0.7 <= v.draw.time_scale <= 1.3 and 0.9 <= v.draw.scale <= 1.1 for v in draws)
    motion_s = as_captured.duration_s - as_captured.motion_start_s
    later = [v.draw.start_s for v in draws if v.draw.start_s > 0]
    assert 8 <= len(later) <= 32 and max(later) <= 0.5 * motion_s
    assert draw_variant(np.random.default_rng(3)) == draw_variant(np.random.default_rng(3))


def test_bad_variant_settings_are_refused():
    with pytest.raises(ValueError, match="time_scale"):
        VariantDraw(time_scale=0.0)
    with pytest.raises(ValueError, match="clip_variants"):
        quick_cfg(clip_variants=0)
