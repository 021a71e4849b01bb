"""`extremcontrol experiment optical-flow`: the paper's video-based latency estimate on two videos
(`--operator-video FILE --robot-video FILE`), or validated on videos rendered from the simulated
stack with known delays injected (the default). Docs: docs/optical-flow.md.

Options left unset keep the defaults of `EstimatorCfg` and `ValidationCfg`
(server/bench/optical_flow_experiment.py), declared once there.
"""

from __future__ import annotations

import argparse
import re
from typing import Any

from server.cli.generate import given


def _size(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"(\d+)x(\d+)", text.strip())
    if not match:
        raise argparse.ArgumentTypeError(f"a size is WIDTHxHEIGHT in pixels, got {text!r}")
    return int(match.group(1)), int(match.group(2))


def add_optical_flow(experiments: argparse._SubParsersAction) -> None:
    p = experiments.add_parser(
        "optical-flow", help="end-to-end latency from video, the paper's way: Farneback flow "
        "in two regions, projected, standardised, aligned (Sec. VI-D)",
        description="With --operator-video and --robot-video: the latency of the robot's video "
                    "behind the operator's (one file twice with two regions works too). "
                    "Without: renders the simulated stack on the reciprocating hand motion at "
                    "60 fps, injects known delays into the robot's video and checks the "
                    "estimate against the link cross-correlation of the same run.")
    p.add_argument("--operator-video", metavar="FILE", help="the operator's video")
    p.add_argument("--robot-video", metavar="FILE", help="the robot's video (may be the same)")
    p.add_argument("--operator-region", metavar="X,Y,W,H",
                   help="pixels of the operator's moving part (top-left x, y, width, height; "
                        "default: the whole frame for a video, the middle in validation)")
    p.add_argument("--robot-region", metavar="X,Y,W,H", help="the same in the robot's video")
    p.add_argument("--direction", help="motion direction in the operator's video: up, down, "
                   "left, right or DX,DY in image axes (x right, y down); default up")
    p.add_argument("--robot-direction", help="the same in the robot's video (default: "
                   "--direction)")
    p.add_argument("--max-lag-ms", type=float, help="largest latency searched (default 500; "
                   "keep it under half the motion's period)")
    p.add_argument("--min-lag-ms", type=float, help="smallest latency searched (default 0)")
    p.add_argument("--window-s", type=float, help="window of the uncertainty, s (default 2)")
    p.add_argument("--fps", type=float, help="frame rate: overrides the files' (videos); the "
                   "rendering rate (validation, default 60)")
    p.add_argument("--start-s", type=float, help="videos: first second of the clip used "
                   "(default 0); validation: simulated time of the first frame (default 5)")
    p.add_argument("--end-s", type=float, help="videos: last second of the clip (default: end)")
    p.add_argument("--delays-ms", type=float, nargs="+", metavar="MS",
                   help="validation: delays injected into the robot's video (default 0 25 60 "
                        "100)")
    p.add_argument("--duration", type=float, help="validation: clip length, s (default 8)")
    p.add_argument("--size", type=_size, metavar="WxH",
                   help="validation: frame size (default 160x120)")
    p.add_argument("--frequency-hz", type=float, help="validation: hand motion frequency")
    p.add_argument("--amplitude-m", type=float, help="validation: hand motion amplitude")
    p.add_argument("--eta", type=float, help="validation: feedforward ratio")
    p.add_argument("--omega-n", type=float, help="validation: natural frequency, rad/s")
    p.add_argument("--save-videos", metavar="DIR",
                   help="validation: also write the rendered videos (MP4) into DIR")
    p.add_argument("--json", default=None, metavar="FILE", help="report as JSON ('-': stdout)")
    p.add_argument("--plot", default=None, metavar="FILE", help="PNG of the aligned waveforms")

    def run(args: argparse.Namespace) -> int:
        from controller.optical_flow_delay import Region
        from server.bench.optical_flow_experiment import (
            EstimatorCfg,
            ValidationCfg,
            analyse_videos,
            run_validation,
        )
        from server.bench.optical_flow_plot import plot_optical_flow
        from server.io.json_out import write_json

        videos = (args.operator_video, args.robot_video)
        if (videos[0] is None) != (videos[1] is None):
            raise ValueError("give both --operator-video and --robot-video, or neither (then "
                             "the simulated validation runs)")
        regions: dict[str, Any] = {
            k: Region.parse(v) for k, v in (("operator_region", args.operator_region),
                                            ("robot_region", args.robot_region))
            if v is not None}
        lags = {k: 1e-3 * v for k, v in given(args, max_lag_s="max_lag_ms",
                                                min_lag_s="min_lag_ms").items()}
        estimator = EstimatorCfg(**lags, **given(args, direction="direction",
                                                 robot_direction="robot_direction",
                                                 window_s="window_s"))
        if videos[0] is not None:
            simulation_only = [f"--{k.replace('_', '-')}" for k in (
                "delays_ms", "duration", "size", "frequency_hz", "amplitude_m", "eta",
                "omega_n", "save_videos") if getattr(args, k) is not None]
            if simulation_only:
                raise ValueError(f"{', '.join(simulation_only)} only apply to the simulated "
                                 "validation, not to given videos")
            result = analyse_videos(videos[0], videos[1],
                                    operator_region=regions.get("operator_region"),
                                    robot_region=regions.get("robot_region"),
                                    estimator=estimator, fps=args.fps,
                                    start_s=args.start_s or 0.0, end_s=args.end_s)
        else:
            if args.end_s is not None:
                raise ValueError("--end-s applies to given videos; the validation clip is "
                                 "--start-s plus --duration")
            size: dict[str, Any] = ({} if args.size is None
                                    else {"width": args.size[0], "height": args.size[1]})
            delays: dict[str, Any] = ({} if args.delays_ms is None
                                      else {"delays_ms": tuple(args.delays_ms)})
            cfg = ValidationCfg(estimator=estimator, **regions, **size, **delays, **given(
                args, fps="fps", start_s="start_s", clip_s="duration",
                frequency_hz="frequency_hz", amplitude_m="amplitude_m", eta="eta",
                omega_n="omega_n", save_videos="save_videos"))
            result = run_validation(cfg)
        if args.plot:
            plot_optical_flow(result.report, result.estimates, args.plot)
        if args.json:
            write_json(result.report, args.json)
        if args.json != "-":
            _print(result.report)
        return 0

    p.set_defaults(run=run)


def _ms(value: float | None) -> str:
    return "     —" if value is None else f"{value:6.1f}"


def _print(report: dict) -> None:
    print(f"{'injected':>8s} {'optical flow':>12s} {'± std':>6s} {'link xcorr':>10s} "
          f"{'error':>6s}   (ms; one frame = {report['frame_ms']:.1f} ms)")
    for r in report["rows"]:
        injected = "   video" if r["injected_ms"] is None else f"{r['injected_ms']:8g}"
        print(f"{injected} {_ms(r['estimated_ms']):>12s} {_ms(r['uncertainty_ms'])} "
              f"{_ms(r['cross_correlation_ms']):>10s} {_ms(r.get('error_ms'))}"
              + (f"   no estimate: {r['reason']}" if r["estimated_ms"] is None else ""))
