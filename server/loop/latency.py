"""End-to-end latency and control delay, measured from motion as the paper does, with confidence.

End to end: the lag that maximises the cross-correlation between the operator's right hand as
published (mapped into the robot frame) and the simulated robot's right hand, both projected on
the direction the operator's hand moves most over the window (its principal component, less the
window's steady drift). Control delay: the same between each moving arm joint's target q_t and
its angle q, averaged. Both search lags in ``[0, max_lag_s]`` only (end to end from
``-predict_s`` when the loop predicts, `LoopCfg.predict_s`): through this causal,
non-predictive stack the robot cannot lead its target, so a best lag at either edge, a weak or
ambiguous correlation peak or too little motion is "no estimate" with a reason
(`controller.delay.estimate_delay_with_confidence` gives the confidence formula). Both run on
bounded ring buffers.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from controller.delay import MIN_CONFIDENCE, DelayEstimate, estimate_delay_with_confidence
from controller.errors import DelayEstimationError
from controller.links import RIGHT_HAND

_GRID_DT = 0.002  # s; both signals are resampled on one grid before correlating
HAND_NOISE_FLOOR_M = 0.003  # std of an idle hand (tracker noise plus tremor), metres
JOINT_NOISE_FLOOR_RAD = 0.01  # std of an idle arm joint's target, radians
DEFAULT_WINDOW_S = 10.0


@dataclass(frozen=True)
class _Outcome:
    """An estimate over a window: the delay [s] or None with a reason, and the window [s]."""

    value_s: float | None
    window_s: float
    confidence: float
    reason: str | None

    def as_dict(self) -> dict:
        return {"value_ms": None if self.value_s is None else 1e3 * self.value_s,
                "window_s": self.window_s, "confidence": self.confidence,
                "reason": self.reason}

    def seconds(self) -> float:
        if self.value_s is None:
            raise DelayEstimationError(self.reason or "no estimate")
        return self.value_s


def _from(estimate: DelayEstimate, window_s: float) -> _Outcome:
    return _Outcome(estimate.lag_s, window_s, estimate.confidence, estimate.reason)


class LatencyTracker:
    """Args:
    joint_mask: (29,) bool, the joints whose control delay is averaged (the arms).
    capacity_s: Seconds of history kept.
    stream_hz: Expected operator rate, for sizing the buffer.
    tick_hz: Loop tick rate.
    hand_noise_floor_m: Standard deviation [m] of an idle operator's hand along its principal
        direction; motion near it gives "operator idle".
    joint_noise_floor_rad: The same for an arm joint's target [rad].
    min_confidence: Confidence below which there is no estimate, in [0, 1].
    min_lag_s: Smallest end-to-end lag searched [s]: 0 for this causal stack; minus the
        prediction horizon when the loop predicts (`LoopCfg.predict_s`), whose robot may then
        lead its operator.
    """

    def __init__(self, joint_mask: np.ndarray, capacity_s: float = 60.0,
                 stream_hz: float = 240.0, tick_hz: float = 50.0,
                 hand_noise_floor_m: float = HAND_NOISE_FLOOR_M,
                 joint_noise_floor_rad: float = JOINT_NOISE_FLOOR_RAD,
                 min_confidence: float = MIN_CONFIDENCE, min_lag_s: float = 0.0):
        self.joint_mask = np.asarray(joint_mask, bool)
        self.min_lag_s = min_lag_s
        self.hand_noise_floor_m = hand_noise_floor_m
        self.joint_noise_floor_rad = joint_noise_floor_rad
        self.min_confidence = min_confidence
        self._operator: deque[tuple[float, np.ndarray]] = deque(
            maxlen=int(capacity_s * stream_hz))  # (t_s, xyz)
        self._robot: deque[tuple[float, np.ndarray]] = deque(
            maxlen=int(capacity_s * tick_hz * 2))  # (t_s, xyz)
        self._joints: deque[tuple[float, np.ndarray, np.ndarray]] = deque(
            maxlen=int(capacity_s * tick_hz * 2))  # (t_s, q_t, q)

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

    # ------------------------------------------------------------------ public read-outs
    def estimates(self, window_s: float = DEFAULT_WINDOW_S, max_lag_s: float = 0.5) -> dict:
        """Both estimates over the last `window_s` seconds, JSON-ready.

        Returns:
            ``{"end_to_end": E, "control_delay": E}``, each ``E`` a dict with ``value_ms``
            (float [ms], or None for "no estimate"), ``window_s`` (the seconds of history the
            estimate covers, at most `window_s`; 0 before any history), ``confidence`` (in
            [0, 1]) and ``reason`` (a sentence saying why there is no estimate, else None).
        """
        return {"end_to_end": self._end_to_end(window_s, max_lag_s).as_dict(),
                "control_delay": self._control_delay(window_s, max_lag_s).as_dict()}

    def end_to_end_s(self, window_s: float | None = None, max_lag_s: float = 0.5) -> float:
        """End-to-end latency [s] over the last `window_s` seconds (all kept if None).

        Raises:
            DelayEstimationError: no estimate (too little motion or history, a weak or
                ambiguous correlation peak, or a best lag at an edge of ``[0, max_lag_s]``);
                the message says which.
        """
        return self._end_to_end(window_s, max_lag_s).seconds()

    def control_delay_s(self, window_s: float | None = None, max_lag_s: float = 0.5,
                        min_motion_rad: float = 0.05) -> float:
        """Delay [s] of q behind q_t, averaged over the masked joints that move.

        The mean is weighted by each joint's range of motion, so a joint that barely moves (whose
        phase is mostly noise) does not swamp the ones that carry the motion; joints without a
        confident estimate are left out.

        Raises:
            DelayEstimationError: no estimate (no joint moves enough, too little history, or no
                joint with a confident estimate); the message says which.
        """
        return self._control_delay(window_s, max_lag_s, min_motion_rad).seconds()

    # ------------------------------------------------------------------ estimation
    def _end_to_end(self, window_s: float | None, max_lag_s: float) -> _Outcome:
        try:
            return self._end_to_end_unguarded(window_s, max_lag_s)
        except (DelayEstimationError, np.linalg.LinAlgError, ValueError) as exc:
            # A non-finite sample (a policy that returned NaN) must not take the loop down.
            return _Outcome(None, 0.0, 0.0, f"no estimate: {exc}")

    def _end_to_end_unguarded(self, window_s: float | None, max_lag_s: float) -> _Outcome:
        if len(self._operator) < 20 or len(self._robot) < 20:
            return _Outcome(None, 0.0, 0.0, "not enough operator or robot samples yet")
        end = min(self._operator[-1][0], self._robot[-1][0])
        start = max(self._operator[0][0], self._robot[0][0])
        if window_s is not None:
            start = max(start, end - window_s)
        covered = max(end - start, 0.0)
        op = self._window(self._operator, start)
        rb = self._window(self._robot, start)
        grid = np.arange(start, end, _GRID_DT)
        if grid.size < 100 or len(op) < 2 or len(rb) < 2:
            return _Outcome(None, covered, 0.0,
                            f"the latency window is too short ({covered:.2f} s of overlap)")
        t_op = np.array([s[0] for s in op])
        x_op = np.array([s[1] for s in op])
        t_rb = np.array([s[0] for s in rb])
        x_rb = np.array([s[1] for s in rb])
        direction, sigma = _principal_direction(t_op, x_op)
        if sigma <= self.hand_noise_floor_m:
            extent = float(np.linalg.norm(np.ptp(x_op, axis=0)))
            detail = (f"std {1e3 * sigma:.1f} mm about its drift, noise floor "
                      f"{1e3 * self.hand_noise_floor_m:.0f} mm")
            if extent <= 10.0 * self.hand_noise_floor_m:
                return _Outcome(None, covered, 0.0, f"operator idle: hand moved {1e3 * extent:.0f}"
                                f" mm in the last {covered:.0f} s ({detail})")
            return _Outcome(None, covered, 0.0, f"the operator's hand only drifts steadily "
                            f"({1e3 * extent:.0f} mm in the last {covered:.0f} s, {detail}): a "
                            "steady drift carries no timing")
        reference = np.interp(grid, t_op, x_op @ direction)
        response = np.interp(grid, t_rb, x_rb @ direction)
        estimate = estimate_delay_with_confidence(
            reference, response, _GRID_DT, max_lag_s=min(max_lag_s, 0.45 * covered),
            min_lag_s=self.min_lag_s, noise_floor=self.hand_noise_floor_m,
            min_confidence=self.min_confidence)
        return _from(estimate, covered)

    def _control_delay(self, window_s: float | None, max_lag_s: float,
                       min_motion_rad: float = 0.05) -> _Outcome:
        if len(self._joints) < 20:
            return _Outcome(None, 0.0, 0.0, "not enough joint samples yet")
        end = self._joints[-1][0]
        start = self._joints[0][0] if window_s is None else max(self._joints[0][0],
                                                                 end - window_s)
        rows = self._window(self._joints, start)
        t = np.array([r[0] for r in rows])
        q_t = np.array([r[1] for r in rows])
        q = np.array([r[2] for r in rows])
        covered = float(t[-1] - t[0])
        grid = np.arange(t[0], t[-1], _GRID_DT)
        if grid.size < 100:
            return _Outcome(None, covered, 0.0,
                            f"the latency window is too short ({covered:.2f} s)")
        delays, weights, used, confidences, reasons = [], [], [], [], []
        for j in range(q_t.shape[1]):
            motion = np.ptp(q_t[:, j])
            if not np.isfinite(motion) or motion < min_motion_rad:
                continue
            try:
                estimate = estimate_delay_with_confidence(
                    np.interp(grid, t, q_t[:, j]), np.interp(grid, t, q[:, j]), _GRID_DT,
                    max_lag_s=min(max_lag_s, 0.45 * covered),
                    noise_floor=self.joint_noise_floor_rad, min_confidence=self.min_confidence)
            except DelayEstimationError as exc:  # e.g. a NaN target: this joint says nothing
                confidences.append((0.0, motion))
                reasons.append(str(exc))
                continue
            confidences.append((estimate.confidence, motion))
            if estimate.lag_s is None:
                reasons.append(estimate.reason)
                continue
            delays.append(estimate.lag_s)
            weights.append(motion)
            used.append(estimate.confidence)
        if not confidences:
            return _Outcome(None, covered, 0.0,
                            f"no arm joint moves more than {min_motion_rad} rad in the last "
                            f"{covered:.0f} s")
        if not delays:
            # The joints' confidences, weighted by their range of motion as delays would be.
            confidence = float(np.average([c for c, _ in confidences],
                                          weights=[m for _, m in confidences]))
            widest = reasons[int(np.argmax([m for _, m in confidences]))]
            return _Outcome(None, covered, confidence,
                            f"no arm joint has a confident estimate; the widest moving: {widest}")
        confidence = float(np.average(used, weights=weights))
        return _Outcome(float(np.average(delays, weights=weights)), covered, confidence, None)


def _principal_direction(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit (3,) direction of largest motion of positions ``x`` (M, 3) sampled at ``t`` (M,) [s],
    and the standard deviation [m] along it, once the window's steady drift is removed (a drift
    shifts a signal without timing it, so a walking operator is timed by the sway, not the walk).
    """
    tc = t - t.mean()
    centred = x - x.mean(axis=0)
    denominator = float(tc @ tc)
    if denominator > 0.0:
        centred = centred - np.outer(tc, tc @ centred / denominator)
    _, singular, vt = np.linalg.svd(centred, full_matrices=False)
    return vt[0], float(singular[0] / np.sqrt(len(x)))
