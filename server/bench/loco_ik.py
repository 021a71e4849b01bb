"""`extremcontrol bench loco-ik`: does the robot stay up, and how well does it follow?

Every synthetic motion (or the ones named) through the Cartesian mapping into `loco-ik` in free
base, lock-step (`policies.rollout`), for `duration_s` each. Per motion: whether it fell, the
lowest pelvis height, the pelvis E_pos, the hands' E_l_pos / E_l_rot, how often single support
passed from one foot to the other, and the wall time.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from tqdm import tqdm


def support_switches(foot_forces: np.ndarray, threshold_n: float = 30.0) -> int:
    """How often single support passes from one foot to the other; foot_forces (N, 2) [N]."""
    contact = foot_forces > threshold_n
    single = contact[:, 0] ^ contact[:, 1]
    side = np.where(contact[:, 0], 1, -1)[single]
    return int(np.sum(side[1:] != side[:-1]))


def run_loco_benchmark(motions: list[str] | None = None, duration_s: float = 120.0,
                       timestep: float = 0.005, model: str = "ppo",
                       progress: bool = True) -> dict[str, object]:
    """Run each motion; returns the JSON-ready result."""
    from controller import CartesianMapping, calibrate, tracking_errors
    from policies.loco_ik import LocoIKCfg, LocoIKPolicy
    from policies.locomotion import LocomotionCfg
    from policies.rollout import RolloutCfg, run_rollout
    from server.operators.synthetic_operator import MOTIONS, HumanBody, MotionCfg, SyntheticOperator
    from sim import G1ModelCfg, G1Sim, robot_calibration_pose

    motions = list(MOTIONS) if not motions else motions
    unknown = sorted(set(motions) - set(MOTIONS))
    if unknown:
        raise ValueError(f"unknown motions {unknown}; choose from {', '.join(MOTIONS)}")
    robot = robot_calibration_pose()
    results = {}
    for motion in tqdm(motions, desc="loco-ik", disable=not progress, file=sys.stderr):
        sim = G1Sim(G1ModelCfg(base_mode="free", timestep=timestep))
        operator = SyntheticOperator(HumanBody(), MotionCfg(motion=motion))
        mapping = CartesianMapping(calibrate(*operator.link_poses(0.0), robot))
        policy = LocoIKPolicy(sim.joint_names,
                              cfg=LocoIKCfg(locomotion=LocomotionCfg(model=model)))
        start = time.perf_counter()
        r = run_rollout(sim, policy, lambda t, o=operator, m=mapping: m(*o.link_poses(t)),
                        RolloutCfg(duration_s=duration_s))
        wall = time.perf_counter() - start
        args = (r.link_positions, r.link_quats, r.target_positions, r.target_quats)
        pelvis = tracking_errors(*args, links=["pelvis"])
        hands = tracking_errors(*args, links=["left_hand", "right_hand"])
        results[motion] = {
            "fell": r.fell, "simulated_s": float(r.time_s[-1] + policy.policy_period_s),
            "pelvis_height_min_m": r.pelvis_height_min_m, "pelvis_E_pos_m": pelvis.E_pos,
            "hands_E_l_pos_m": hands.E_l_pos, "hands_E_l_rot_rad": hands.E_l_rot,
            "support_switches": support_switches(r.foot_forces), "wall_s": wall,
        }
    return {"benchmark": "loco-ik", "model": model, "timestep_s": timestep,
            "duration_s": duration_s, "motions": results,
            "all_stayed_up": all(not v["fell"] and v["pelvis_height_min_m"] > 0.5
                                 for v in results.values())}
