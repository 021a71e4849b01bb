"""End-to-end latency and control delay, measured from motion as the paper does.

End to end: the lag that maximises the cross-correlation between the operator's right hand as
published (mapped into the robot frame) and the simulated robot's right hand, both projected on
the direction the operator's hand moves most. Control delay: the same between each moving arm
joint's target q_t and its angle q, averaged. Both run on bounded ring buffers.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from controller.delay import estimate_delay
from controller.errors import DelayEstimationError
from controller.links import RIGHT_HAND

_GRID_DT = 0.002  # s; both signals are resampled on one grid before correlating


class LatencyTracker:
    """Args:
    joint_mask: (29,) bool, the joints whose control delay is averaged (the arms).
    capacity_s: Seconds of history kept.
    stream_hz: Expected operator rate, for sizing the buffer.
    tick_hz: Loop tick rate.
    """

    def __init__(self, joint_mask: np.ndarray, capacity_s: float = 60.0,
                 stream_hz: float = 240.0, tick_hz: float = 50.0):
        self.joint_mask = np.asarray(joint_mask, bool)
        self._operator = deque(maxlen=int(capacity_s * stream_hz))  # (t_s, xyz)
        self._robot = deque(maxlen=int(capacity_s * tick_hz * 2))    # (t_s, xyz)
        self._joints = deque(maxlen=int(capacity_s * tick_hz * 2))   # (t_s, q_t, q)

    def clear(self) -> None:
        self._operator.clear()
        self._robot.clear()
        self._joints.clear()

    def add_operator(self, time_s: float, mapped_positions: np.ndarray) -> None:
        """A published operator frame, mapped: (6, 3) targets at its publish time [s]."""
        self._operator.append((time_s, mapped_positions[RIGHT_HAND].copy()))

    def add_robot(self, time_s: float, link_positions: np.ndarray, q_target: np.ndarray,
                  q: np.ndarray) -> None:
        """The robot at time `time_s`: links (6, 3), targets and joint angles (29,)."""
        self._robot.append((time_s, link_positions[RIGHT_HAND].copy()))
        self._joints.append((time_s, q_target[self.joint_mask].copy(),
                             q[self.joint_mask].copy()))

    @staticmethod
    def _window(samples, start: float):
        rows = [s for s in samples if s[0] >= start]
        return rows

    def end_to_end_s(self, window_s: float | None = None, max_lag_s: float = 0.5) -> float:
        """End-to-end latency [s] over the last `window_s` seconds (all kept if None).

        Raises:
            DelayEstimationError: too little motion or history.
        """
        if len(self._operator) < 20 or len(self._robot) < 20:
            raise DelayEstimationError("not enough operator or robot samples yet")
        end = min(self._operator[-1][0], self._robot[-1][0])
        start = max(self._operator[0][0], self._robot[0][0])
        if window_s is not None:
            start = max(start, end - window_s)
        op = self._window(self._operator, start)
        rb = self._window(self._robot, start)
        t_op = np.array([s[0] for s in op])
        x_op = np.array([s[1] for s in op])
        t_rb = np.array([s[0] for s in rb])
        x_rb = np.array([s[1] for s in rb])
        grid = np.arange(start, end, _GRID_DT)
        if grid.size < 100:
            raise DelayEstimationError("the latency window is too short")
        centred = x_op - x_op.mean(axis=0)
        # The principal direction of the operator's hand motion carries the signal.
        direction = np.linalg.svd(centred, full_matrices=False)[2][0]
        if np.ptp(centred @ direction) < 0.01:
            raise DelayEstimationError("the operator's right hand barely moves (< 1 cm)")
        reference = np.interp(grid, t_op, x_op @ direction)
        response = np.interp(grid, t_rb, x_rb @ direction)
        return estimate_delay(reference, response, _GRID_DT,
                              max_lag_s=min(max_lag_s, 0.45 * (end - start)))

    def control_delay_s(self, window_s: float | None = None, max_lag_s: float = 0.5,
                        min_motion_rad: float = 0.05) -> float:
        """Delay [s] of q behind q_t, averaged over the masked joints that move.

        The mean is weighted by each joint's range of motion, so a joint that barely moves (whose
        phase is mostly noise) does not swamp the ones that carry the motion.

        Raises:
            DelayEstimationError: no joint moves enough, or too little history.
        """
        if len(self._joints) < 20:
            raise DelayEstimationError("not enough joint samples yet")
        end = self._joints[-1][0]
        start = self._joints[0][0] if window_s is None else max(self._joints[0][0],
                                                                 end - window_s)
        rows = self._window(self._joints, start)
        t = np.array([r[0] for r in rows])
        q_t = np.array([r[1] for r in rows])
        q = np.array([r[2] for r in rows])
        grid = np.arange(t[0], t[-1], _GRID_DT)
        delays, weights = [], []
        for j in range(q_t.shape[1]):
            motion = np.ptp(q_t[:, j])
            if motion < min_motion_rad:
                continue
            try:
                delays.append(estimate_delay(np.interp(grid, t, q_t[:, j]),
                                             np.interp(grid, t, q[:, j]), _GRID_DT,
                                             max_lag_s=min(max_lag_s, 0.45 * (t[-1] - t[0]))))
                weights.append(motion)
            except DelayEstimationError:
                continue
        if not delays:
            raise DelayEstimationError(f"no arm joint moves more than {min_motion_rad} rad")
        return float(np.average(delays, weights=weights))
