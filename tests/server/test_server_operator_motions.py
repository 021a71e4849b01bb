"""Operators that long evaluations stream: the synthetic `pace` (a brisk walker going back and
forth in a capture volume) and a real clip played back and forth (`ClipOperator(ping_pong=True)`).

The expected values are computed from the motion's own parameters, independently of the code:
a leg whose speed rises and falls as (1 - cos) to a peak v covers its length L in 2 L / v, at
speed v in its middle; a clip played back and forth shows, d frames past its end, the frame d
before its end.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.quaternion import yaw_of
from server.bench.floor_bench import ClipOperator
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator


def _pelvis(operator: SyntheticOperator, t: float) -> tuple[np.ndarray, float]:
    positions, quats = operator.body_poses(t)  # without the trackers' mountings
    return positions[0], float(yaw_of(quats[0]))


def test_pace_walks_its_legs_at_its_peak_speed_and_turns_back_at_each_end():
    cfg = MotionCfg(motion="pace", pace_speed_mps=1.4, pace_length_m=3.0, pace_turn_s=2.0,
                    start_xy=(0.5, -1.0), start_yaw=0.0)
    operator = SyntheticOperator(motion=cfg)
    walk_s = 2.0 * cfg.pace_length_m / cfg.pace_speed_mps
    # The path's moving time runs half the blend behind the clock (a ramped-in start).
    start = cfg.calibration_s + cfg.blend_s / 2.0
    start_x = _pelvis(operator, cfg.calibration_s)[0][0]
    # Mid-leg: the distance over one gait cycle (1 s; the stepping pelvis sways within it),
    # the integral of (v / 2)(1 - cos(2 pi tau / T)) over T/2 -+ 0.5 s.
    window = 0.5 + walk_s / (2.0 * math.pi) * math.sin(math.pi / walk_s)
    mid = start + walk_s / 2.0
    (a, _), (b, yaw) = _pelvis(operator, mid - 0.5), _pelvis(operator, mid + 0.5)
    assert np.linalg.norm(b[:2] - a[:2]) == pytest.approx(
        cfg.pace_speed_mps * window, rel=0.1)
    assert abs(yaw) < 0.05
    # At the far end, after the turn: a leg length away, facing back.
    end, yaw = _pelvis(operator, start + walk_s + cfg.pace_turn_s + 0.2)
    assert end[0] - start_x == pytest.approx(cfg.pace_length_m, abs=0.15)
    assert abs(abs(yaw) - math.pi) < 0.05
    # Mid-way back: walking towards the start at the same peak speed.
    mid_back = start + 1.5 * walk_s + cfg.pace_turn_s
    (a, _), (b, _) = _pelvis(operator, mid_back - 0.5), _pelvis(operator, mid_back + 0.5)
    assert (b[0] - a[0]) == pytest.approx(-cfg.pace_speed_mps * window, rel=0.1)
    # After both turns: back at the start, facing the way it started.
    home, yaw = _pelvis(operator, start + 2.0 * (walk_s + cfg.pace_turn_s) + 0.2)
    assert home[0] == pytest.approx(start_x, abs=0.15) and abs(home[1] - (-1.0)) < 0.1
    assert abs(yaw) < 0.05


def test_pace_parameters_out_of_range_are_refused():
    with pytest.raises(ValueError, match="pace_speed_mps"):
        MotionCfg(motion="pace", pace_speed_mps=0.0)
    with pytest.raises(ValueError, match="pace_length_m"):
        MotionCfg(motion="pace", pace_length_m=100.0)


def _clip_file(tmp_path, frames: int = 31):
    """An OMOMO-layout clip (positions at columns 162:318, xyzw quaternions at 383:591) whose
    bodies move 1 cm a frame along x: frame k is told apart by its x."""
    torch = pytest.importorskip("torch")
    data = np.zeros((frames, 600), np.float32)
    positions = np.zeros((frames, 52, 3))
    positions[:, :, 0] = 0.01 * np.arange(frames)[:, None]
    positions[:, :, 1] = np.linspace(-0.3, 0.3, 52)[None, :]  # hips and shoulders apart
    positions[:, :, 2] = 1.0
    data[:, 162:318] = positions.reshape(frames, -1)
    quats = np.zeros((frames, 52, 4))
    quats[..., 3] = 1.0  # xyzw identity
    data[:, 383:591] = quats.reshape(frames, -1)
    path = tmp_path / "clip.pt"
    torch.save(torch.from_numpy(data), path)
    return path


def test_a_clip_played_back_and_forth_mirrors_at_its_ends_and_otherwise_holds(tmp_path):
    path = _clip_file(tmp_path)
    held, mirrored = ClipOperator(path), ClipOperator(path, ping_pong=True)
    frames, fps = 31, 30.0
    clip_start = held.duration_s - (frames - 1) / fps  # after the hold and the move in
    for d in (3, 10, 29):  # d frames past the last one
        t = clip_start + (frames - 1 + d) / fps
        x_held = held.tracker_poses(t)[0][0, 0]
        x_mirrored = mirrored.tracker_poses(t)[0][0, 0]
        assert x_held == pytest.approx(0.01 * (frames - 1), abs=1e-6)
        assert x_mirrored == pytest.approx(0.01 * (frames - 1 - d), abs=1e-6)
    # Back at its first frame after two lengths, it plays forwards again.
    t = clip_start + (2 * (frames - 1) + 5) / fps
    assert mirrored.tracker_poses(t)[0][0, 0] == pytest.approx(0.01 * 5, abs=1e-6)
    # Within the clip both play it as it is.
    t = clip_start + 7.5 / fps
    assert held.tracker_poses(t)[0][0, 0] == pytest.approx(0.075, abs=1e-6)
    assert mirrored.tracker_poses(t)[0][0, 0] == pytest.approx(0.075, abs=1e-6)
