"""The feedforward-delay experiment (paper Sec. VI-B) on the fixed-base G1.

One joint (the elbow by default) tracks ``q_t = A sin(ω t)`` around the standing pose while every
other joint holds the pose under its own PD, gravity compensated, for η from 0 to 1 and several
ω_n, with targets updated every physics step ("continuous") or held at the policy rate ("zoh",
q̇_t from consecutive held targets). The delay is measured with the foundation's estimator
(`controller.delay.estimate_delay`, whole periods after settling) and set next to the exact
``-φ(ω)/ω`` of H(s), its first-order form ``2 (1 - η) / ω_n``, and for ZOH rows the discrete-time
prediction (`controller.theory.zoh_delay`). A ramp run per row gives the largest excess of the
joint velocity over the target velocity in steady state, which the paper's bound
``η <= 1 - ω_n Δt / 4`` is meant to keep small; next to it is the same number for a lone ideal
joint ``M q'' = τ`` under the same discrete scheme.

Every row runs in one batch inside MuJoCo (`sim.pd_rollout`); the trajectories equal those of
the Python torque loop `sim.joint_tracking.track_sine` (a test checks it).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

from controller.delay import estimate_delay, whole_periods
from controller.gains import gains_from_impedance
from controller.theory import (
    amplitude_ratio,
    delay_approx,
    delay_exact,
    eta_upper_bound,
    zoh_delay,
    zoh_response,
)
from sim.errors import SimError
from sim.impedance_gains import default_gains_path, load_gains, regenerate_command
from sim.joint_tracking import Signal, SineTrackingCfg, TargetMode, target_sequence
from sim.pd_rollout import PDRollout

InertiaSource = Literal["calibrated", "diagonal"]
ROW_FIELDS = ("joint", "omega_n", "eta", "mode", "measured_delay_ms", "theory_delay_ms",
              "approx_delay_ms", "amplitude_ratio", "velocity_excess")


def _default_etas() -> tuple[float, ...]:
    return tuple(round(0.1 * k, 1) for k in range(11))


@dataclass(kw_only=True)
class DelayExperimentCfg:
    """Attributes:
    joint: The joint under test.
    omega: Sine frequency in [rad/s].
    amplitude: Sine amplitude in [rad].
    omega_ns: Natural frequencies in [rad/s], one line each in the plot.
    etas: Feedforward ratios.
    modes: "continuous" and/or "zoh".
    zeta: Damping ratio.
    policy_period_s: Hold period of "zoh" targets in [s] (50 Hz).
    settle_s: Time skipped before measuring in [s].
    periods: Whole periods measured after settling.
    max_lag_s: Largest lag the estimator searches in [s].
    ramp_velocity: Velocity of the ramp run in [rad/s].
    ramp_duration_s: Length of the ramp run in [s] (centred on the pose).
    ramp_settle_s: Time before the velocity excess is measured in [s].
    inertia: "calibrated" (M_eff from a gains file) or "diagonal" (the mass-matrix diagonal
        at the pose).
    gains_files: ω_n -> gains file; where absent, the shipped ω_n = 10 file (with gravity
        compensated the closed loop only scales in time with ω_n, so M_eff does not depend on
        it; measured within 1% at ω_n = 5 and 15, see docs/dynamics.md).
    timestep: Physics step in [s].
    pose: Keyframe held by the other joints.
    """

    joint: str = "left_elbow_joint"
    omega: float = 3.14
    amplitude: float = 0.2
    omega_ns: tuple[float, ...] = (5.0, 10.0, 15.0)
    etas: tuple[float, ...] = field(default_factory=_default_etas)
    modes: tuple[TargetMode, ...] = ("continuous", "zoh")
    zeta: float = 1.0
    policy_period_s: float = 0.02
    settle_s: float = 2.0
    periods: int = 5
    max_lag_s: float = 0.6
    ramp_velocity: float = 0.2
    ramp_duration_s: float = 4.0
    ramp_settle_s: float = 2.5
    inertia: InertiaSource = "calibrated"
    gains_files: dict[float, str] = field(default_factory=dict)
    timestep: float = 0.001
    pose: str = "stand"

    def __post_init__(self) -> None:
        if not self.omega_ns or not self.etas or not self.modes:
            raise ValueError("omega_ns, etas and modes must not be empty")
        if any(m not in ("continuous", "zoh") for m in self.modes):
            raise ValueError(f"modes must be 'continuous' or 'zoh', got {self.modes}")
        if any(not 0.0 <= e <= 1.0 for e in self.etas):
            raise ValueError(f"every eta must lie in [0, 1], got {self.etas}")
        if self.inertia not in ("calibrated", "diagonal"):
            raise ValueError(f"inertia must be 'calibrated' or 'diagonal', got {self.inertia!r}")
        if not 0.0 < self.ramp_settle_s < self.ramp_duration_s:
            raise ValueError("ramp_settle_s must lie inside the ramp")

    @property
    def sine_duration_s(self) -> float:
        """Settling, the measured whole periods, and a margin."""
        return self.settle_s + self.periods * 2.0 * np.pi / self.omega + 0.2

    def tracking_cfg(self, omega_n: float, eta: float, mode: TargetMode,
                     signal: Signal = "sine") -> SineTrackingCfg:
        """The single-run configuration of one row."""
        duration = self.sine_duration_s if signal == "sine" else self.ramp_duration_s
        return SineTrackingCfg(joint=self.joint, omega=self.omega, amplitude=self.amplitude,
                               omega_n=omega_n, zeta=self.zeta, eta=eta, mode=mode,
                               policy_period_s=self.policy_period_s, duration_s=duration,
                               timestep=self.timestep, pose=self.pose, signal=signal,
                               ramp_velocity=self.ramp_velocity)


def experiment_inertia(cfg: DelayExperimentCfg, omega_n: float,
                       rollout: PDRollout) -> np.ndarray:
    """(n,) effective inertias [kg m^2] the gains at `omega_n` are computed from."""
    if cfg.inertia == "diagonal":
        return rollout.mass_matrix_diagonal()
    path = cfg.gains_files.get(omega_n) or default_gains_path(10.0, cfg.zeta)
    if not Path(path).is_file():
        raise SimError(f"no gains file for zeta = {cfg.zeta:g} (looked for {path}); make one "
                       f"with `{regenerate_command(10.0, cfg.zeta)}` or use --inertia diagonal")
    gains = load_gains(path, joint_names=rollout.joint_names)
    if abs(gains.zeta - cfg.zeta) > 1e-9:
        raise SimError(f"{path} was calibrated for zeta = {gains.zeta:g}, not {cfg.zeta:g}")
    return gains.m_eff(rollout.joint_names)


def _batch_ctrl(rollout: PDRollout, joint: int, runs: list[SineTrackingCfg], kp, kd):
    """Servo targets (B, nstep, n) with the feedforward folded in, and the start angles."""
    nstep = runs[0].steps()
    ctrl = np.tile(rollout.q0, (len(runs), nstep, 1))
    q_init = np.tile(rollout.q0, (len(runs), 1))
    for b, run in enumerate(runs):
        _, target, target_velocity = target_sequence(run)
        ctrl[b, :, joint] += target + run.eta * kd[b, joint] / kp[b, joint] * target_velocity
        q_init[b, joint] += target[0]
    return ctrl, q_init


def single_joint_ramp(run: SineTrackingCfg) -> np.ndarray:
    """Velocity [rad/s] of a lone joint ``M q'' = τ`` under the same law and targets.

    The same semi-implicit Euler step as MuJoCo's, with the gains of `run` (the inertia
    cancels: ``q'' = ω_n^2 (q_t - q) - 2 ζ ω_n (q' - η q'_t)``). Shape (run.steps() + 1,).
    """
    _, target, target_velocity = target_sequence(run)
    w, z, dt = run.omega_n, run.zeta, run.timestep
    q, v = target[0], 0.0
    velocity = np.empty(len(target) + 1)
    velocity[0] = v
    for k in range(len(target)):
        v += dt * (w * w * (target[k] - q) - 2.0 * z * w * (v - run.eta * target_velocity[k]))
        q += dt * v
        velocity[k + 1] = v
    return velocity


def _sine_fit_amplitude(signal: np.ndarray, t: np.ndarray, omega: float) -> float:
    basis = np.stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return float(np.hypot(coef[0], coef[1]))


def run_delay_experiment(cfg: DelayExperimentCfg | None = None,
                         rollout: PDRollout | None = None,
                         progress: bool = False) -> list[dict[str, object]]:
    """Run every (ω_n, mode, η) row; returns JSON-ready rows (see `ROW_FIELDS`, and more)."""
    cfg = cfg or DelayExperimentCfg()
    own = rollout is None
    rollout = rollout or PDRollout.g1(cfg.timestep, cfg.pose)
    try:
        return _run(cfg, rollout, progress)
    finally:
        if own:
            rollout.close()


def _run(cfg: DelayExperimentCfg, rollout: PDRollout, progress: bool) -> list[dict[str, object]]:
    joint = rollout.joint_index(cfg.joint)
    low, high = rollout.model.jnt_range[rollout.model.actuator_trnid[joint, 0]]
    half_ramp = 0.5 * cfg.ramp_velocity * cfg.ramp_duration_s
    q0 = rollout.q0[joint]
    if min(q0 - cfg.amplitude, q0 - half_ramp) < low or max(q0 + cfg.amplitude,
                                                              q0 + half_ramp) > high:
        raise SimError(f"the sine or the ramp leaves {cfg.joint}'s range [{low:g}, {high:g}] "
                       f"rad around the pose {q0:g}; reduce the amplitude or the ramp")
    rows: list[dict[str, object]] = []
    groups = [(w, m) for w in cfg.omega_ns for m in cfg.modes]
    bar = tqdm(total=len(groups), desc="delay experiment", unit="batch", disable=not progress,
               file=sys.stderr, leave=False)
    try:
        for omega_n, mode in groups:
            kp1, kd1 = gains_from_impedance(experiment_inertia(cfg, omega_n, rollout), omega_n,
                                            cfg.zeta)
            kp, kd = np.tile(kp1, (len(cfg.etas), 1)), np.tile(kd1, (len(cfg.etas), 1))
            sines = [cfg.tracking_cfg(omega_n, eta, mode) for eta in cfg.etas]
            ramps = [cfg.tracking_cfg(omega_n, eta, mode, "ramp") for eta in cfg.etas]
            rows.extend(_group_rows(cfg, rollout, joint, sines, ramps, kp, kd))
            bar.update()
    finally:
        bar.close()
    return rows


def _group_rows(cfg, rollout, joint, sines, ramps, kp, kd) -> list[dict[str, object]]:
    dt, q0 = cfg.timestep, rollout.q0[joint]
    ctrl, q_init = _batch_ctrl(rollout, joint, sines, kp, kd)
    q, _ = rollout.run(kp, kd, ctrl, sines[0].steps(), q_init=q_init, joints=[joint])
    ctrl, q_init = _batch_ctrl(rollout, joint, ramps, kp, kd)
    _, qd_ramp = rollout.run(kp, kd, ctrl, ramps[0].steps(), q_init=q_init, joints=[joint])
    n = sines[0].steps()
    window = whole_periods(n, dt, cfg.omega, settle_s=cfg.settle_s, min_periods=cfg.periods)
    t = np.arange(n)[window] * dt
    steady = slice(round(cfg.ramp_settle_s / dt), ramps[0].steps() + 1)
    rows = []
    for b, (sine, ramp) in enumerate(zip(sines, ramps, strict=True)):
        reference, _, _ = target_sequence(sine)
        position = q[b, :n, 0] - q0
        delay = estimate_delay(reference[window], position[window], dt, max_lag_s=cfg.max_lag_s)
        ratio = (_sine_fit_amplitude(position[window], t, cfg.omega)
                 / _sine_fit_amplitude(reference[window], t, cfg.omega))
        w, eta, z, period = sine.omega_n, sine.eta, cfg.zeta, cfg.policy_period_s
        exact = float(delay_exact(cfg.omega, w, eta, z))
        if sine.mode == "zoh":
            theory = float(zoh_delay(cfg.omega, w, eta, period, z))
            theory_ratio = float(np.abs(zoh_response(cfg.omega, w, eta, period, z)))
        else:
            theory, theory_ratio = exact, float(amplitude_ratio(cfg.omega, w, eta, z))
        excess = float(np.max(qd_ramp[b, steady, 0]) - cfg.ramp_velocity)
        ideal = float(np.max(single_joint_ramp(ramp)[steady]) - cfg.ramp_velocity)
        bound = float(eta_upper_bound(w, period, z))
        rows.append({
            "joint": cfg.joint, "omega_n": w, "zeta": z, "eta": eta, "mode": sine.mode,
            "inertia": cfg.inertia, "m_eff": float(kp[b, joint] / w**2),
            "measured_delay_ms": 1e3 * delay, "theory_delay_ms": 1e3 * theory,
            "exact_delay_ms": 1e3 * exact, "approx_delay_ms": 1e3 * float(delay_approx(w, eta, z)),
            "amplitude_ratio": ratio, "theory_amplitude_ratio": theory_ratio,
            "velocity_excess": excess / cfg.ramp_velocity,
            "velocity_excess_rad_s": excess,
            "ideal_velocity_excess": ideal / cfg.ramp_velocity,
            "eta_bound": bound, "beyond_bound": bool(eta > bound + 1e-12),
        })
    return rows


def write_rows_json(rows: list[dict[str, object]], path: str | os.PathLike) -> None:
    """Write the rows as a JSON list to `path`, or stdout for '-'; a file is replaced
    atomically."""
    text = json.dumps(rows, indent=1) + "\n"
    if str(path) == "-":
        sys.stdout.write(text)
        return
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)

