"""The operator's motion on the stream's clock, for the loop's q̇_t and prediction options.

- `TargetHistory` (`LoopCfg.target_velocity = "stream"`): the policy's last joint targets, each
  stamped with the capture time of the operator sample it was computed from; q̇_t is the
  derivative at the newest sample of a quadratic through the last three, instead of the
  backward difference over the policy period (which is the mean velocity over the last period,
  half a period late). It differentiates the targets the robot is actually given, so it holds for
  any policy.
- `StreamHistory` (`LoopCfg.predict_s > 0`, `target_velocity = "jacobian"`): the velocity of the
  mapped link targets at the newest sample, which the loop alone cannot see (it takes one frame
  per tick, the newest, while the stream runs faster: 120 Hz against 50 Hz). It is a
  `FrameStore` tap that keeps the active source's last few accepted frames as they arrive (on the
  receiving thread; a deque append is atomic), maps them and fits their velocity on the frames'
  capture times (the sender's clock: its spacing carries no network jitter).
- `TargetJacobians` (`target_velocity = "jacobian"`): those link twists as joint velocities,
  q̇_t = J⁺ v, at the configuration the joint targets describe.

The math lives in `controller.target_rate`.
"""

from __future__ import annotations

from collections import deque

import mujoco
import numpy as np

from controller.target_rate import joint_rates, link_rates, polynomial_rate
from policies.ik_solver import DEFAULT_COSTS
from server.io.frames import PoseFrame
from sim import g1

__all__ = ["MAX_SPAN_S", "StreamHistory", "TargetHistory", "TargetJacobians"]

#: Frames further apart than this [s] (a gap in the stream) give no velocity.
MAX_SPAN_S = 0.1


class TargetHistory:
    """The last joint targets, one per operator sample, on the samples' capture times.

    Args:
        samples: Targets fitted (3: a quadratic, exact for quadratic motion, no lag to first
            order).
        max_span_s: Targets spanning more than this [s] (a gap) are not fitted together.
    """

    def __init__(self, samples: int = 3, max_span_s: float = MAX_SPAN_S) -> None:
        self.samples = samples
        self.max_span_s = max_span_s
        self._rows: deque[tuple[str, int, int, np.ndarray]] = deque(maxlen=samples)

    def clear(self) -> None:
        self._rows.clear()

    def velocity(self, frame: PoseFrame, q_target: np.ndarray) -> np.ndarray | None:
        """Add the targets computed from `frame` and return q̇_t (29,) [rad/s] at its capture
        time, or None while fewer than 2 samples lie within `max_span_s` (then the caller
        falls back to the backward difference).

        A tick that reuses the previous tick's frame (the policy faster than the stream)
        replaces that frame's targets instead of adding a sample at the same time.
        """
        row = (frame.source, frame.seq, frame.capture_ns, np.asarray(q_target, float).copy())
        if self._rows and self._rows[-1][:2] == row[:2]:
            self._rows[-1] = row
        else:
            if self._rows and (self._rows[-1][0] != frame.source
                               or self._rows[-1][2] >= frame.capture_ns):
                self._rows.clear()  # another source, or a stream that restarted
            self._rows.append(row)
        rows = [r for r in self._rows if frame.capture_ns - r[2] <= self.max_span_s * 1e9]
        if len(rows) < 2:
            return None
        t = np.array([(r[2] - frame.capture_ns) * 1e-9 for r in rows])
        return polynomial_rate(t, np.stack([r[3] for r in rows]), degree=2)


class StreamHistory:
    """The active source's newest frames, kept as they arrive.

    Args:
        samples: Frames fitted per velocity (3: a quadratic through them, exact for quadratic
            motion; 2: the two-point difference, half a stream period late).
    """

    def __init__(self, samples: int = 3) -> None:
        if samples < 2:
            raise ValueError(f"samples must be at least 2, got {samples}")
        self.samples = samples
        self.source: str | None = None
        self._frames: deque[PoseFrame] = deque(maxlen=4 * samples)

    def tap(self, _payload: bytes, _receive_ns: int, frame: PoseFrame | None) -> None:
        """`FrameStore.add_tap` signature: keep an accepted frame of the active source."""
        if frame is not None and frame.source == self.source:
            self._frames.append(frame)

    def follow(self, source: str) -> None:
        """Keep frames of `source` from now on (a switch forgets the old source's)."""
        if source != self.source:
            self.source = source
            self._frames.clear()

    def link_velocities(self, newest: PoseFrame, mapping) -> tuple[np.ndarray, np.ndarray] | None:
        """Velocities of the mapped link targets at `newest`, the frame the tick uses.

        Args:
            newest: The frame the tick maps (later arrivals are left out).
            mapping: ``mapping(positions, quats) -> (positions (6, 3), quats (6, 4))``.

        Returns:
            (6, 3) linear [m/s] and (6, 3) world-frame angular [rad/s] velocities, or None with
            fewer than 2 frames of the stream since a gap (or a restart) before `newest`.
        """
        frames = [f for f in list(self._frames)
                  if f.source == newest.source and f.seq <= newest.seq]
        if not frames or frames[-1].seq != newest.seq:
            frames.append(newest)
        # The run of frames with increasing capture times that ends at `newest`, at most
        # `samples` long and within MAX_SPAN_S.
        chosen = [frames[-1]]
        for f in reversed(frames[:-1]):
            if len(chosen) == self.samples:
                break
            if not (f.capture_ns < chosen[-1].capture_ns
                    and newest.capture_ns - f.capture_ns <= MAX_SPAN_S * 1e9):
                break
            chosen.append(f)
        if len(chosen) < 2:
            return None
        chosen.reverse()
        mapped = [mapping(f.positions, f.quats) for f in chosen]
        t = np.array([(f.capture_ns - newest.capture_ns) * 1e-9 for f in chosen])
        return link_rates(t, np.stack([m[0] for m in mapped]), np.stack([m[1] for m in mapped]))


class TargetJacobians:
    """Joint velocities of link twists at the configuration of the joint targets.

    The configuration: the 29 joints at their targets q_t, the free base (where the model has
    one) at the mapped pelvis target, which is where the `ik` policy puts it. Weights are the
    `ik` policy's task weights (policies/ik_solver.py), so q̇_t is the first-order change of its
    solution: q̇ = J⁺ v (controller.target_rate.joint_rates).

    Args:
        model: The loop's MjModel (the G1 of its base mode).
        damping: Least-squares damping (it bounds q̇ near singular poses, a straight arm).
    """

    def __init__(self, model: mujoco.MjModel, damping: float = 1e-4) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.damping = damping
        hinge = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        self._qpos = model.jnt_qposadr[hinge]
        self._dof = model.jnt_dofadr[hinge]
        free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        self._free_qpos = model.jnt_qposadr[free[0]] if free else None
        self._bodies = [model.body(name).id for name in g1.TRACKED_BODIES]
        self._weights = np.array(DEFAULT_COSTS, dtype=float)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def joint_velocities(self, q_target: np.ndarray, pelvis_position: np.ndarray,
                         pelvis_quat: np.ndarray, linear: np.ndarray,
                         angular: np.ndarray) -> np.ndarray:
        """(29,) q̇_t [rad/s], model joint order, for link twists (6, 3) linear [m/s] and
        (6, 3) angular [rad/s] at joints `q_target` (29,) and pelvis pose (3,), (4,)."""
        m, d = self.model, self.data
        d.qpos[self._qpos] = q_target
        if self._free_qpos is not None:
            a = self._free_qpos
            d.qpos[a:a + 3], d.qpos[a + 3:a + 7] = pelvis_position, pelvis_quat
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacobians = np.empty((len(self._bodies), 6, m.nv))
        for k, body in enumerate(self._bodies):
            mujoco.mj_jacBody(m, d, self._jacp, self._jacr, body)
            jacobians[k, :3], jacobians[k, 3:] = self._jacp, self._jacr
        qd = joint_rates(jacobians, linear, angular, self._weights, self.damping)
        return qd[self._dof]
