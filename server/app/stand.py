"""`extremcontrol stand`: the G1 standing in MuJoCo under the feedforward PD law, headless.

The simplest complete job: physics every `timestep`, the PD law every step, the state printed once
a second. Arm gains come from the paper's impedance rule (kp = M ω_n², kd = 2 ζ M ω_n with M the
joint-space inertia diagonal) plus gravity compensation; a free-floating G1 under plain PD needs a
stiff stance, so legs and waist use the stance gains below (kp ≈ 200 was seen to hold, 40 falls).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from controller.gains import gains_from_impedance
from controller.pd import pd_torque
from sim import g1
from sim.model import BaseMode, G1ModelCfg
from sim.simulation import G1Sim


@dataclass(kw_only=True)
class StandCfg:
    """The standing job: base mode, physics step, gains and pacing.

    Attributes:
        duration_s: How long to run in simulated seconds; None runs until interrupted.
        base_mode: "free", "fixed" or "harness".
        timestep: Physics step in [s].
        omega_n: Natural frequency of the arm joints in [rad/s].
        zeta: Damping ratio of the arm joints.
        stance_kp: Stiffness of leg and waist joints in [N m/rad].
        stance_kd: Damping of leg and waist joints in [N m s/rad].
        realtime: Pace the simulation to the wall clock; False runs as fast as possible.
        print_period_s: Simulated seconds between status lines.
    """

    duration_s: float | None = None
    base_mode: BaseMode = "free"
    timestep: float = 0.001
    omega_n: float = 10.0
    zeta: float = 1.0
    stance_kp: float = 400.0
    stance_kd: float = 10.0
    realtime: bool = True
    print_period_s: float = 1.0


def stand_gains(sim: G1Sim, cfg: StandCfg) -> tuple[np.ndarray, np.ndarray]:
    """(kp, kd), each (29,), for holding the standing pose."""
    kp, kd = gains_from_impedance(sim.joint_inertia_diagonal(), cfg.omega_n, cfg.zeta)
    stance = np.array([g1.joint_group(n) != "arms" for n in sim.joint_names])
    kp[stance], kd[stance] = cfg.stance_kp, cfg.stance_kd
    return kp, kd


def run_stand(cfg: StandCfg, out: TextIO = sys.stdout) -> dict[str, float]:
    """Run the standing job; returns the final state summary."""
    sim = G1Sim(G1ModelCfg(base_mode=cfg.base_mode, timestep=cfg.timestep))
    q_stand = sim.pose_vector(g1.STANDING_POSE)
    kp, kd = stand_gains(sim, cfg)
    arms = np.array([g1.joint_group(n) == "arms" for n in sim.joint_names])
    zero = np.zeros_like(q_stand)
    steps_per_print = max(1, round(cfg.print_period_s / sim.timestep))
    total_steps = None if cfg.duration_s is None else round(cfg.duration_s / sim.timestep)
    print(f"G1 standing: base {cfg.base_mode}, dt {sim.timestep * 1e3:.1f} ms, arms at "
          f"ω_n {cfg.omega_n} rad/s, stance kp {cfg.stance_kp}. Ctrl-C stops.", file=out)

    wall_start = time.monotonic()
    chunk_start_wall, step = wall_start, 0
    summary: dict[str, float] = {}
    try:
        while total_steps is None or step < total_steps:
            torque = pd_torque(sim.q, sim.qd, q_stand, zero, kp, kd, 0.0, sim.effort_limit)
            torque[arms] += sim.gravity_torque()[arms]
            sim.step(torque)
            step += 1
            if cfg.realtime and step % 20 == 0:  # absolute deadlines, checked every 20 ms
                delay = wall_start + step * sim.timestep - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            if step % steps_per_print == 0:
                now = time.monotonic()
                position, _ = sim.pelvis_pose()
                summary = {
                    "time_s": sim.time,
                    "pelvis_height_m": float(position[2]),
                    "pelvis_drift_m": float(np.hypot(position[0], position[1])),
                    "max_joint_error_rad": float(np.abs(sim.q - q_stand).max()),
                    "rtf": steps_per_print * sim.timestep / max(now - chunk_start_wall, 1e-9),
                }
                chunk_start_wall = now
                print(f"t {summary['time_s']:7.2f} s  pelvis z {summary['pelvis_height_m']:.3f} m"
                      f"  drift {summary['pelvis_drift_m']:.3f} m  max |q-q0| "
                      f"{summary['max_joint_error_rad']:.3f} rad  rtf {summary['rtf']:.2f}",
                      file=out, flush=True)
    except KeyboardInterrupt:
        print("stopped", file=out)
    return summary
