"""The `extremcontrol` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

from controller.errors import ControllerError
from server.cli.dynamics import add_bench_impedance, add_calibrate_impedance, add_experiment
from server.cli.recordings import add_bench_recording, add_episodes, add_export, add_replay_compare
from server.cli.serve import add_serve
from server.errors import ServerError
from sim.errors import SimError

# Errors whose message is written for the user: print it, no traceback.
_USER_ERRORS: tuple[type[BaseException], ...] = (ControllerError, SimError, ServerError,
                                                 ValueError, FileNotFoundError)


def _add_stand(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("stand",
                            help="headless G1 standing under the PD law, state each second")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds (default: forever)")
    p.add_argument("--base-mode", choices=("free", "fixed", "harness"), default="free")
    p.add_argument("--timestep", type=float, default=0.001, help="physics step in s")
    p.add_argument("--omega-n", type=float, default=10.0, help="arm natural frequency in rad/s")
    p.add_argument("--fast", action="store_true", help="run as fast as possible, not in real time")

    def run(args: argparse.Namespace) -> int:
        from server.app.stand import StandCfg, run_stand

        run_stand(StandCfg(duration_s=args.duration, base_mode=args.base_mode,
                           timestep=args.timestep, omega_n=args.omega_n, realtime=not args.fast))
        return 0

    p.set_defaults(run=run)


def _add_bench(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("bench", help="benchmarks that print JSON")
    benches = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    m = benches.add_parser("mapping", help="Cartesian mapping vs. mink joint-space IK per frame")
    m.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    m.add_argument("--frames", type=int, default=2000, help="frames to map (120 Hz motion)")

    def run(args: argparse.Namespace) -> int:
        from server.bench.mapping import run_mapping_benchmark
        from server.io.json_out import write_json

        write_json(run_mapping_benchmark(frames=args.frames), args.json)
        return 0

    m.set_defaults(run=run)
    _add_bench_ingest(benches)
    _add_bench_server(benches)
    add_bench_recording(benches)
    add_bench_impedance(benches)

    pol = benches.add_parser("policy", help="inference latency: the paper's MLP (ONNX and "
                             "TorchScript, 1 and default threads) and the holosoma nets")
    pol.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    pol.add_argument("--calls", type=int, default=2000, help="timed calls per case")

    def run_policy(args: argparse.Namespace) -> int:
        from server.bench.policy import run_policy_benchmark
        from server.io.json_out import write_json

        write_json(run_policy_benchmark(calls=args.calls), args.json)
        return 0

    pol.set_defaults(run=run_policy)

    loco = benches.add_parser("loco-ik", help="loco-ik in free base on every synthetic motion: "
                              "stays up? pelvis and hand tracking errors")
    loco.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    loco.add_argument("--duration", type=float, default=120.0, help="simulated s per motion")
    loco.add_argument("--timestep", type=float, default=0.005, help="physics step in s")
    loco.add_argument("--model", default="ppo", help="holosoma net: ppo, fastsac or a path")
    loco.add_argument("--motions", nargs="*", default=None, help="default: all")

    def run_loco(args: argparse.Namespace) -> int:
        from server.bench.loco_ik import run_loco_benchmark
        from server.io.json_out import write_json

        write_json(run_loco_benchmark(args.motions, args.duration, args.timestep, args.model),
                   args.json)
        return 0

    loco.set_defaults(run=run_loco)


def _add_bench_server(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser("server", help="real-time factor, latency and memory of the server")
    p.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    p.add_argument("--duration", type=float, default=20.0, help="seconds per run")
    p.add_argument("--memory-minutes", type=float, default=0.0,
                   help="also run this many minutes in real time, sampling resident memory")

    def run(args: argparse.Namespace) -> int:
        from server.bench.server_realtime import run_server_benchmark
        from server.io.json_out import write_json

        write_json(run_server_benchmark(args.duration, args.memory_minutes), args.json)
        return 0

    p.set_defaults(run=run)
    _add_bench_console(benches)


def _add_bench_ingest(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser("ingest", help="input frame decode cost and zenoh loopback latency")
    p.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    p.add_argument("--frames", type=int, default=2000, help="frames to decode per style")
    p.add_argument("--latency-s", type=float, default=5.0,
                   help="seconds of 120 Hz stream per latency test (0 skips them)")
    p.add_argument("--no-cross-process", action="store_true",
                   help="skip the latency test with the publisher in a child process")

    def run(args: argparse.Namespace) -> int:
        from server.bench.ingest import run_ingest_benchmark
        from server.io.json_out import write_json

        write_json(run_ingest_benchmark(frames=args.frames, latency_s=args.latency_s,
                                        cross_process=not args.no_cross_process), args.json)
        return 0

    p.set_defaults(run=run)


def _add_bench_console(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser("console", help="loop real time with and without the console open "
                                           "in a headless browser")
    p.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    p.add_argument("--duration", type=float, default=30.0, help="seconds per phase")
    p.add_argument("--timestep", type=float, default=0.001, help="physics step dt_sim in s")

    def run(args: argparse.Namespace) -> int:
        from server.bench.console import run_console_benchmark
        from server.io.json_out import write_json

        write_json(run_console_benchmark(duration_s=args.duration, timestep=args.timestep),
                   args.json)
        return 0

    p.set_defaults(run=run)


def _add_publish(commands: argparse._SubParsersAction) -> None:
    from server.operators.synthetic_operator import MOTIONS

    p = commands.add_parser("publish", help="reference publisher: a synthetic or replayed "
                                            "operator streaming poses over zenoh")
    p.add_argument("--source", default="synthetic", help="source id (key .../input/SOURCE)")
    p.add_argument("--style", choices=("optitrack", "steamvr"), default="optitrack")
    p.add_argument("--motion", choices=MOTIONS, default="reach")
    p.add_argument("--rate", type=float, default=120.0, help="messages per second")
    p.add_argument("--duration", type=float, default=10.0,
                   help="seconds to publish ('inf': until Ctrl-C)")
    p.add_argument("--basis", default=None,
                   help="axes preset: zup, motive_yup, steamvr (default: the style's own)")
    p.add_argument("--height", type=float, default=1.75, help="operator height in m")
    p.add_argument("--arm-length", type=float, default=None, help="arm length in m")
    p.add_argument("--frequency", type=float, default=0.5, help="periodic motion frequency, Hz")
    p.add_argument("--amplitude", type=float, default=0.1, help="reciprocating amplitude in m")
    p.add_argument("--calibration-s", type=float, default=2.0,
                   help="seconds held in the calibration pose first")
    p.add_argument("--replay", default=None, metavar="FILE", help="publish a replay file")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to connect to (default tcp/127.0.0.1:7447; repeatable)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="zenoh JSON5 config file (replaces --connect/--listen)")
    p.add_argument("--wait", type=float, default=5.0,
                   help="seconds to wait for the server's subscriber before starting")
    p.add_argument("--stamp", choices=("deadline", "send", "stream"), default="deadline",
                   help="capture_ns: monotonic clock at the send deadline or at the send, or "
                        "stream time")
    p.add_argument("--quiet", action="store_true", help="no progress bar, summary only")

    def run(args: argparse.Namespace) -> int:
        import json

        from server.io.zenoh_config import DEFAULT_ENDPOINT
        from server.operators.publisher import PublishCfg, run_publish

        cfg = PublishCfg(source=args.source, style=args.style, motion=args.motion,
                         rate_hz=args.rate, duration_s=args.duration, basis=args.basis,
                         height_m=args.height, arm_length_m=args.arm_length,
                         frequency_hz=args.frequency, amplitude_m=args.amplitude,
                         calibration_s=args.calibration_s, replay=args.replay,
                         connect=args.connect or [DEFAULT_ENDPOINT], listen=args.listen,
                         zenoh_config=args.zenoh_config, wait_s=args.wait, stamp=args.stamp)
        summary = run_publish(cfg, progress=not args.quiet)
        print(json.dumps(summary))
        return 130 if summary["interrupted"] else 0

    p.set_defaults(run=run)


_COMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    add_serve, _add_stand, add_calibrate_impedance, add_experiment, _add_publish, add_export,
    add_episodes, add_replay_compare, _add_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="extremcontrol",
        description="Low-latency humanoid teleoperation (ExtremControl), Unitree G1 in MuJoCo.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in _COMMANDS:
        add(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # Offscreen rendering (calibration picture, video export) on a machine without a display:
    # EGL unless the user chose otherwise. Set before anything creates a GL context.
    os.environ.setdefault("MUJOCO_GL", "egl")
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except _USER_ERRORS as exc:
        print(f"extremcontrol {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
