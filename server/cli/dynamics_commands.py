"""Commands of the dynamics experiments: `calibrate-impedance`, `experiment delay`,
`bench impedance` (registered in `server.cli.main`).

Outputs are written only when a run finishes, each through a temporary file and an atomic
rename, so Ctrl-C never leaves a half-written file.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from server.cli.generate import given
from server.cli.optical_flow_command import add_optical_flow


def _fmt(value: float) -> str:
    return f"{value:g}"


def add_calibrate_impedance(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "calibrate-impedance",
        help="whole-body impedance calibration of the fixed-base G1 -> gains file",
        description="Measure every joint's effective inertia M_eff from its free oscillation "
                    "with the neighbours under PD (paper Sec. III-A) and write kp = M ω_n², "
                    "kd = 2 ζ M ω_n per joint.")
    p.add_argument("--omega-n", type=float, nargs="+", metavar="W",
                   help="natural frequency in rad/s (several: one gains file each)")
    p.add_argument("--zeta", type=float, help="damping ratio")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="gains file to write, for a single ω_n (default: "
                        "OUT_DIR/g1_omega<ω_n>_zeta<ζ>.json)")
    p.add_argument("--out-dir", default=".", metavar="DIR",
                   help="folder of the gains files when --out is not given")
    p.add_argument("--plot", default=None, metavar="FILE", help="convergence plot (PNG)")
    p.add_argument("--environments", type=int, help="parallel rollouts per joint")
    p.add_argument("--seed", type=int, help="seed of the random initial gains")
    p.add_argument("--starts", type=int, default=1,
                   help="calibrations from different random initial gains (seeds seed, "
                        "seed+1, ..., continuing over the ω_n values); the first one's gains "
                        "are written, all are plotted")
    p.add_argument("--max-sweeps", type=int)
    p.add_argument("--tolerance", type=float,
                   help="converged when no M_eff changes by more than this fraction")
    p.add_argument("--json", default=None, metavar="FILE",
                   help="also write a summary (per joint, timing) as JSON ('-' for stdout)")

    def run(args: argparse.Namespace) -> int:
        from server.bench.impedance_bench import impedance_summary
        from server.io.json_out import write_json
        from sim.impedance import (
            ImpedanceCalibrationCfg,
            calibrate_impedance,
            gains_from_calibration,
            save_gains,
        )
        from sim.plots import plot_calibration

        # Unset options keep ImpedanceCalibrationCfg's defaults.
        base = dataclasses.replace(ImpedanceCalibrationCfg(), **given(
            args, zeta="zeta", environments="environments", seed="seed",
            max_sweeps="max_sweeps", tolerance="tolerance"))
        omega_ns = args.omega_n or [base.omega_n]
        if args.starts < 1:
            raise ValueError("--starts must be at least 1")
        if args.out and len(omega_ns) > 1:
            raise ValueError("--out names one file; with several --omega-n use --out-dir")
        results, written = [], {}
        for w, omega_n in enumerate(omega_ns):
            for k in range(args.starts):
                cfg = dataclasses.replace(base, omega_n=omega_n,
                                          seed=base.seed + w * args.starts + k)
                results.append(calibrate_impedance(cfg, progress=True))
            name = f"g1_omega{_fmt(omega_n)}_zeta{_fmt(base.zeta)}.json"
            written[omega_n] = (results[-args.starts], args.out or str(Path(args.out_dir) / name))
        # Everything is computed before anything is written: Ctrl-C leaves no partial set.
        for result, out in written.values():
            save_gains(gains_from_calibration(result), out)
        if args.plot:
            plot_calibration(results, args.plot)
        summary = impedance_summary(results)
        for result, out in written.values():
            _print_calibration(impedance_summary([result]), out)
        for c in summary["calibrations"]:
            state = "converged" if c["converged"] else "NOT converged"
            print(f"ω_n {c['omega_n']:g}, seed {c['seed']}: {state} after {c['sweeps']} sweeps, "
                  f"{c['wall_time_s']:.1f} s ({c['steps']} physics steps)")
        if args.json:
            write_json(summary, args.json)
        return 0

    p.set_defaults(run=run)


def _print_calibration(summary: dict, out: str) -> None:
    first = summary["calibrations"][0]
    print(f"{'joint':28s} {'diagonal':>10s} {'M_eff':>10s} {'ratio':>6s} {'kp':>8s} {'kd':>8s}")
    for name, joint in first["joints"].items():
        print(f"{name:28s} {joint['diagonal']:10.5f} {joint['m_eff']:10.5f} "
              f"{joint['m_eff'] / joint['diagonal']:6.3f} {joint['kp']:8.3f} {joint['kd']:8.4f}")
    print(f"wrote {out} (ω_n = {first['omega_n']:g}, ζ = {first['zeta']:g}, seed {first['seed']})")


def _add_delay(experiments: argparse._SubParsersAction) -> None:
    p = experiments.add_parser(
        "delay", help="tracking delay against the feedforward ratio η (paper Sec. VI-B)",
        description="A sine target on one joint of the fixed-base G1, η from 0 to 1, several "
                    "ω_n, targets every step and held at 50 Hz; measured delay next to theory.")
    p.add_argument("--joint", help="the joint driven by the sine")
    p.add_argument("--json", default=None, metavar="FILE",
                   help="rows as JSON ('-' for stdout; default: print a table)")
    p.add_argument("--plot", default=None, metavar="FILE", help="delay plot (PNG)")
    p.add_argument("--omega-n", type=float, nargs="+", metavar="W",
                   help="natural frequencies in rad/s")
    p.add_argument("--eta", type=float, nargs="+", default=None, metavar="ETA",
                   help="feedforward ratios (default: 0, 0.1, ..., 1)")
    p.add_argument("--mode", nargs="+", choices=("continuous", "zoh"),
                   help="targets every step, held at 50 Hz, or both")
    p.add_argument("--inertia", choices=("calibrated", "diagonal"),
                   help="M_eff from the shipped gains file per ω_n, or the mass-matrix diagonal")
    p.add_argument("--gains", nargs="+", default=[], metavar="FILE",
                   help="gains files to use instead of the shipped ones (matched by ω_n)")

    def run(args: argparse.Namespace) -> int:
        from sim.delay_experiment import DelayExperimentCfg, run_delay_experiment, write_rows_json
        from sim.impedance import load_gains
        from sim.plots import plot_delay

        files = {load_gains(f, check_model=False).omega_n: f for f in args.gains}
        # Unset options keep DelayExperimentCfg's defaults.
        lists = {k: tuple(v) for k, v in given(args, omega_ns="omega_n", modes="mode",
                                                etas="eta").items()}
        cfg = DelayExperimentCfg(gains_files=files, **lists,
                                 **given(args, joint="joint", inertia="inertia"))
        rows = run_delay_experiment(cfg, progress=True)
        if args.plot:
            plot_delay(rows, args.plot)
        if args.json:
            write_rows_json(rows, args.json)
        if args.json != "-":
            _print_delay(rows)
        return 0

    p.set_defaults(run=run)


def _print_delay(rows: list[dict]) -> None:
    print(f"{'ω_n':>5s} {'mode':>10s} {'η':>4s} {'measured':>9s} {'theory':>8s} "
          f"{'2(1-η)/ω_n':>10s} {'|H|':>6s} {'v excess':>8s}   (delays in ms)")
    for r in rows:
        flag = " beyond bound" if r["beyond_bound"] else ""
        print(f"{r['omega_n']:5g} {r['mode']:>10s} {r['eta']:4.1f} {r['measured_delay_ms']:9.1f} "
              f"{r['theory_delay_ms']:8.1f} {r['approx_delay_ms']:10.1f} "
              f"{r['amplitude_ratio']:6.3f} {100 * r['velocity_excess']:7.2f}%{flag}")


def _add_latency_sweep(experiments: argparse._SubParsersAction) -> None:
    p = experiments.add_parser(
        "latency-sweep", help="the paper's latency table in simulation: end-to-end and control "
        "delay over eta, and the fit l_overall = a l_control + b")
    p.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    p.add_argument("--plot", default=None, metavar="FILE", help="PNG of the sweep")
    p.add_argument("--omega-n", type=float, help="natural frequency in rad/s")
    p.add_argument("--duration", type=float, help="simulated s per eta")
    p.add_argument("--policy", help="the policy (ik, loco-ik, checkpoint:PATH)")
    p.add_argument("--etas", type=float, nargs="*", help="feedforward ratios")

    def run(args: argparse.Namespace) -> int:
        from server.bench.latency_sweep import (
            LatencySweepCfg,
            plot_latency_sweep,
            run_latency_sweep,
        )
        from server.io.json_out import write_json

        # Unset options keep LatencySweepCfg's defaults.
        result = run_latency_sweep(LatencySweepCfg(
            **({"etas": tuple(args.etas)} if args.etas is not None else {}),
            **given(args, omega_n="omega_n", duration_s="duration", policy="policy")))
        if args.plot:
            plot_latency_sweep(result, args.plot)
        write_json(result, args.json)
        return 0

    p.set_defaults(run=run)


# Experiments under `extremcontrol experiment`; append new ones here.
EXPERIMENTS = (_add_delay, _add_latency_sweep, add_optical_flow)


def add_experiment(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("experiment", help="experiments on the model (see its commands)")
    experiments = p.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    for add in EXPERIMENTS:
        add(experiments)


def add_bench_impedance(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser(
        "impedance", help="wall time of calibrating all 29 joints and of the full delay sweep")
    p.add_argument("--json", default="-", metavar="FILE", help="output file, '-' for stdout")
    p.add_argument("--skip-calibration", action="store_true")
    p.add_argument("--skip-delay", action="store_true")

    def run(args: argparse.Namespace) -> int:
        from server.bench.impedance_bench import run_impedance_benchmark
        from server.io.json_out import write_json

        write_json(run_impedance_benchmark(calibration=not args.skip_calibration,
                                           delay=not args.skip_delay), args.json)
        return 0

    p.set_defaults(run=run)
