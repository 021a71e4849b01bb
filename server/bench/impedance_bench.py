"""`extremcontrol bench impedance`: wall time of the calibration and of the delay sweep.

Both run as the commands do (defaults: all 29 joints at ω_n = 10, ζ = 1 from random initial
gains; the full η × ω_n × mode sweep). CPU time and the load average are reported too, since
the rollouts use every core and other processes on the machine slow them down.
"""

from __future__ import annotations

import os
import time

import numpy as np


def impedance_summary(results) -> dict[str, object]:
    """JSON-ready summary of `ImpedanceCalibration`s (per joint for each, and timing)."""
    out = []
    for r in results:
        joints = {n: {"m_eff": float(r.m_eff[i]), "diagonal": float(r.diagonal[i]),
                      "kp": float(r.kp[i]), "kd": float(r.kd[i])}
                  for i, n in enumerate(r.joint_names) if np.isfinite(r.m_eff[i])}
        out.append({"seed": r.cfg.seed, "omega_n": r.cfg.omega_n, "zeta": r.cfg.zeta,
                    "converged": r.converged, "sweeps": r.sweeps, "steps": r.steps,
                    "wall_time_s": r.wall_time_s, "joints": joints})
    return {"calibrations": out}


def _timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    value = fn()
    return value, time.perf_counter() - wall, time.process_time() - cpu


def run_impedance_benchmark(calibration: bool = True, delay: bool = True) -> dict[str, object]:
    """Run and time both jobs; returns the JSON-ready result."""
    from server.bench.mapping_bench import machine_info
    from sim.delay_experiment import DelayExperimentCfg, run_delay_experiment
    from sim.impedance import ImpedanceCalibrationCfg, calibrate_impedance

    result: dict[str, object] = {"benchmark": "impedance", "target_s": 60.0,
                                 "load_average_before": list(os.getloadavg())}
    if calibration:
        cfg = ImpedanceCalibrationCfg()
        calib, wall, cpu = _timed(lambda: calibrate_impedance(cfg))
        elbow, hip = calib.joint("left_elbow_joint"), calib.joint("left_hip_pitch_joint")
        result["calibration"] = {
            "wall_s": wall, "cpu_s": cpu, "joints": len(calib.order), "sweeps": calib.sweeps,
            "converged": calib.converged, "physics_steps": calib.steps,
            "us_per_step": 1e6 * wall / calib.steps, "environments": cfg.environments,
            "omega_n": cfg.omega_n, "zeta": cfg.zeta,
            "left_elbow_m_eff": float(calib.m_eff[elbow]),
            "left_elbow_diagonal": float(calib.diagonal[elbow]),
            "left_hip_pitch_m_eff": float(calib.m_eff[hip]),
            "left_hip_pitch_diagonal": float(calib.diagonal[hip]),
        }
    if delay:
        cfg = DelayExperimentCfg()
        rows, wall, cpu = _timed(lambda: run_delay_experiment(cfg))
        result["delay_sweep"] = {"wall_s": wall, "cpu_s": cpu, "rows": len(rows),
                                 "omega_ns": list(cfg.omega_ns), "etas": list(cfg.etas),
                                 "modes": list(cfg.modes), "inertia": cfg.inertia}
    result["load_average_after"] = list(os.getloadavg())
    result["machine"] = machine_info()
    return result
