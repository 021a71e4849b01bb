"""`extremcontrol bench floor`: the options below the latency floor side by side (JSON, plot).

Registered in server/cli/main.py; the bench's imports happen only when it runs.
"""

from __future__ import annotations

import argparse

__all__ = ["add_bench_floor"]


def add_bench_floor(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser("floor", help="below the latency floor: stream-rate q̇_t, 100/200 Hz "
                           "policy, prediction horizons, against the default (lock-step)")
    p.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    p.add_argument("--plot", metavar="PNG", help="also plot end-to-end latency against hand "
                   "error over the prediction horizon")
    p.add_argument("--duration", type=float, default=14.0,
                   help="simulated s per synthetic run (a clip runs its own length)")
    p.add_argument("--motions", nargs="*", default=None,
                   help="synthetic motions and OMOMO clip names (default: reciprocate, reach "
                        "and the clips in data/clips/)")
    p.add_argument("--cases", nargs="*", default=None,
                   help="options to run (default: all; names as in the JSON's 'cases')")

    def run(args: argparse.Namespace) -> int:
        from server.bench.floor_bench import plot_floor, run_floor_benchmark
        from server.io.json_out import write_json

        result = run_floor_benchmark(args.motions, args.cases, duration_s=args.duration)
        write_json(result, args.json)
        if args.plot:
            plot_floor(result, args.plot)
        return 0

    p.set_defaults(run=run)
