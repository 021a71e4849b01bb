"""Synthetic TickRecords whose every value is a known function of the tick index.

For tests and benchmarks of the recorder without running the loop: `expected_row(k, ...)` gives
back what tick k must hold, computed independently of the recording path. The operator frame
is a stand-in with PoseFrame's attributes (source, seq, capture_ns, receive_ns, positions, quats,
style).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from server.loop.tick_record import TickRecord
from server.loop.timing import STAGES

__all__ = ["SyntheticFrame", "raw_payload", "synthetic_joint_names", "synthetic_tick"]


@dataclass(frozen=True)
class SyntheticFrame:
    source: str
    seq: int
    capture_ns: int
    receive_ns: int
    positions: np.ndarray
    quats: np.ndarray
    style: str = "optitrack"


def synthetic_joint_names(n: int = 29) -> list[str]:
    return [f"joint_{i:02d}" for i in range(n)]


def _wave(k: int, n: int, offset: float) -> np.ndarray:
    return np.sin(0.01 * k + offset + 0.1 * np.arange(n))


def _unit_quats(k: int, links: int = 6) -> np.ndarray:
    angles = 0.002 * k + 0.3 * np.arange(links)
    return np.stack([np.cos(angles / 2), np.zeros(links), np.zeros(links), np.sin(angles / 2)],
                    axis=1)


def synthetic_tick(k: int, *, num_joints: int = 29, policy_hz: float = 50.0,
                   source: str = "synthetic", every_frame: int = 1,
                   calibrated_after: int = 10, obs_size: int = 48) -> TickRecord:
    """Tick k of a synthetic episode.

    Args:
        k: Tick index (from 0).
        num_joints: Joint count.
        policy_hz: Tick rate; time_s = k / policy_hz.
        source: Frame source id.
        every_frame: A new operator frame every this many ticks (None in between).
        calibrated_after: Ticks before this have no targets, observation or errors.
        obs_size: Observation length.
    """
    n = num_joints
    t = k / policy_hz
    wall_ns = 1_000_000_000 + round(t * 1e9)
    frame = None
    if k % every_frame == 0:
        frame = SyntheticFrame(source=source, seq=k // every_frame, capture_ns=wall_ns - 7_000_000,
                               receive_ns=wall_ns - 3_000_000,
                               positions=np.arange(18.0).reshape(6, 3) + 0.001 * k,
                               quats=_unit_quats(k), style="optitrack")
    running = k >= calibrated_after
    targets = (np.arange(18.0).reshape(6, 3) * 0.5 + 0.002 * k) if running else None
    stage = dict.fromkeys(STAGES, float("nan"))
    if running:
        stage.update({s: 0.01 * (i + 1) + 1e-5 * (k % 100) for i, s in enumerate(STAGES)})
    return TickRecord(
        tick=k + 1, time_s=t, wall_ns=wall_ns, frame=frame,
        target_positions=targets, target_quats=_unit_quats(k + 1) if running else None,
        observation=(np.cos(0.01 * k + np.arange(obs_size)).astype(np.float32)
                     if running else None),
        action=_wave(k, n, 0.0), target_velocity=_wave(k, n, 1.0), q=_wave(k, n, 2.0),
        qd=_wave(k, n, 3.0), torque=_wave(k, n, 4.0) * 10, kp=np.full(n, 40.0),
        kd=np.full(n, 2.0), eta=np.full(n, 0.9),
        link_positions=np.arange(18.0).reshape(6, 3) * 0.5 + 0.002 * (k - 1),
        link_quats=_unit_quats(k),
        pelvis_linear_velocity=np.array([0.1, 0.0, 0.01 * np.sin(t)]),
        pelvis_angular_velocity=np.array([0.0, 0.0, 0.2]),
        stage_ms=stage, errors=(np.full((3, 6), 0.01) + 1e-4 * k) if running else None,
        safety="running" if running else "waiting")


def raw_payload(k: int, source: str = "synthetic") -> bytes:
    """A JSON message standing in for the wire message of frame k."""
    return json.dumps({"v": 1, "source": source, "seq": k, "t": k * 1e-3},
                      separators=(",", ":")).encode()
