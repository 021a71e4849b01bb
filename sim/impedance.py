"""Whole-body impedance calibration (paper Sec. III-A) on a fixed-base model.

Joints are processed one at a time from distal to proximal. For the joint under calibration the
damping is set to (near) zero and it is released from a small offset ``dq`` while every other
joint holds the pose under its current PD; E parallel rollouts use stiffnesses
``kp^(e) ~ U(0.5 kp, 1.5 kp)``. Each rollout's free oscillation gives a period ``P^(e)`` and
``M_eff^(e) = kp^(e) P^(e)^2 / (2 pi)^2``; their mean sets the joint's gains
``kp = M ω_n^2, kd = 2 ζ M ω_n``. Sweeps over all joints repeat until no ``M_eff`` changes by more
than a tolerance. ``M_eff`` is the inertia of the coupled mode, neighbours yielding included, not
the mass-matrix diagonal (which assumes them locked).

Choices the paper leaves open:

- Gravity is compensated exactly while measuring (body ``gravcomp`` on the fixed base, see
  `sim.pd_rollout`): at ω_n = 10 the elbow's kp is ~4 N m/rad and gravity's own stiffness about
  half that, which would bias the period.
- The joint under calibration gets ``kd = 0`` by default (``test_kd_fraction``); the coupled
  mode is damped through the neighbours anyway, and the period comes from a damped-mode fit
  (`sim.oscillation`), not from zero crossings, so no damping is needed to keep it clean.
- The factors ``kp^(e) / kp`` are stratified uniform draws made once per joint and reused every
  sweep, so each sweep is the same map of the gains and the iteration settles to a fixed point
  instead of jittering with fresh samples.
- With a fixed base the legs swing in the air: their ``M_eff`` does not include the stance
  (a foot on the ground makes the leg's effective inertia very different).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from tqdm import tqdm

from controller.gains import gains_from_impedance
from sim.errors import SimError
from sim.impedance_gains import (
    GainsFileError,
    ImpedanceGains,
    JointImpedance,
    default_gains_path,
    g1_model_identity,
    gains_for,
    load_gains,
    save_gains,
)
from sim.oscillation import dominant_mode
from sim.pd_rollout import PDRollout

__all__ = [
    "GainsFileError",
    "ImpedanceCalibration",
    "ImpedanceCalibrationCfg",
    "ImpedanceGains",
    "JointImpedance",
    "calibrate_impedance",
    "default_gains_path",
    "distal_to_proximal",
    "gains_for",
    "gains_from_calibration",
    "kp_factors",
    "load_gains",
    "measure_effective_inertia",
    "save_gains",
]

MAX_WINDOW_DOUBLINGS = 3
MAX_FIT_SAMPLES = 200  # longer windows are sampled more coarsely for the mode fit


@dataclass(kw_only=True)
class ImpedanceCalibrationCfg:
    """Attributes:
    omega_n: Target natural frequency in [rad/s].
    zeta: Target damping ratio.
    environments: Parallel rollouts E per joint.
    perturbation_rad: Initial offset dq of the joint under calibration in [rad].
    test_kd_fraction: Damping of the joint under calibration, as a fraction of its current kd.
    max_sweeps: Most sweeps over all joints.
    tolerance: Converged when no M_eff changes by more than this fraction in a sweep.
    init_spread: Random initial M_eff are log-uniform in [diag / spread, diag * spread] (used
        when no initial gains are given).
    seed: Seeds the initial gains and the kp^(e) factors.
    record_periods: Rollout length in expected periods (at the lowest kp^(e)); doubled
        automatically while a measured period is longer than the rollout.
    fit_sample_s: Sample period of the signal handed to the mode fit in [s] (coarser where a
        rollout would give more than MAX_FIT_SAMPLES samples).
    joints: Joints to calibrate (None: all); the others keep their initial gains.
    pose: Keyframe the model holds ("stand" for the G1).
    timestep: Physics step in [s] (for the G1 model).
    """

    omega_n: float = 10.0
    zeta: float = 1.0
    environments: int = 8
    perturbation_rad: float = 0.05
    test_kd_fraction: float = 0.0
    max_sweeps: int = 10
    tolerance: float = 0.01
    init_spread: float = 4.0
    seed: int = 0
    record_periods: float = 1.5
    fit_sample_s: float = 0.01
    joints: tuple[str, ...] | None = None
    pose: str = "stand"
    timestep: float = 0.001

    def __post_init__(self) -> None:
        if not (self.omega_n > 0 and self.zeta >= 0):
            raise ValueError(f"omega_n must be positive and zeta non-negative, got "
                             f"{self.omega_n}, {self.zeta}")
        if self.environments < 1 or self.max_sweeps < 1:
            raise ValueError("environments and max_sweeps must be at least 1")
        if not (0 < self.perturbation_rad <= 0.5):
            raise ValueError(f"perturbation_rad must be in (0, 0.5], got {self.perturbation_rad}")
        if not (0 <= self.test_kd_fraction < 1):
            raise ValueError(f"test_kd_fraction must be in [0, 1), got {self.test_kd_fraction}")
        if not (self.tolerance > 0 and self.init_spread >= 1 and self.record_periods >= 1):
            raise ValueError("tolerance must be positive, init_spread and record_periods >= 1")


@dataclass(frozen=True)
class ImpedanceCalibration:
    """The outcome of `calibrate_impedance`; arrays are in `joint_names` order.

    Attributes:
        cfg: The configuration it ran with.
        joint_names: All actuated joints.
        order: The calibrated joints, in processing order (distal to proximal).
        m_eff: (n,) calibrated effective inertia [kg m^2]; NaN for joints not calibrated.
        kp: (n,) stiffness [N m/rad] (initial gains for joints not calibrated).
        kd: (n,) damping [N m s/rad].
        diagonal: (n,) mass-matrix diagonal at the pose [kg m^2], for comparison.
        history_m_eff: (sweeps + 1, n) M_eff after each sweep; row 0 is the initial kp / ω_n^2.
        history_kp: (sweeps + 1, n) kp after each sweep; row 0 the initial gains.
        samples_kp: (n, E) the last sweep's kp^(e) per joint (NaN rows if not calibrated).
        samples_m_eff: (n, E) the M_eff^(e) measured with them.
        converged: Whether the tolerance was met within max_sweeps.
        steps: Physics steps simulated, all rollouts together.
        wall_time_s: Wall-clock time of the calibration [s].
    """

    cfg: ImpedanceCalibrationCfg
    joint_names: tuple[str, ...]
    order: tuple[str, ...]
    m_eff: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    diagonal: np.ndarray
    history_m_eff: np.ndarray
    history_kp: np.ndarray
    samples_kp: np.ndarray
    samples_m_eff: np.ndarray
    converged: bool
    steps: int
    wall_time_s: float = field(default=0.0)

    @property
    def sweeps(self) -> int:
        return self.history_m_eff.shape[0] - 1

    def joint(self, name: str) -> int:
        return self.joint_names.index(name)


def distal_to_proximal(model: mujoco.MjModel, joint_names: list[str] | tuple[str, ...],
                       ) -> list[str]:
    """Joints ordered deepest body first (stable), so every joint comes after its subtree's."""
    depth = np.zeros(model.nbody, dtype=int)
    for body in range(1, model.nbody):  # parents precede children in MuJoCo's body order
        depth[body] = depth[model.body_parentid[body]] + 1
    joint_depth = {n: depth[model.jnt_bodyid[model.joint(n).id]] for n in joint_names}
    return sorted(joint_names, key=lambda n: -joint_depth[n])


def kp_factors(seed: int, joint_index: int, environments: int) -> np.ndarray:
    """Stratified U(0.5, 1.5) draws for one joint: one per interval of width 1/E, shuffled."""
    rng = np.random.default_rng([seed, joint_index])
    factors = 0.5 + (np.arange(environments) + rng.uniform(size=environments)) / environments
    return rng.permutation(factors)


def measure_effective_inertia(rollout: PDRollout, kp: np.ndarray, kd: np.ndarray, joint: int,
                              kp_samples: np.ndarray, kd_test: float,
                              cfg: ImpedanceCalibrationCfg, prior_inertia: float,
                              ) -> tuple[np.ndarray, int]:
    """One joint's M_eff^(e) = kp^(e) P^(e)^2 / (2 pi)^2 from E free oscillations.

    Args:
        rollout: The model to roll out.
        kp, kd: (n,) current gains of every joint.
        joint: Index of the joint under calibration.
        kp_samples: (E,) its stiffness in each rollout [N m/rad].
        kd_test: Its damping in every rollout [N m s/rad].
        cfg: Perturbation, rollout length and fit sampling.
        prior_inertia: A generous guess of the inertia [kg m^2], only to choose the rollout
            length (which doubles, up to three times, if the measured period does not fit).

    Returns:
        (E,) effective inertias [kg m^2], and the physics steps simulated.
    """
    e = len(kp_samples)
    gains_kp = np.tile(kp, (e, 1))
    gains_kd = np.tile(kd, (e, 1))
    gains_kp[:, joint] = kp_samples
    gains_kd[:, joint] = kd_test
    q_init = np.tile(rollout.q0, (e, 1))
    q_init[:, joint] += cfg.perturbation_rad
    ctrl = rollout.q0[None, None, :].repeat(e, axis=0)
    window_s = cfg.record_periods * 2.0 * np.pi * np.sqrt(prior_inertia / kp_samples.min())
    steps = 0
    for _ in range(MAX_WINDOW_DOUBLINGS + 1):
        decimation = max(1, round(cfg.fit_sample_s / rollout.timestep),
                         -(-round(window_s / rollout.timestep) // MAX_FIT_SAMPLES))
        nstep = max(round(window_s / rollout.timestep), 12 * decimation)
        q, _ = rollout.run(gains_kp, gains_kd, ctrl, nstep, q_init=q_init)
        steps += e * nstep
        deviation = q[:, ::decimation, joint] - rollout.q0[joint]
        try:
            modes = [dominant_mode(x, decimation * rollout.timestep) for x in deviation]
        except SimError:
            modes = None
        if modes is not None and all(m.period_s <= window_s for m in modes):
            omega_d = np.array([m.omega_d for m in modes])
            return kp_samples / omega_d**2, steps
        window_s *= 2.0
    raise SimError(f"joint {rollout.joint_names[joint]!r} shows no clear oscillation within "
                   f"{window_s / 2:.1f} s; its neighbours may be too soft or the model unstable")


def calibrate_impedance(cfg: ImpedanceCalibrationCfg | None = None,
                        rollout: PDRollout | None = None,
                        initial_gains: tuple[np.ndarray, np.ndarray] | None = None,
                        progress: bool = False) -> ImpedanceCalibration:
    """Run the calibration.

    Args:
        cfg: What to run (defaults: ω_n = 10, ζ = 1, all joints).
        rollout: The model; the fixed-base G1 in `cfg.pose` if None.
        initial_gains: (kp, kd), each (n,), to start from; random gains from the mass-matrix
            diagonal (`cfg.init_spread`, `cfg.seed`) if None.
        progress: Show a progress bar on stderr.
    """
    cfg = cfg or ImpedanceCalibrationCfg()
    started = time.perf_counter()
    own_rollout = rollout is None
    rollout = rollout or PDRollout.g1(cfg.timestep, cfg.pose)
    try:
        return _calibrate(cfg, rollout, initial_gains, progress, started)
    finally:
        if own_rollout:
            rollout.close()


def _calibrate(cfg, rollout, initial_gains, progress, started) -> ImpedanceCalibration:
    names = tuple(rollout.joint_names)
    n = len(names)
    for name in cfg.joints or ():
        rollout.joint_index(name)
    order = distal_to_proximal(rollout.model, list(cfg.joints or names))
    index = [names.index(j) for j in order]
    diagonal = rollout.mass_matrix_diagonal()
    if initial_gains is None:
        rng = np.random.default_rng(cfg.seed)
        spread = np.log(cfg.init_spread)
        m_init = diagonal * np.exp(rng.uniform(-spread, spread, n))
        kp, kd = gains_from_impedance(m_init, cfg.omega_n, cfg.zeta)
    else:
        kp, kd = (np.array(g, dtype=float) for g in initial_gains)
        if kp.shape != (n,) or kd.shape != (n,):
            raise SimError(f"initial gains must have shape ({n},), got {kp.shape}, {kd.shape}")
    m_eff = kp / cfg.omega_n**2
    history_m, history_kp = [np.where(np.isin(np.arange(n), index), m_eff, np.nan)], [kp.copy()]
    factors = {j: kp_factors(cfg.seed, j, cfg.environments) for j in index}
    samples_kp = np.full((n, cfg.environments), np.nan)
    samples_m = np.full((n, cfg.environments), np.nan)
    steps, converged = 0, False
    bar = tqdm(total=cfg.max_sweeps * len(index), desc="impedance calibration", unit="joint",
               disable=not progress, file=sys.stderr, leave=False)
    try:
        for sweep in range(cfg.max_sweeps):
            previous = m_eff.copy()
            for j in index:
                kp_e = kp[j] * factors[j]
                kd_test = cfg.test_kd_fraction * kd[j]
                # Before the first measurement only the locked-neighbour inertia is known.
                prior = 1.5 * diagonal[j] if sweep == 0 else 1.1 * m_eff[j]
                m_e, used = measure_effective_inertia(rollout, kp, kd, j, kp_e, kd_test, cfg,
                                                      prior_inertia=prior)
                steps += used
                samples_kp[j], samples_m[j] = kp_e, m_e
                m_eff[j] = m_e.mean()
                kp[j], kd[j] = gains_from_impedance(m_eff[j], cfg.omega_n, cfg.zeta)
                bar.update()
            history_m.append(np.where(np.isin(np.arange(n), index), m_eff, np.nan))
            history_kp.append(kp.copy())
            change = float(np.max(np.abs(m_eff[index] / previous[index] - 1.0)))
            bar.set_postfix(sweep=sweep + 1, change=f"{change:.2%}")
            if change < cfg.tolerance:
                converged = True
                break
    finally:
        bar.close()
    calibrated = np.isin(np.arange(n), index)
    return ImpedanceCalibration(
        cfg=cfg, joint_names=names, order=tuple(order),
        m_eff=np.where(calibrated, m_eff, np.nan), kp=kp, kd=kd, diagonal=diagonal,
        history_m_eff=np.array(history_m), history_kp=np.array(history_kp),
        samples_kp=samples_kp, samples_m_eff=samples_m, converged=converged, steps=steps,
        wall_time_s=time.perf_counter() - started)


def gains_from_calibration(calibration: ImpedanceCalibration,
                           model_identity: dict[str, object] | None = None) -> ImpedanceGains:
    """The gains file content of a calibration of every joint.

    Args:
        calibration: From `calibrate_impedance` on all joints.
        model_identity: The model's identity; the G1's (`g1_model_identity`) if None.
    """
    if np.any(np.isnan(calibration.m_eff)):
        missing = [n for n, m in zip(calibration.joint_names, calibration.m_eff, strict=True)
                   if np.isnan(m)]
        raise SimError(f"a gains file needs every joint calibrated; missing {', '.join(missing)}")
    cfg = calibration.cfg
    identity = model_identity or g1_model_identity(cfg.pose, cfg.timestep)
    joints = {n: JointImpedance(float(m), float(p), float(d)) for n, m, p, d in zip(
        calibration.joint_names, calibration.m_eff, calibration.kp, calibration.kd, strict=True)}
    procedure = {
        "method": "whole-body impedance calibration (paper Sec. III-A), distal to proximal",
        "environments": cfg.environments, "perturbation_rad": cfg.perturbation_rad,
        "test_kd_fraction": cfg.test_kd_fraction, "tolerance": cfg.tolerance,
        "sweeps": calibration.sweeps, "converged": calibration.converged, "seed": cfg.seed,
        "init_spread": cfg.init_spread, "gravity_compensated": True,
        "order": list(calibration.order),
    }
    return ImpedanceGains(joints=joints, omega_n=cfg.omega_n, zeta=cfg.zeta, model=identity,
                          procedure=procedure)
