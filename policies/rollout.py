"""A minimal lock-step loop that runs one `Policy` on a `G1Sim`, for tests and experiments.

It does what the server's loop does, without threads, zenoh or pacing: physics every step, the
PD law every step (`controller.pd_torque`, velocity feedforward from the backward difference of
consecutive targets), the policy every `decimation` steps with its targets held in between,
gravity torque added where the policy's output asks for it. Joints the policy carries gains for
use them; the others get the impedance gains from omega_n (kp = M omega_n^2, kd = 2 zeta M
omega_n). Eta acts only where the policy's `feedforward_mask` allows.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from tqdm import tqdm

from controller.gains import gains_from_impedance
from controller.pd import pd_torque
from policies.base import Policy, PolicyInput, RobotState
from sim import g1
from sim.simulation import G1Sim

__all__ = ["RolloutCfg", "RolloutResult", "foot_contact_forces", "robot_state", "run_rollout"]

#: Targets at time t [s]: link positions (6, 3) [m] and quats (6, 4), world frame.
TargetFn = Callable[[float], tuple[np.ndarray, np.ndarray]]


@dataclass(kw_only=True)
class RolloutCfg:
    """Attributes:
    duration_s: Simulated time [s].
    omega_n: Natural frequency of joints without policy gains [rad/s].
    zeta: Their damping ratio.
    eta: Velocity feedforward ratio on the policy's feedforward joints.
    fall_height_m: Stop early when the pelvis drops below this [m].
    progress: Show a progress bar on stderr.
    """

    duration_s: float = 10.0
    omega_n: float = 10.0
    zeta: float = 1.0
    eta: float = 0.9
    fall_height_m: float = 0.3
    progress: bool = False


@dataclass(frozen=True)
class RolloutResult:
    """Per policy tick (N ticks), sampled right before the tick's policy call.

    Attributes:
        time_s: (N,) [s].
        link_positions, link_quats: (N, 6, 3), (N, 6, 4) robot links, world.
        target_positions, target_quats: (N, 6, 3), (N, 6, 4) the targets given to the policy.
        foot_forces: (N, 2) vertical contact force on the left and right foot [N].
        pelvis_height_min_m: Lowest pelvis height over every physics step [m].
        fell: The pelvis went below `fall_height_m` (the run stopped there).
        infos: The policy's `info` of each tick.
    """

    time_s: np.ndarray
    link_positions: np.ndarray
    link_quats: np.ndarray
    target_positions: np.ndarray
    target_quats: np.ndarray
    foot_forces: np.ndarray
    pelvis_height_min_m: float
    fell: bool
    infos: list[dict]


def foot_contact_forces(sim: G1Sim) -> np.ndarray:
    """(2,) normal contact force between the floor and the left / right foot [N]."""
    model, data = sim.model, sim.data
    out = np.zeros(2)
    if data.ncon == 0:
        return out
    bodies = model.geom_bodyid[data.contact.geom[: data.ncon]]  # (ncon, 2)
    on_floor = (bodies == 0).any(axis=1)  # body 0 is the world (the floor)
    wrench = np.zeros(6)
    for k, foot in enumerate(sim.tracked_body_ids[4:6]):
        for i in np.flatnonzero(on_floor & (bodies == foot).any(axis=1)):
            mujoco.mj_contactForce(model, data, int(i), wrench)
            out[k] += wrench[0]
    return out


def robot_state(sim: G1Sim) -> RobotState:
    """What the robot measures now, from the simulator."""
    pelvis_p, pelvis_q = sim.pelvis_pose()
    lin, ang = sim.pelvis_velocity()
    positions, quats = sim.link_poses()
    return RobotState(time_s=sim.time, q=sim.q, qd=sim.qd, pelvis_position=pelvis_p,
                      pelvis_quat=pelvis_q, pelvis_linear_velocity=lin,
                      pelvis_angular_velocity=ang, link_positions=positions, link_quats=quats,
                      foot_forces=foot_contact_forces(sim))


def run_rollout(sim: G1Sim, policy: Policy, targets: TargetFn,
                cfg: RolloutCfg | None = None) -> RolloutResult:
    """Run `policy` on `sim` from its current state for `cfg.duration_s`.

    Args:
        sim: The simulator, already reset to the start state.
        policy: The policy; `reset` is called here.
        targets: Link targets as a function of simulated time since the start [s].
        cfg: Loop settings.
    """
    cfg = cfg or RolloutCfg()
    n = len(sim.joint_names)
    if tuple(policy.joint_names) != tuple(sim.joint_names):
        raise ValueError("the policy's joint order differs from the simulator's")
    decimation = max(1, round(policy.policy_period_s / sim.timestep))
    period = decimation * sim.timestep
    kp, kd = gains_from_impedance(sim.joint_inertia_diagonal(), cfg.omega_n, cfg.zeta)
    if policy.gains is not None:
        mask = np.ones(n, bool) if policy.gain_mask is None else policy.gain_mask
        kp[mask], kd[mask] = policy.gains[0][mask], policy.gains[1][mask]
    ff = np.ones(n, bool) if policy.feedforward_mask is None else policy.feedforward_mask
    eta = np.where(ff, cfg.eta, 0.0)
    default = sim.pose_vector(g1.STANDING_POSE)

    start = sim.time
    state = robot_state(sim)
    policy.reset(state, default)
    ticks = int(round(cfg.duration_s / period))
    rec: dict[str, list] = {k: [] for k in ("t", "lp", "lq", "tp", "tq", "ff", "info")}
    q_target = prev_target = sim.q
    gravity_mask = np.zeros(n, bool)
    z_min, fell = np.inf, False
    for _ in tqdm(range(ticks), desc=policy.name, disable=not cfg.progress, file=sys.stderr,
                  leave=False):
        t = sim.time - start
        state = robot_state(sim)
        target_p, target_q = targets(t)
        out = policy.act(policy.observe(PolicyInput(state=state, target_positions=target_p,
                                                    target_quats=target_q,
                                                    policy_period_s=period)))
        prev_target, q_target = q_target, np.asarray(out.joint_targets, float)
        qd_target = (q_target - prev_target) / period
        if out.gravity_compensation is not None:
            gravity_mask = np.asarray(out.gravity_compensation, bool)
        rec["t"].append(t)
        rec["lp"].append(state.link_positions)
        rec["lq"].append(state.link_quats)
        rec["tp"].append(target_p)
        rec["tq"].append(target_q)
        rec["ff"].append(state.foot_forces)
        rec["info"].append(out.info)
        for _ in range(decimation):
            tau = pd_torque(sim.q, sim.qd, q_target, qd_target, kp, kd, eta, sim.effort_limit)
            if gravity_mask.any():
                tau[gravity_mask] += sim.gravity_torque()[gravity_mask]
            sim.step(tau)
            z_min = min(z_min, float(sim.pelvis_pose()[0][2]))
        if z_min < cfg.fall_height_m:
            fell = True
            break
    return RolloutResult(
        time_s=np.array(rec["t"]), link_positions=np.array(rec["lp"]),
        link_quats=np.array(rec["lq"]), target_positions=np.array(rec["tp"]),
        target_quats=np.array(rec["tq"]), foot_forces=np.array(rec["ff"]),
        pelvis_height_min_m=z_min, fell=fell, infos=rec["info"])
