"""The privileged expert: `loco-ik` driven by the operator's mapped targets `h` ahead.

In lock-step the operator's future is known: the stream renders an operator object whose
`tracker_poses(t)` can be asked for any t (the synthetic operator's formulas, a clip's frames).
`FutureTargets` turns the targets the loop hands the policy at a tick (mapped from the frame
captured at tau, soft-engaged) into the targets of tau + h: it adds the change of the mapped
operator between tau and tau + h, so that after the soft engage they are exactly the mapped
operator at tau + h and during it they lead the engage blend by as much.

Before the loop has calibrated, or while it is not teleoperating (waiting, a stale stream),
the loop's standing targets have no future and pass unchanged.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from controller.links import NUM_LINKS
from controller.mapping import CartesianMapping
from controller.quaternion import quat_conjugate, quat_mul
from policies.base import PolicyInput

__all__ = ["FutureTargets", "targets_to_action"]


class FutureTargets:
    """The expert's targets: the loop's, `horizon_s` into the future.

    Args:
        loop: The lock-step `TeleopLoop` (read: its calibration, safety state, frame store).
        operator: What the loop's stream renders (`tracker_poses(t)`, t from the stream start).
        horizon_s: h [s]; 0 passes the loop's targets through.
    """

    def __init__(self, loop, operator, horizon_s: float):
        self.loop = loop
        self.operator = operator
        self.horizon_s = float(horizon_s)
        self._mapping: tuple[object, CartesianMapping] | None = None

    def _mapped(self) -> CartesianMapping | None:
        calibration = self.loop.calibration
        if calibration is None:
            return None
        if self._mapping is None or self._mapping[0] is not calibration:
            self._mapping = (calibration, CartesianMapping(calibration))
        return self._mapping[1]

    def frame_time_s(self) -> float | None:
        """Capture time of the frame the loop teleoperates from now [s], None if none."""
        frame = self.loop.store.latest(self.loop.source)
        return None if frame is None else frame.capture_ns * 1e-9

    def __call__(self, inputs: PolicyInput) -> PolicyInput:
        """`inputs` with the targets of h later (unchanged where there is no future)."""
        mapping = self._mapped()
        frame = self.loop.store.latest(self.loop.source)
        if (self.horizon_s <= 0.0 or mapping is None or frame is None
                or self.loop.safety.state != "running"):
            return inputs
        tau = frame.capture_ns * 1e-9
        now_p, now_q = mapping(frame.positions, frame.quats)
        fut_raw_p, fut_raw_q = self.operator.tracker_poses(tau + self.horizon_s)
        fut_p, fut_q = mapping(np.asarray(fut_raw_p)[:NUM_LINKS],
                               np.asarray(fut_raw_q)[:NUM_LINKS])
        positions = np.asarray(inputs.target_positions) + (fut_p - now_p)
        quats = quat_mul(quat_mul(fut_q, quat_conjugate(now_q)), inputs.target_quats)
        return PolicyInput(state=inputs.state, target_positions=positions, target_quats=quats,
                           policy_period_s=inputs.policy_period_s)


def targets_to_action(default_pose: np.ndarray, action_scale: np.ndarray
                      ) -> Callable[[np.ndarray], np.ndarray]:
    """The inverse of the checkpoint runtime's targets = default + scale * action: joint
    targets (29,) [rad] -> the raw network action (29,) a label is."""
    default = np.asarray(default_pose, float)
    scale = np.asarray(action_scale, float)

    def convert(targets: np.ndarray) -> np.ndarray:
        return (np.asarray(targets, float) - default) / scale

    return convert
