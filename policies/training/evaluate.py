"""Does a trained student stay up? Run it by name (`student:PATH`) in the real loop.

The loop is built exactly as a user's would be (`TeleopLoop`, lock-step, the policy from the
registry), on a motion with its default parameters and no randomisation: what `--policy student`
does, on this motion, for `duration_s`.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from tqdm import tqdm

from policies.training.config import TrainCfg
from policies.training.motions import MotionSource
from policies.training.rollout import STREAM_HZ, make_loop

__all__ = ["stays_up"]


def stays_up(path, source: MotionSource, duration_s: float, cfg: TrainCfg,
             progress: bool = False) -> dict:
    """Run the student at `path` on `source` for `duration_s` (a clip: its own length).

    Returns: {"motion", "simulated_s", "pelvis_min_m", "stayed_up" (pelvis above
    `cfg.eval_height_m` throughout and no policy error), "policy_errors", "pelvis_E_pos_m",
    "hands_E_l_pos_m", "wall_s"}; errors are means over the ticks the loop teleoperated.
    """
    from controller import tracking_errors
    from server.operators.streams import SyntheticStream

    operator = source.operator(None)
    seconds = source.duration_s(operator, duration_s)
    loop = make_loop(cfg, SyntheticStream(operator, source="synthetic", rate_hz=STREAM_HZ),
                     policy=f"student:{path}")
    records: list = []
    loop.listeners.append(records.append)
    start = time.perf_counter()
    for _ in tqdm(range(round(seconds / loop.cfg.policy_period_s)), desc=f"  check {source.name}",
                  disable=not progress, file=sys.stderr, leave=False):
        loop.tick()
        if loop.pelvis_height_min_m < 0.3:  # down: the rest of the run says nothing more
            break
    tracked = [r for r in records if r.target_positions is not None]
    pelvis = hands = None
    if tracked:
        robot_p, robot_q, target_p, target_q = (
            np.array([getattr(r, k) for r in tracked]) for k in (
                "link_positions", "link_quats", "target_positions", "target_quats"))
        pelvis = tracking_errors(robot_p, robot_q, target_p, target_q, links=["pelvis"]).E_pos
        hands = tracking_errors(robot_p, robot_q, target_p, target_q,
                                links=["left_hand", "right_hand"]).E_l_pos
    low = float(loop.pelvis_height_min_m)
    return {"motion": source.name, "simulated_s": round(loop.ticks * loop.cfg.policy_period_s, 2),
            "pelvis_min_m": round(low, 3),
            "stayed_up": bool(low > cfg.eval_height_m and loop.policy_errors == 0),
            "policy_errors": loop.policy_errors,
            "pelvis_E_pos_m": None if pelvis is None else round(float(pelvis), 4),
            "hands_E_l_pos_m": None if hands is None else round(float(hands), 4),
            "wall_s": round(time.perf_counter() - start, 2)}
