"""`extremcontrol bench loco-ik`: does the robot stay up, and how well does it follow?

Every synthetic motion (or the ones named) streamed into the server's own loop (`TeleopLoop`,
lock-step, policy `loco-ik` in free base: the product's gains from the calibrated inertias, its
coupling and gravity compensation), for `duration_s` each. The loop calibrates the mapping itself
1 s into the operator's calibration pose and teleoperates from then on. Per motion: whether it
fell, the lowest pelvis height, the pelvis E_pos, the hands' E_l_pos / E_l_rot (over the
teleoperated ticks), how often single support passed from one foot to the other, and the wall
time.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

if TYPE_CHECKING:
    from server.loop.teleop_loop import TeleopLoop
    from server.loop.tick_record import TickRecord


def support_switches(foot_forces: np.ndarray, threshold_n: float = 30.0) -> int:
    """How often single support passes from one foot to the other; foot_forces (N, 2) [N]."""
    contact = foot_forces > threshold_n
    single = contact[:, 0] ^ contact[:, 1]
    side = np.where(contact[:, 0], 1, -1)[single]
    return int(np.sum(side[1:] != side[:-1]))


@dataclass(frozen=True)
class MotionRun:
    """One synthetic motion through the loop, sampled at the start of every policy tick.

    Attributes:
        loop: The loop after the run (its report, tracking means and status stay readable).
        records: (N,) the loop's TickRecord of every tick.
        fell: The pelvis went below the fall height (the run stopped at that tick).
        wall_s: Wall time of the ticks [s].
    """

    loop: TeleopLoop
    records: list[TickRecord]
    fell: bool
    wall_s: float

    @property
    def simulated_s(self) -> float:
        """Simulated time the run covered [s]."""
        return len(self.records) * self.loop.cfg.policy_period_s

    @property
    def pelvis_height_min_m(self) -> float:
        """Lowest pelvis height at the end of any tick [m]."""
        return self.loop.pelvis_height_min_m

    @property
    def foot_forces(self) -> np.ndarray:
        """(N, 2) vertical contact force on the left and right foot at every tick [N]."""
        return np.array([r.foot_forces for r in self.records]).reshape(-1, 2)

    def tracking_errors(self, links: list[str]):
        """`controller.tracking_errors` over the ticks the loop teleoperated (those with link
        targets), for `links`; None if there were none."""
        from controller import tracking_errors

        tracked = [r for r in self.records if r.target_positions is not None]
        if not tracked:
            return None
        return tracking_errors(*(np.array([getattr(r, k) for r in tracked]) for k in (
            "link_positions", "link_quats", "target_positions", "target_quats")), links=links)


def run_motion(motion: str, duration_s: float, timestep: float = 0.005, model: str = "ppo",
               fall_height_m: float = 0.3, progress: bool = False) -> MotionRun:
    """Stream the synthetic operator's `motion` into a lock-step `loco-ik` loop.

    Args:
        motion: One of the synthetic operator's MOTIONS.
        duration_s: Simulated time [s].
        timestep: Physics step [s].
        model: The locomotion network ("ppo", "fastsac" or an ONNX path).
        fall_height_m: Stop at the first tick that ends with the pelvis below this [m].
        progress: Show a progress bar on stderr.
    """
    from server.io.ingest import FrameStore
    from server.loop.teleop_loop import LoopCfg, TeleopLoop
    from server.operators.streams import SyntheticStream
    from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

    operator = SyntheticOperator(HumanBody(), MotionCfg(motion=motion))
    loop = TeleopLoop(LoopCfg(realtime=False, policy=f"loco-ik:{model}", timestep=timestep),
                      FrameStore(), stream=SyntheticStream(operator))
    records: list[TickRecord] = []
    loop.listeners.append(records.append)
    fell = False
    start = time.perf_counter()
    ticks = round(duration_s / loop.cfg.policy_period_s)
    for _ in tqdm(range(ticks), desc=motion, disable=not progress, file=sys.stderr, leave=False):
        loop.tick()
        if loop.pelvis_height_min_m < fall_height_m:
            fell = True
            break
    return MotionRun(loop=loop, records=records, fell=fell, wall_s=time.perf_counter() - start)


def run_loco_benchmark(motions: list[str] | None = None, duration_s: float = 120.0,
                       timestep: float = 0.005, model: str = "ppo",
                       progress: bool = True) -> dict[str, object]:
    """Run each motion; returns the JSON-ready result (errors are null for a motion that was
    never teleoperated, e.g. shorter than the loop's calibration delay)."""
    from server.operators.synthetic_operator import MOTIONS

    motions = list(MOTIONS) if not motions else motions
    unknown = sorted(set(motions) - set(MOTIONS))
    if unknown:
        raise ValueError(f"unknown motions {unknown}; choose from {', '.join(MOTIONS)}")
    results = {}
    for motion in tqdm(motions, desc="loco-ik", disable=not progress, file=sys.stderr):
        r = run_motion(motion, duration_s, timestep, model, progress=progress)
        pelvis = r.tracking_errors(["pelvis"])
        hands = r.tracking_errors(["left_hand", "right_hand"])
        results[motion] = {
            "fell": r.fell, "simulated_s": r.simulated_s,
            "pelvis_height_min_m": r.pelvis_height_min_m,
            "pelvis_E_pos_m": None if pelvis is None else pelvis.E_pos,
            "hands_E_l_pos_m": None if hands is None else hands.E_l_pos,
            "hands_E_l_rot_rad": None if hands is None else hands.E_l_rot,
            "support_switches": support_switches(r.foot_forces), "wall_s": r.wall_s,
        }
    return {"benchmark": "loco-ik", "model": model, "timestep_s": timestep,
            "duration_s": duration_s, "motions": results,
            "all_stayed_up": all(not v["fell"] and v["pelvis_height_min_m"] > 0.5
                                 for v in results.values())}
