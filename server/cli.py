"""The `extremcontrol` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from controller.errors import ControllerError
from server.dynamics_cli import add_bench_impedance, add_calibrate_impedance, add_experiment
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
    add_bench_impedance(benches)


_COMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_stand, _add_bench, add_calibrate_impedance, add_experiment)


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
