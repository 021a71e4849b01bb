"""`extremcontrol serve`: the teleoperation server, interactive or headless."""

from __future__ import annotations

import argparse
from pathlib import Path

from server.errors import ServerError

MOTIONS_HELP = "calibration, reciprocate, reach, squat, step, walk, turn, walk_turn"


def add_serve(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("serve", help="run the teleoperation server (console + API)",
                            description="Run the G1 teleoperation server.")
    p.add_argument("--headless", action="store_true",
                   help="no console or API: run --duration seconds and write --report")
    p.add_argument("--fast", action="store_true",
                   help="lock-step on simulated time, as fast as the CPU allows (headless)")
    p.add_argument("--duration", type=float, default=20.0, help="headless run length in s")
    p.add_argument("--report", default=None, metavar="FILE", help="report JSON ('-': stdout)")
    p.add_argument("--source", default="synthetic",
                   help="synthetic | replay:FILE | the name of a source published over zenoh")
    p.add_argument("--motion", default="reciprocate", help=f"synthetic motion: {MOTIONS_HELP}")
    p.add_argument("--frequency", type=float, default=0.5, help="synthetic motion frequency Hz")
    p.add_argument("--amplitude", type=float, default=0.1, help="reciprocating amplitude in m")
    p.add_argument("--style", choices=("optitrack", "steamvr"), default="optitrack")
    p.add_argument("--operator-height", type=float, default=1.75, help="synthetic operator m")
    p.add_argument("--arm-length", type=float, default=None, help="synthetic operator arm m")
    p.add_argument("--stream-hz", type=float, default=120.0, help="synthetic stream rate")
    p.add_argument("--policy", default="ik", help="ik | loco-ik | checkpoint:PATH")
    p.add_argument("--base-mode", choices=("free", "fixed", "harness"), default=None)
    p.add_argument("--eta", type=float, default=0.9, help="velocity feedforward ratio")
    p.add_argument("--omega-n", type=float, default=10.0, help="natural frequency in rad/s")
    p.add_argument("--policy-hz", type=float, default=50.0)
    p.add_argument("--timestep", type=float, default=0.001, help="physics step dt_sim in s")
    p.add_argument("--no-gravity-compensation", action="store_true")
    p.add_argument("--no-coupling-compensation", action="store_true",
                   help="no inertial coupling torque on the joints an IK policy drives")
    p.add_argument("--gains", default=None, metavar="FILE",
                   help="impedance gains file (default: the shipped omega_n = 10 calibration)")
    p.add_argument("--calibration", default=None, metavar="FILE", help="load this calibration")
    p.add_argument("--zenoh-config", default=None, metavar="FILE", help="zenoh JSON5 config")
    p.add_argument("--listen", nargs="*", default=None, metavar="ENDPOINT",
                   help="zenoh listen endpoints (default tcp/127.0.0.1:7447)")
    p.add_argument("--connect", nargs="*", default=None, metavar="ENDPOINT",
                   help="zenoh endpoints to connect to (a router or remote peers)")
    p.add_argument("--host", default="127.0.0.1", help="interface for the console and API")
    p.add_argument("--port", type=int, default=8080, help="console port")
    p.add_argument("--api-port", type=int, default=8081, help="control API port")
    p.add_argument("--expose", action="store_true", help="allow a non-loopback --host")
    p.add_argument("--token", default=None, help="API bearer token when exposed")
    p.add_argument("--no-console", action="store_true", help="API only")
    p.add_argument("--rt-priority", type=int, default=20, metavar="N",
                   help="SCHED_FIFO priority of the loop thread, the server's other threads one "
                        "below, where permitted (0: normal scheduling; not used with --headless)")
    p.add_argument("--data-dir", default="data", help="calibrations, episodes, reports")
    p.set_defaults(run=run_serve)


def _configs(args: argparse.Namespace):
    from server.app.headless import HeadlessCfg, OperatorCfg
    from server.io.zenoh_config import ZenohCfg
    from server.loop.teleop_loop import LoopCfg
    from server.operators.synthetic_operator import HumanBody, MotionCfg

    loop = LoopCfg(timestep=args.timestep, policy_hz=args.policy_hz, policy=args.policy,
                   base_mode=args.base_mode, source=args.source, omega_n=args.omega_n,
                   eta=args.eta, gravity_compensation=not args.no_gravity_compensation,
                   coupling_compensation=not args.no_coupling_compensation,
                   gains_file=args.gains,
                   realtime=not args.fast)
    operator = OperatorCfg(
        body=HumanBody(height_m=args.operator_height, arm_length_m=args.arm_length),
        motion=MotionCfg(motion=args.motion, frequency_hz=args.frequency,
                         amplitude_m=args.amplitude),
        style=args.style, rate_hz=args.stream_hz)
    zenoh = ZenohCfg(config_file=args.zenoh_config)
    if args.listen is not None:
        zenoh.listen = list(args.listen)
    if args.connect is not None:
        zenoh.connect = list(args.connect)
    return loop, operator, zenoh, HeadlessCfg


def run_serve(args: argparse.Namespace) -> int:
    loop, operator, zenoh, HeadlessCfg = _configs(args)
    if args.fast and not args.headless:
        raise ServerError("--fast runs on simulated time and needs --headless")
    if args.headless:
        from server.app.headless import run_headless
        from server.io.json_out import write_json

        cfg = HeadlessCfg(loop=loop, duration_s=args.duration, operator=operator, zenoh=zenoh)
        if args.calibration:
            cfg.calibration_file = args.calibration
        report = run_headless(cfg)
        write_json(report, args.report or "-")
        return 0
    from server.app.runtime import ServeCfg, TeleopServer
    from server.app.scheduling import check_priority

    try:
        check_priority(args.rt_priority)
    except ValueError as exc:
        raise ServerError(str(exc)) from None
    server = TeleopServer(ServeCfg(
        loop=loop, operator=operator, zenoh=zenoh, host=args.host, api_port=args.api_port,
        console_port=args.port, console=not args.no_console, expose=args.expose,
        token=args.token, data_dir=Path(args.data_dir), calibration_file=args.calibration,
        realtime_priority=args.rt_priority))
    server.start()
    try:
        server.serve_forever()
    finally:
        server.stop()
    return 0
