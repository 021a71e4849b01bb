"""`extremcontrol experiment optical-flow`: the paper's video-based latency estimate (Sec. VI-D,
appendix "Optical Flow Latency Estimation"), on a lab's two videos or validated in simulation.

Videos given (:func:`analyse_videos`): Farneback flow between consecutive frames, averaged in a
region per video, projected on a direction, standardised, the waveforms aligned
(`controller.optical_flow_delay`); one row with the latency and its uncertainty (the standard
deviation of the estimates of non-overlapping windows).

Validation (:func:`run_validation`, the default): the project's real stack runs the G1 in
lock-step (synthetic operator over the wire path, calibration, Cartesian mapping, the `ik` policy,
feedforward PD, MuJoCo) on the reciprocating hand motion. Every operator frame the server
accepts and the robot's joint state after every tick are kept; the operator's video is its
tracked links drawn as a stick figure at the frame times (its right arm, torso to hand, by
default), the robot's the G1's right arm rendered from its joint states (interpolated from the
50 Hz ticks to the frame times), both filmed from the right side. A known delay is injected
by rendering the robot's frame k from its state at ``t_k - d``. Each row holds the optical-flow
estimate, and the cross-correlation estimate of the same run from the link trajectories: the
operator's right hand as published (mapped into the robot frame) against the robot's right
hand, delayed by the same ``d``, on a 2 ms grid, on the direction the operator's hand moves
most. The truth of a row is that link estimate at ``d = 0``
plus ``d`` (``expected_ms``); the paper's criterion is an error within one frame.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller.delay import estimate_delay_with_confidence
from controller.errors import ParameterError
from controller.links import RIGHT_HAND, TORSO
from controller.mapping import CartesianMapping
from controller.optical_flow_delay import (
    Region,
    VideoLatency,
    estimate_video_latency,
    parse_direction,
)
from sim.optical_flow import FarnebackCfg, flow_signal

_LINK_GRID_S = 0.002  # resampling grid of the link trajectories for the cross-correlation


@dataclass(kw_only=True)
class EstimatorCfg:
    """How the two motion signals are made and aligned (both modes).

    Attributes:
        direction: Motion direction in the operator's video: up, down, left, right or "dx,dy"
            (image axes, x right, y down).
        robot_direction: The same in the robot's video; None: `direction`.
        max_lag_s: Largest latency searched [s]; keep it under half the motion's period.
        min_lag_s: Smallest latency searched [s]; a best lag at either end is "no estimate".
        window_s: Window of the uncertainty [s] (non-overlapping, at least 2 max_lag_s).
        flow: Farneback parameters.
    """

    direction: str = "up"
    robot_direction: str | None = None
    max_lag_s: float = 0.5
    min_lag_s: float = 0.0
    window_s: float = 2.0
    flow: FarnebackCfg = field(default_factory=FarnebackCfg)

    def __post_init__(self) -> None:
        parse_direction(self.direction)
        parse_direction(self.robot_direction or self.direction)
        if not (self.max_lag_s > self.min_lag_s and self.window_s >= 2 * self.max_lag_s):
            raise ParameterError(f"need max lag > min lag and a window of at least twice the "
                                 f"max lag, got lags [{1e3 * self.min_lag_s:g}, "
                                 f"{1e3 * self.max_lag_s:g}] ms and a {self.window_s:g} s window")

    def estimate(self, operator: np.ndarray, robot: np.ndarray, fps: float) -> VideoLatency:
        n = min(operator.size, robot.size)  # two files may differ by a frame or two
        return estimate_video_latency(operator[:n], robot[:n], fps, max_lag_s=self.max_lag_s,
                                      min_lag_s=self.min_lag_s, window_s=self.window_s)

    def as_dict(self) -> dict:
        return {"direction": self.direction,
                "robot_direction": self.robot_direction or self.direction,
                "max_lag_ms": 1e3 * self.max_lag_s, "min_lag_ms": 1e3 * self.min_lag_s,
                "window_s": self.window_s, "farneback": self.flow.as_dict()}


@dataclass
class OpticalFlowRun:
    """A finished run: the JSON report and, per row, the estimate with its signals (for plots)."""

    report: dict
    estimates: list[VideoLatency]


def _row(estimate: VideoLatency) -> dict:
    return estimate.as_dict()


# --------------------------------------------------------------------------- a lab's videos
def analyse_videos(operator_video: str, robot_video: str, *, operator_region: Region | None,
                   robot_region: Region | None, estimator: EstimatorCfg | None = None,
                   fps: float | None = None, start_s: float = 0.0, end_s: float | None = None,
                   progress: bool = True) -> OpticalFlowRun:
    """The latency of `robot_video` behind `operator_video` (both may be the same file).

    Args:
        operator_video, robot_video: Video files filmed at the same frame rate, starting at the
            same instant.
        operator_region, robot_region: Where the motion is in each (None: the whole frame).
        estimator: Direction, lag range, window, flow parameters.
        fps: Frame rate [Hz]; None reads it from the files, which must agree.
        start_s, end_s: The clip to use, in seconds from the videos' start (None: to the end).
        progress: tqdm bars on stderr.

    Raises:
        VideoError: For a missing or unreadable file, disagreeing frame rates.
        ParameterError: For a region outside the frame, a bad direction or lag range.
        DelayEstimationError: For a clip too short for the lag range or without motion.
    """
    from sim.video_files import VideoError, probe_video, read_gray_frames

    estimator = estimator or EstimatorCfg()
    infos = [probe_video(operator_video), probe_video(robot_video)]
    if fps is None:
        if abs(infos[0].fps - infos[1].fps) > 1e-3 * infos[0].fps:
            raise VideoError(f"the videos' frame rates differ ({infos[0].fps:g} and "
                             f"{infos[1].fps:g} fps); convert one, or pass --fps if both were "
                             "filmed at the same rate")
        fps = infos[0].fps
    if not (fps > 0 and start_s >= 0 and (end_s is None or end_s > start_s)):
        raise ParameterError(f"need fps > 0 and 0 <= start < end, got fps {fps}, start "
                             f"{start_s}, end {end_s}")
    for info, region, name in ((infos[0], operator_region, "operator"),
                               (infos[1], robot_region, "robot")):
        if region is not None:  # before minutes of flow, not after
            region.check_inside(info.width, info.height, f"the {name} region")
    start = time.monotonic()
    signals = [flow_signal(read_gray_frames(path, fps, start_s, end_s), region, direction,
                           estimator.flow, name=name, progress=progress)
               for path, region, direction, name in (
                   (operator_video, operator_region, estimator.direction, "operator"),
                   (robot_video, robot_region, estimator.robot_direction or estimator.direction,
                    "robot"))]
    estimate = estimator.estimate(signals[0], signals[1], fps)
    row = {"injected_ms": None, **_row(estimate), "cross_correlation_ms": None,
           "operator_frames": int(signals[0].size + 1), "robot_frames": int(signals[1].size + 1)}
    report = {
        "experiment": "optical-flow", "mode": "videos", "rows": [row],
        "frame_ms": 1e3 / fps,
        "config": {"operator_video": str(operator_video), "robot_video": str(robot_video),
                   "operator_region": None if operator_region is None else str(operator_region),
                   "robot_region": None if robot_region is None else str(robot_region),
                   "fps": fps, "start_s": start_s, "end_s": end_s,
                   "operator_size": [infos[0].width, infos[0].height],
                   "robot_size": [infos[1].width, infos[1].height], **estimator.as_dict()},
        "wall_s": time.monotonic() - start,
    }
    return OpticalFlowRun(report, [estimate])


# --------------------------------------------------------------------------- validation
@dataclass(kw_only=True)
class ValidationCfg:
    """The simulated validation run.

    Attributes:
        delays_ms: Delays injected into the robot's video [ms], one row each.
        fps: Frame rate of both videos [Hz].
        width, height: Frame size [px].
        clip_s: Length of the videos [s].
        start_s: Simulated time of the first frame [s] (after calibration, blend and engage).
        frequency_hz: Frequency of the operator's reciprocating hand motion [Hz].
        amplitude_m: Its amplitude (vertical, right hand) [m].
        policy, eta, omega_n: The stack's policy, feedforward ratio and natural frequency.
        camera_distance_m, camera_elevation_deg: Both cameras, aimed at the mean hand position
            from the right side.
        robot_subtree: Body whose subtree is drawn in the robot's video (sim.video_render).
        operator_links: Links of the operator's stick figure drawn (`controller.links`
            indices); by default its right arm, torso to hand, as the robot's video shows its
            right arm: from the side the static left hand would sit behind the moving one.
        operator_region, robot_region: None: the middle half of the width and 80% of the height.
        estimator: Direction, lags, window, flow parameters.
        save_videos: Folder to write the rendered videos to (MP4), or None.
    """

    delays_ms: tuple[float, ...] = (0.0, 25.0, 60.0, 100.0)
    fps: float = 60.0
    width: int = 160
    height: int = 120
    clip_s: float = 8.0
    start_s: float = 5.0
    frequency_hz: float = 0.5
    amplitude_m: float = 0.1
    policy: str = "ik"
    eta: float = 0.9
    omega_n: float = 10.0
    camera_distance_m: float = 0.7
    camera_elevation_deg: float = -10.0
    robot_subtree: str = "right_shoulder_pitch_link"
    operator_links: tuple[int, ...] = (TORSO, RIGHT_HAND)
    operator_region: Region | None = None
    robot_region: Region | None = None
    estimator: EstimatorCfg = field(default_factory=EstimatorCfg)
    save_videos: str | None = None

    def __post_init__(self) -> None:
        if not self.delays_ms or min(self.delays_ms) < 0:
            raise ParameterError(f"delays must be given and >= 0 ms, got {self.delays_ms}")
        if max(self.delays_ms) > 1e3 * self.start_s - 500.0:
            raise ParameterError("the largest delay must stay 0.5 s under --start-s")
        if not (self.fps > 0 and self.clip_s * self.fps >= 32 and 16 <= self.width <= 640
                and 16 <= self.height <= 480):
            raise ParameterError("need fps > 0, at least 32 frames, and a size within 16x16 "
                                 "and 640x480")
        if self.start_s < 4.0:
            raise ParameterError("start_s must be at least 4 s: the operator calibrates at 1 s "
                                 "and control engages over the next 2 s")

    def region(self, given: Region | None) -> Region:
        return given or Region(self.width // 4, self.height // 10, self.width // 2,
                               self.height * 8 // 10)

    @property
    def frame_times(self) -> np.ndarray:
        """Times of the frames [s], (n + 1,): n flow samples over `clip_s`."""
        n = int(round(self.clip_s * self.fps))
        return self.start_s + np.arange(n + 1) / self.fps


@dataclass
class StackRun:
    """What the stack did: operator frames as accepted, robot states and links per tick.

    Arrays: operator (N,) times [s], (N, 6, 3) raw positions in the operator's world frame,
    (N, 3) right hand mapped into the robot frame; robot (M,) times and (M, nq) joint states
    (after each tick); links (K,) times and (K, 3) the robot's right hand (at each tick's start).
    """

    operator_t: np.ndarray
    operator_positions: np.ndarray
    operator_hand: np.ndarray
    robot_t: np.ndarray
    robot_qpos: np.ndarray
    link_t: np.ndarray
    robot_hand: np.ndarray
    model: object
    stack_estimates: dict
    calibrated_at_s: float | None


def run_stack(cfg: ValidationCfg, progress: bool = True) -> StackRun:
    """Run the real loop in lock-step on the reciprocating motion and keep what it did.

    Raises:
        ServerError: If the run did not calibrate and engage.
    """
    from tqdm import tqdm

    from server.app.headless import OperatorCfg
    from server.errors import ServerError
    from server.io.ingest import FrameStore
    from server.loop.teleop_loop import LoopCfg, TeleopLoop
    from server.operators.source_registry import make_stream
    from server.operators.synthetic_operator import MotionCfg

    loop_cfg = LoopCfg(realtime=False, policy=cfg.policy, eta=cfg.eta, omega_n=cfg.omega_n)
    stream = make_stream("synthetic", OperatorCfg(motion=MotionCfg(
        motion="reciprocate", frequency_hz=cfg.frequency_hz, amplitude_m=cfg.amplitude_m)))
    store = FrameStore(stale_after_s=loop_cfg.safety.stale_after_s)
    frames: list = []
    store.add_tap(lambda _payload, _ns, frame: frames.append(frame) if frame else None)
    loop = TeleopLoop(loop_cfg, store, stream=stream)
    robot: list[tuple[float, np.ndarray]] = []
    links: list[tuple[float, np.ndarray]] = []

    def listen(record) -> None:
        robot.append((loop.sim.time, loop.sim.data.qpos.copy()))
        links.append((record.time_s, record.link_positions[RIGHT_HAND].copy()))

    loop.listeners.append(listen)
    duration = cfg.start_s + cfg.clip_s + 0.1
    bar = tqdm(total=round(duration, 1), desc="simulating the stack", unit="sim s",
               disable=not progress, file=sys.stderr, leave=False,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}]")

    def advance(t: float) -> None:
        bar.n = round(t, 1)
        bar.refresh()

    try:
        loop.run_lockstep(duration, progress=advance)
    finally:
        bar.close()
    if loop.calibration is None or loop.calibrated_at_s is None:
        raise ServerError(f"the simulated operator did not calibrate: {loop.calibration_error}")
    if loop.safety.state != "running" or loop.calibrated_at_s > cfg.start_s - 2.5:
        raise ServerError(f"control was not engaged by the first frame at {cfg.start_s:g} s "
                          f"(state {loop.safety.state}); raise --start-s")
    mine = [f for f in frames if f.source == loop.source]
    positions = np.array([f.positions for f in mine])
    mapped, _ = CartesianMapping(loop.calibration)(positions, np.array([f.quats for f in mine]))
    return StackRun(
        operator_t=np.array([f.receive_ns * 1e-9 for f in mine]), operator_positions=positions,
        operator_hand=mapped[:, RIGHT_HAND], robot_t=np.array([t for t, _ in robot]),
        robot_qpos=np.array([q for _, q in robot]), link_t=np.array([t for t, _ in links]),
        robot_hand=np.array([p for _, p in links]), model=loop.sim.model,
        stack_estimates=loop.latency.estimates(cfg.clip_s, max_lag_s=cfg.estimator.max_lag_s),
        calibrated_at_s=loop.calibrated_at_s)


def _interp(times: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    flat = values.reshape(len(values), -1)
    out = np.stack([np.interp(at, times, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    return out.reshape((len(at), *values.shape[1:]))


def link_cross_correlation(run: StackRun, cfg: ValidationCfg, delay_s: float) -> dict:
    """Cross-correlation latency of the robot's right hand (delayed by `delay_s`) behind the
    operator's as published, over the clip: JSON-ready with value, confidence and reason."""
    t0, t1 = cfg.frame_times[0], cfg.frame_times[-1]
    grid = np.arange(t0, t1, _LINK_GRID_S)
    operator = _interp(run.operator_t, run.operator_hand, grid)
    robot = _interp(run.link_t, run.robot_hand, grid - delay_s)
    # The direction the operator's hand moves most: its principal component.
    centred = operator - operator.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    estimate = estimate_delay_with_confidence(
        centred @ axis, (robot - robot.mean(axis=0)) @ axis, _LINK_GRID_S,
        cfg.estimator.max_lag_s, min_lag_s=cfg.estimator.min_lag_s)
    return {"value_ms": None if estimate.lag_s is None else 1e3 * estimate.lag_s,
            "confidence": estimate.confidence, "reason": estimate.reason}


def _cameras(run: StackRun, cfg: ValidationCfg):
    from sim.video_render import CameraCfg

    inside = (run.link_t >= cfg.start_s) & (run.link_t <= cfg.start_s + cfg.clip_s)
    robot_at = tuple(run.robot_hand[inside].mean(axis=0))
    inside = (run.operator_t >= cfg.start_s) & (run.operator_t <= cfg.start_s + cfg.clip_s)
    operator_at = tuple(run.operator_positions[inside, RIGHT_HAND].mean(axis=0))
    return (CameraCfg(lookat=operator_at, distance=cfg.camera_distance_m,
                      elevation=cfg.camera_elevation_deg),
            CameraCfg(lookat=robot_at, distance=cfg.camera_distance_m,
                      elevation=cfg.camera_elevation_deg))


def _save(frames: list[np.ndarray], folder: str | None, name: str, fps: float) -> str | None:
    if folder is None:
        return None
    from sim.video_files import write_video

    Path(folder).mkdir(parents=True, exist_ok=True)
    path = os.path.join(folder, name)
    write_video(path, frames, fps)
    return path


def run_validation(cfg: ValidationCfg | None = None, progress: bool = True) -> OpticalFlowRun:
    """Render the stack's run with each injected delay and estimate it; see the module doc."""
    from tqdm import tqdm

    from sim.video_render import FigureRenderer, RobotRenderer, interpolate_qpos

    cfg = cfg or ValidationCfg()
    wall = time.monotonic()
    run = run_stack(cfg, progress)
    sim_wall = time.monotonic() - wall
    times = cfg.frame_times
    operator_camera, robot_camera = _cameras(run, cfg)
    est = cfg.estimator
    operator_region, robot_region = cfg.region(cfg.operator_region), cfg.region(cfg.robot_region)
    bar = tqdm(total=len(times) * (1 + len(cfg.delays_ms)), desc="rendering", unit="frame",
               disable=not progress, file=sys.stderr, leave=False)
    render_wall = flow_wall = 0.0
    saved: dict[str, str | None] = {}
    try:
        start = time.monotonic()
        figure_positions = _interp(run.operator_t, run.operator_positions, times)
        with FigureRenderer(cfg.width, cfg.height, operator_camera,
                            cfg.operator_links) as figure:
            frames = []
            for p in figure_positions:
                frames.append(figure.render(p))
                bar.update()
        render_wall += time.monotonic() - start
        saved["operator"] = _save(frames, cfg.save_videos, "operator.mp4", cfg.fps)
        start = time.monotonic()
        operator_signal = flow_signal(frames, operator_region, est.direction, est.flow,
                                      name="operator")
        flow_wall += time.monotonic() - start
        rows, estimates = [], []
        reference = link_cross_correlation(run, cfg, 0.0)
        with RobotRenderer(run.model, cfg.width, cfg.height, robot_camera,
                           subtree=cfg.robot_subtree) as robot:
            for delay_ms in cfg.delays_ms:
                start = time.monotonic()
                qpos = interpolate_qpos(robot.model, run.robot_t, run.robot_qpos,
                                        times - 1e-3 * delay_ms)
                frames = []
                for q in qpos:
                    frames.append(robot.render(q))
                    bar.update()
                render_wall += time.monotonic() - start
                saved[f"robot_{delay_ms:g}ms"] = _save(frames, cfg.save_videos,
                                                       f"robot_{delay_ms:g}ms.mp4", cfg.fps)
                start = time.monotonic()
                robot_signal = flow_signal(frames, robot_region,
                                           est.robot_direction or est.direction, est.flow,
                                           name="robot")
                flow_wall += time.monotonic() - start
                estimate = est.estimate(operator_signal, robot_signal, cfg.fps)
                estimates.append(estimate)
                rows.append(_validation_row(delay_ms, estimate, reference,
                                            link_cross_correlation(run, cfg, 1e-3 * delay_ms),
                                            cfg.fps))
    finally:
        bar.close()
    report = {
        "experiment": "optical-flow", "mode": "validation", "rows": rows,
        "frame_ms": 1e3 / cfg.fps,
        "all_within_one_frame": all(r["within_one_frame"] for r in rows),
        "stack": {"calibrated_at_s": run.calibrated_at_s,
                  "link_cross_correlation_ms": reference["value_ms"],
                  "loop_estimates": run.stack_estimates},
        "config": {"fps": cfg.fps, "size": [cfg.width, cfg.height], "clip_s": cfg.clip_s,
                   "start_s": cfg.start_s, "frames": int(len(times)),
                   "motion": "reciprocate", "frequency_hz": cfg.frequency_hz,
                   "amplitude_m": cfg.amplitude_m, "policy": cfg.policy, "eta": cfg.eta,
                   "omega_n": cfg.omega_n, "camera_distance_m": cfg.camera_distance_m,
                   "camera_elevation_deg": cfg.camera_elevation_deg,
                   "robot_subtree": cfg.robot_subtree,
                   "operator_links": list(cfg.operator_links),
                   "operator_region": str(operator_region), "robot_region": str(robot_region),
                   "videos": saved if cfg.save_videos else None, **est.as_dict()},
        "wall_s": {"simulation": sim_wall, "rendering": render_wall, "optical_flow": flow_wall,
                   "total": time.monotonic() - wall},
    }
    return OpticalFlowRun(report, estimates)


def _validation_row(delay_ms: float, estimate: VideoLatency, reference: dict, links: dict,
                    fps: float) -> dict:
    row = {"injected_ms": delay_ms, **_row(estimate), "cross_correlation_ms": links["value_ms"],
           "cross_correlation_confidence": links["confidence"]}
    base = reference["value_ms"]
    expected = None if base is None else base + delay_ms
    value = row["estimated_ms"]
    error = None if value is None or expected is None else value - expected
    versus = (None if value is None or links["value_ms"] is None
              else value - links["value_ms"])
    frame_ms = 1e3 / fps
    row.update({
        "expected_ms": expected, "error_ms": error, "error_frames": None if error is None
        else error / frame_ms, "difference_from_cross_correlation_ms": versus,
        "within_one_frame": bool(error is not None and versus is not None
                                 and abs(error) <= frame_ms and abs(versus) <= frame_ms),
    })
    return row

