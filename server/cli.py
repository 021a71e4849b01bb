"""The `extremcontrol` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from controller.errors import ControllerError
from sim.errors import SimError

# Errors whose message is written for the user: print it, no traceback.
_USER_ERRORS: tuple[type[BaseException], ...] = (ControllerError, SimError, ValueError,
                                                 FileNotFoundError)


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
        from server.stand import StandCfg, run_stand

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
        from server.bench_mapping import run_mapping_benchmark, write_json

        write_json(run_mapping_benchmark(frames=args.frames), args.json)
        return 0

    m.set_defaults(run=run)

    r = benches.add_parser("recording", help="recorder throughput, on_tick cost, memory, export")
    r.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    r.add_argument("--ticks", type=int, default=30_000,
                   help="ticks of the long episode (30,000 = 10 min at 50 Hz)")
    r.add_argument("--paced-s", type=float, default=20.0,
                   help="seconds of the paced 50 Hz runs (with and without recording)")

    def run_recording(args: argparse.Namespace) -> int:
        from recordings.bench import run_recording_benchmark, write_json

        write_json(run_recording_benchmark(ticks=args.ticks, paced_s=args.paced_s), args.json)
        return 0

    r.set_defaults(run=run_recording)


def _add_export(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("export", help="export recorded episodes as a dataset")
    p.add_argument("episodes", nargs="*", metavar="EPISODE",
                   help="episode ids or folders (default: every closed episode, oldest first)")
    p.add_argument("--format", choices=("lerobot",), default="lerobot",
                   help="dataset format (LeRobot v3.0)")
    p.add_argument("--out", required=True, help="dataset folder to create")
    p.add_argument("--root", default="data", help="data folder holding episodes/")
    p.add_argument("--video", action="store_true",
                   help="render a video per episode from the recorded states (needs PyAV)")
    p.add_argument("--video-size", default="320x240", metavar="WxH", help="video size in px")
    p.add_argument("--vcodec", default="libsvtav1", help="video codec (libsvtav1, h264)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")

    def run(args: argparse.Namespace) -> int:
        import json
        from pathlib import Path

        from recordings.export_lerobot import ExportCfg, export_lerobot

        try:
            width, height = (int(v) for v in args.video_size.lower().split("x"))
        except ValueError:
            raise ValueError(f"--video-size must be WIDTHxHEIGHT, got {args.video_size!r}"
                             ) from None
        summary = export_lerobot(ExportCfg(
            out=Path(args.out), root=Path(args.root), episodes=args.episodes or None,
            video=args.video, video_size=(width, height), vcodec=args.vcodec,
            overwrite=args.overwrite))
        print(json.dumps(summary))
        return 0

    p.set_defaults(run=run)


def _add_episodes(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("episodes", help="list recorded episodes (and recover crashed ones)")
    p.add_argument("--root", default="data", help="data folder holding episodes/")
    p.add_argument("--recover", action="store_true",
                   help="close episodes a crash left open (marked interrupted)")

    def run(args: argparse.Namespace) -> int:
        import json

        from recordings.recorder import Recorder

        with Recorder(args.root) as recorder:
            if args.recover:
                for episode in recorder.recover():
                    print(f"recovered {episode} (interrupted)", file=sys.stderr)
            for episode in recorder.list_episodes():
                print(json.dumps(episode))
        return 0

    p.set_defaults(run=run)


_COMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_stand, _add_bench, _add_export, _add_episodes)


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
