"""`extremcontrol bench engage`: how violent engaging control is, with and without soft engage.

The scenario, in lock-step simulation (so both runs see exactly the same operator): the operator
reaches (the synthetic "reach" motion), the stream stops at `gap_start_s`, the robot goes to safe
hold and then blends to its damped default pose; the stream comes back at `gap_end_s` with the
operator's arms elsewhere, and the operator resumes (confirmed, past the engage gate). Over the
`window_s` after Resume the benchmark reports the peak joint speed, the peak torque (every physics
step, as a fraction of the joint's effort limit too) and the peak hand speed, once per
`engage_s` (0: today's one-tick engage).
"""

from __future__ import annotations

import numpy as np

from controller.links import LEFT_HAND, RIGHT_HAND

__all__ = ["GappedStream", "engage_run", "run_engage_benchmark"]


class GappedStream:
    """A stream with its messages captured in [gap_start_s, gap_end_s) left out (a streamer that
    stops and starts again with its operator elsewhere)."""

    def __init__(self, inner, gap_start_s: float, gap_end_s: float) -> None:
        self.inner, self.source = inner, inner.source
        self.gap = (round(gap_start_s * 1e9), round(gap_end_s * 1e9))

    def payloads_until(self, t_s: float):
        return [(c, p) for c, p in self.inner.payloads_until(t_s)
                if not self.gap[0] <= c < self.gap[1]]


def engage_run(engage_s: float, *, gap_start_s: float = 3.0, gap_end_s: float = 5.0,
               window_s: float = 2.5, motion: str = "reach") -> dict[str, object]:
    """One run: the peaks after Resume, and the targets at the first teleoperated tick.

    Returns:
        peak_joint_speed (rad/s) and its joint, peak_torque (N m) and its joint,
        peak_torque_fraction (of the effort limit), peak_hand_speed (m/s), hand_gap_m (the
        mapped hands' distance from the robot's at Resume) and first_target_offset_m (the
        first teleoperated tick's hand targets from the robot's hands: 0 with soft engage).
    """
    from controller.engage import hand_gap
    from server.io.ingest import FrameStore
    from server.loop import commands as cmd
    from server.loop.safety import SafetyCfg
    from server.loop.teleop_loop import LoopCfg, TeleopLoop
    from server.operators.streams import SyntheticStream
    from server.operators.synthetic_operator import MotionCfg, SyntheticOperator

    stream = GappedStream(SyntheticStream(SyntheticOperator(motion=MotionCfg(motion=motion))),
                          gap_start_s, gap_end_s)
    cfg = LoopCfg(realtime=False, engage_s=engage_s,
                  safety=SafetyCfg(hold_s=0.3, blend_s=1.0))
    loop = TeleopLoop(cfg, FrameStore(), stream=stream)
    loop.run_lockstep(gap_end_s + 0.05)
    if loop.snapshot.safety not in ("hold", "damped"):
        raise RuntimeError(f"expected a safe hold after the gap, got {loop.snapshot.safety}")
    gap = hand_gap(loop.snapshot.link_positions, _mapped_now(loop))[0]
    future = loop.submit(cmd.Resume(confirm=True))

    torques: list[np.ndarray] = []
    step = loop._physics_step

    def recorded_step():  # every physics step's torque, not only the tick's last
        torque = step()
        torques.append(np.abs(torque))
        return torque

    loop._physics_step = recorded_step  # type: ignore[method-assign]
    speeds, hands, first = [], [], None
    start_links = loop.snapshot.link_positions.copy()
    dt = cfg.policy_period_s
    for k in range(round(window_s / dt)):
        loop.tick()
        if k == 0:
            future.result(timeout=1.0)
        snap = loop.snapshot
        if first is None and snap.target_positions is not None:
            first = max(float(np.linalg.norm(snap.target_positions[i] - start_links[i]))
                        for i in (LEFT_HAND, RIGHT_HAND))
        speeds.append(np.abs(snap.qd))
        hands.append(snap.link_positions[[LEFT_HAND, RIGHT_HAND]].copy())
    speed, torque = np.array(speeds), np.array(torques)
    hand_speed = np.linalg.norm(np.diff(np.array(hands), axis=0), axis=-1) / dt
    limit = loop.sim.effort_limit
    names = loop.sim.joint_names
    j_speed = int(np.unravel_index(speed.argmax(), speed.shape)[1])
    j_torque = int(np.unravel_index(torque.argmax(), torque.shape)[1])
    fraction = torque / limit[None, :]
    return {
        "engage_s": engage_s,
        "hand_gap_m": gap,
        "first_target_offset_m": first,
        "peak_joint_speed": float(speed.max()), "peak_joint_speed_joint": names[j_speed],
        "peak_torque": float(torque.max()), "peak_torque_joint": names[j_torque],
        "peak_torque_fraction": float(fraction.max()),
        "peak_hand_speed": float(hand_speed.max()),
        "still_running": loop.snapshot.safety == "running",
    }


def _latest(loop):
    frame = loop.store.latest(loop.source)
    return frame.positions, frame.quats


def _mapped_now(loop):
    return loop._mapping(*_latest(loop))[0]


def run_engage_benchmark(engage_times_s=(0.0, 2.0), **kw) -> dict[str, object]:
    """Both runs side by side in one process; JSON-ready."""
    from server.bench.mapping_bench import machine_info

    runs = [engage_run(float(t), **kw) for t in engage_times_s]
    return {"benchmark": "engage", "machine": machine_info(), "runs": runs}
