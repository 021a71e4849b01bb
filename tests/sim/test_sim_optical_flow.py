"""The paper's optical-flow latency estimator (issue 13, item 2) on synthetic image sequences.

A textured blob drawn with numpy moves up and down sinusoidally; the "robot" sequence is the same
motion delayed by a known number of frames (a fraction of one included), smaller, with another
texture scale and amplitude. Both go through the real Farneback flow (OpenCV), the region mean,
the projection, the standardisation and the alignment. The expected latency is the injected
shift itself: nothing is taken from the estimator's output.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.errors import DelayEstimationError, ParameterError
from controller.optical_flow_delay import (
    Region,
    estimate_video_latency,
    parse_direction,
    project_flow,
    region_mean_flow,
    standardise,
)
from server.cli.main import main
from sim.optical_flow import flow_signal
from sim.video_files import write_video

FPS = 60.0
FRAME_S = 1.0 / FPS


def blob_frames(n: int, lag_frames: float, amplitude_px: float, *, size=(48, 64),
                scale: float = 1.0, frequency_hz: float = 1.0, centre_x: float | None = None,
                axis: str = "y"):
    """`n` gray frames of a textured Gaussian blob whose centre moves as
    ``A sin(2 pi f (k - lag) / fps)``, along y (image down) or x; the texture moves with it."""
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    cx0 = w / 2 if centre_x is None else centre_x
    for k in range(n):
        offset = amplitude_px * np.sin(2 * np.pi * frequency_hz * (k - lag_frames) / FPS)
        cx, cy = (cx0, h / 2 + offset) if axis == "y" else (cx0 + offset, h / 2)
        dx, dy = (xx - cx) / scale, (yy - cy) / scale
        texture = 0.5 + 0.25 * np.sin(0.9 * dx + 0.3 * dy) + 0.25 * np.cos(0.7 * dy - 0.4 * dx)
        envelope = np.exp(-(dx**2 + dy**2) / (2 * 9.0**2))
        yield np.clip(30 + 200 * envelope * texture, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("lag_frames", [2.0, 3.4])
def test_farneback_recovers_an_injected_shift_within_a_frame(lag_frames):
    n = 181  # three periods of the 1 Hz motion
    operator = flow_signal(blob_frames(n, 0.0, 6.0), None, "up")
    robot = flow_signal(blob_frames(n, lag_frames, 3.5, scale=0.7), None, "up")
    result = estimate_video_latency(operator, robot, FPS, max_lag_s=0.25, window_s=1.0)
    expected = lag_frames * FRAME_S  # the injection
    assert result.latency_s is not None, result.reason
    assert abs(result.latency_s - expected) <= FRAME_S
    # One-second windows of the operator's 180 samples slid over the robot's up to 15 frames
    # (0.25 s) further: two fit, each its own estimate; their spread is the uncertainty.
    assert len(result.window_latencies_s) == 2
    assert all(w is not None and abs(w - expected) <= FRAME_S
               for w in result.window_latencies_s)
    assert result.uncertainty_s is not None and result.uncertainty_s < FRAME_S
    assert result.correlation > 0.9
    # Standardised: zero mean and unit standard deviation, whatever the amplitudes.
    assert abs(result.robot.mean()) < 1e-9 and abs(result.robot.std() - 1.0) < 1e-9


def test_regions_and_directions_pick_the_motion():
    """Two blobs in one frame, the right one moving sideways with a 4-frame lag behind the
    left one's vertical motion: one video, two regions, two directions (as the paper's single
    camera sees operator and robot)."""
    n, lag = 181, 4.0
    left = blob_frames(n, 0.0, 5.0, size=(48, 128), centre_x=32)
    right = blob_frames(n, lag, 5.0, size=(48, 128), centre_x=96, axis="x")
    frames = [np.maximum(a, b) for a, b in zip(left, right, strict=True)]
    operator = flow_signal(frames, Region(0, 0, 64, 48), "down", name="operator")
    robot = flow_signal(frames, Region(64, 0, 64, 48), "1,0", name="robot")
    result = estimate_video_latency(operator, robot, FPS, max_lag_s=0.25, window_s=1.0)
    assert result.latency_s is not None, result.reason
    assert abs(result.latency_s - lag * FRAME_S) <= FRAME_S
    # The vertical direction in the sideways-moving region carries no motion to align.
    sideways_up = flow_signal(frames, Region(64, 0, 64, 48), "up", name="robot")
    assert np.std(sideways_up) < 0.2 * np.std(robot)


def test_a_robot_that_leads_or_moves_the_other_way_gives_no_number():
    n = 181
    operator = flow_signal(blob_frames(n, 3.0, 6.0), None, "up")
    robot = flow_signal(blob_frames(n, 0.0, 6.0), None, "up")  # 3 frames ahead
    assert estimate_video_latency(operator, robot, FPS, max_lag_s=0.25,
                                  window_s=1.0).latency_s is None
    flipped = estimate_video_latency(operator, -robot, FPS, max_lag_s=0.25, window_s=1.0)
    assert flipped.latency_s is None and flipped.reason


def test_signal_math_by_hand():
    flow = np.zeros((4, 6, 2))
    flow[1:3, 2:5] = (1.0, -2.0)  # 6 pixels moving right and up
    assert np.allclose(region_mean_flow(flow, Region(2, 1, 3, 2)), (1.0, -2.0))
    assert np.allclose(region_mean_flow(flow), (0.25, -0.5))
    assert np.allclose(project_flow([[1.0, -2.0]], "up"), [2.0])
    assert np.allclose(parse_direction("3,-4"), (0.6, -0.8))
    s = standardise([1.0, 2.0, 3.0, 4.0])
    assert np.isclose(s.mean(), 0.0) and np.isclose(s.std(), 1.0)


@pytest.mark.parametrize("call, message", [
    (lambda: Region.parse("1,2,3"), "x,y,w,h"),
    (lambda: Region.parse("0,0,0,5"), "positive"),
    (lambda: Region(50, 0, 20, 10).check_inside(64, 48), "outside the 64x48 frame"),
    (lambda: parse_direction("sideways"), "direction"),
    (lambda: parse_direction("0,0"), "direction"),
])
def test_bad_parameters_say_what_to_fix(call, message):
    with pytest.raises(ParameterError, match=message):
        call()


def test_bad_signals_say_what_to_fix():
    with pytest.raises(DelayEstimationError, match="flat"):
        standardise(np.ones(50))
    with pytest.raises(DelayEstimationError, match="longer clip"):
        estimate_video_latency(np.sin(np.arange(20.0)), np.sin(np.arange(20.0)), FPS,
                               max_lag_s=0.5)
    with pytest.raises(ParameterError, match="twice"):
        estimate_video_latency(np.sin(np.arange(200.0)), np.sin(np.arange(200.0)), FPS,
                               max_lag_s=0.5, window_s=0.5)


def test_the_command_reads_videos_and_refuses_bad_input(tmp_path, capsys):
    """Both videos through the file path (MP4 written and read back by OpenCV): the injected
    3-frame shift is found; a missing file, a non-video, a region outside the frame and a clip
    too short are one-line errors without a traceback."""
    n = 121
    write_video(tmp_path / "op.mp4", blob_frames(n, 0.0, 6.0), FPS)
    write_video(tmp_path / "robot.mp4", blob_frames(n, 3.0, 4.0), FPS)
    out = tmp_path / "r.json"
    base = ["experiment", "optical-flow", "--operator-video", str(tmp_path / "op.mp4"),
            "--robot-video", str(tmp_path / "robot.mp4")]
    assert main([*base, "--max-lag-ms", "250", "--window-s", "1", "--json", str(out),
                 "--plot", str(tmp_path / "p.png")]) == 0
    import json

    row = json.loads(out.read_text())["rows"][0]
    assert abs(row["estimated_ms"] - 3 * 1e3 * FRAME_S) <= 1e3 * FRAME_S
    assert row["injected_ms"] is None and (tmp_path / "p.png").stat().st_size > 0
    capsys.readouterr()

    (tmp_path / "junk.mp4").write_text("not a video")
    for argv, message in [
        (["--operator-video", str(tmp_path / "none.mp4"), "--robot-video",
          str(tmp_path / "robot.mp4")], "no such video file"),
        (["--operator-video", str(tmp_path / "junk.mp4"), "--robot-video",
          str(tmp_path / "robot.mp4")], "junk.mp4"),
        ([*base[2:], "--robot-region", "40,0,40,48"], "outside the 64x48 frame"),
        ([*base[2:], "--end-s", "0.3"], "longer clip"),
        ([*base[2:], "--delays-ms", "10"], "only apply to the simulated"),
        (["--operator-video", str(tmp_path / "op.mp4")], "give both"),
    ]:
        assert main(["experiment", "optical-flow", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, (argv, err)
