"""The `extremcontrol` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from controller.errors import ControllerError
from server.cli.dynamics_commands import (
    add_bench_impedance,
    add_calibrate_impedance,
    add_experiment,
)
from server.cli.floor_command import add_bench_floor
from server.cli.generate import UsageError, given
from server.cli.recording_commands import (
    add_bench_recording,
    add_episodes,
    add_export,
    add_replay_compare,
)
from server.cli.router_command import add_router
from server.errors import ServerError
from sim.errors import SimError

# Errors whose message is written for the user: print it, no traceback.
_USER_ERRORS: tuple[type[BaseException], ...] = (ControllerError, SimError, ServerError,
                                                 ValueError, FileNotFoundError)


def _add_bench(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("bench", help="benchmarks that print JSON")
    benches = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    m = benches.add_parser("mapping", help="Cartesian mapping vs. mink joint-space IK per frame")
    m.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    m.add_argument("--frames", type=int, help="frames to map (120 Hz motion)")

    def run(args: argparse.Namespace) -> int:
        from server.bench.mapping_bench import run_mapping_benchmark
        from server.io.json_out import write_json

        write_json(run_mapping_benchmark(**given(args, frames="frames")), args.json)
        return 0

    m.set_defaults(run=run)
    _add_bench_ingest(benches)
    _add_bench_server(benches)
    _add_bench_scenes(benches)
    add_bench_recording(benches)
    add_bench_impedance(benches)
    add_bench_floor(benches)

    eng = benches.add_parser("engage", help="peak joint speed and torque when control engages, "
                             "with and without soft engage")
    eng.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    eng.add_argument("--engage", type=float, nargs="+", default=[0.0, 2.0], metavar="S",
                     help="engage times to compare [s] (0: engage in one tick)")

    def run_engage(args: argparse.Namespace) -> int:
        from server.bench.engage_bench import run_engage_benchmark
        from server.io.json_out import write_json

        write_json(run_engage_benchmark(tuple(args.engage)), args.json)
        return 0

    eng.set_defaults(run=run_engage)

    pol = benches.add_parser("policy", help="inference latency: the paper's MLP (ONNX and "
                             "TorchScript, 1 and default threads) and the holosoma nets")
    pol.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    pol.add_argument("--calls", type=int, help="timed calls per case")

    def run_policy(args: argparse.Namespace) -> int:
        from server.bench.policy_bench import run_policy_benchmark
        from server.io.json_out import write_json

        write_json(run_policy_benchmark(**given(args, calls="calls")), args.json)
        return 0

    pol.set_defaults(run=run_policy)

    loco = benches.add_parser("loco-ik", help="loco-ik in free base on every synthetic motion: "
                              "stays up? pelvis and hand tracking errors")
    loco.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    loco.add_argument("--duration", type=float, help="simulated s per motion")
    loco.add_argument("--timestep", type=float, help="physics step in s")
    loco.add_argument("--model", help="holosoma net: ppo, fastsac or a path")
    loco.add_argument("--motions", nargs="*", default=None, help="default: all")

    def run_loco(args: argparse.Namespace) -> int:
        from server.bench.loco_ik_bench import run_loco_benchmark
        from server.io.json_out import write_json

        write_json(run_loco_benchmark(args.motions, **given(
            args, duration_s="duration", timestep="timestep", model="model")), args.json)
        return 0

    loco.set_defaults(run=run_loco)


def _add_bench_scenes(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser("scenes", help="the loop's tick time and real-time factor in each "
                           "task scene, against the empty scene")
    from sim.scenes import SCENES

    p.add_argument("--scenes", nargs="+", metavar="SCENE", choices=list(SCENES),
                   help=f"scenes to run: {', '.join(SCENES)} (default all)")
    p.add_argument("--policy", default="ik")
    p.add_argument("--duration", type=float, default=10.0, help="simulated s per run")
    p.add_argument("--repeats", type=int, default=2, help="interleaved runs per scene")
    p.add_argument("--json", default="-", metavar="FILE", help="where to write ('-': stdout)")

    def run(args) -> int:
        from server.bench.scene_bench import run_scene_benchmark
        from server.io.json_out import write_json

        write_json(run_scene_benchmark(args.scenes, args.policy, args.duration, args.repeats),
                   args.json)
        return 0

    p.set_defaults(run=run)


def _add_bench_server(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser("server", help="real-time factor, latency and memory of the server")
    p.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    p.add_argument("--duration", type=float, help="seconds per run")
    p.add_argument("--memory-minutes", type=float,
                   help="also run this many minutes in real time, sampling resident memory")

    def run(args: argparse.Namespace) -> int:
        from server.bench.server_bench import run_server_benchmark
        from server.io.json_out import write_json

        write_json(run_server_benchmark(**given(args, duration_s="duration",
                                                memory_minutes="memory_minutes")), args.json)
        return 0

    p.set_defaults(run=run)
    _add_bench_console(benches)


def _add_bench_ingest(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser("ingest", help="input frame decode cost and zenoh loopback latency")
    p.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    p.add_argument("--frames", type=int, help="frames to decode per style")
    p.add_argument("--latency-s", type=float,
                   help="seconds of 120 Hz stream per latency test (0 skips them)")
    p.add_argument("--no-cross-process", action="store_true",
                   help="skip the latency test with the publisher in a child process")

    def run(args: argparse.Namespace) -> int:
        from server.bench.ingest_bench import run_ingest_benchmark
        from server.io.json_out import write_json

        write_json(run_ingest_benchmark(**given(args, frames="frames", latency_s="latency_s"),
                                        cross_process=not args.no_cross_process), args.json)
        return 0

    p.set_defaults(run=run)


def _add_bench_console(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser("console", help="loop real time with and without the console open "
                                           "in a headless browser")
    p.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    p.add_argument("--duration", type=float, help="seconds per phase")
    p.add_argument("--timestep", type=float, help="physics step dt_sim in s")
    p.add_argument("--events-only", action="store_true",
                   help="only the page loads and policy switches (missed deadlines during each)")

    def run(args: argparse.Namespace) -> int:
        from server.bench.console_bench import run_console_benchmark
        from server.io.json_out import write_json

        write_json(run_console_benchmark(events_only=args.events_only,
                                         **given(args, duration_s="duration",
                                                 timestep="timestep")), args.json)
        return 0

    p.set_defaults(run=run)


# Commands whose options are generated from their config dataclasses (server/cli/generate.py):
# name -> (help, module whose `main(argv) -> int` runs it). Imported only when run, so
# `extremcontrol --help` loads none of them.
GENERATED: dict[str, tuple[str, str]] = {
    "serve": ("run the teleoperation server (console + API), or --headless with a report",
              "server.cli.serve_command"),
    "stand": ("headless G1 standing under the PD law, state each second",
              "server.cli.stand_command"),
    "publish": ("reference publisher: a synthetic or replayed operator streaming poses over "
                "zenoh", "server.cli.publish_command"),
    "bridge": ("device bridges (optitrack, steamvr-udp, openvr, pico): a device's stream to wire "
               "format v1 over zenoh", "server.cli.bridge_command"),
    "train": ("train a learned policy (student: loco-ik seeing ahead, distilled by DAgger; "
              "average: the mean of its iterates)",
              "server.cli.train_command"),
}


def _add_generated(commands: argparse._SubParsersAction) -> None:
    # Listed here for `extremcontrol --help`; `main` hands their arguments to their module.
    for name, (text, _module) in GENERATED.items():
        commands.add_parser(name, help=text, add_help=False)


_COMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_generated, add_calibrate_impedance, add_experiment, add_export, add_episodes,
    add_replay_compare, add_router, _add_bench)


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
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in GENERATED:
        command = argv[0]

        def run() -> int:
            return importlib.import_module(GENERATED[command][1]).main(argv[1:])
    else:
        args = build_parser().parse_args(argv)
        command = args.command

        def run() -> int:
            return args.run(args)
    try:
        return run()
    except (UsageError, *_USER_ERRORS) as exc:
        print(f"extremcontrol {command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
