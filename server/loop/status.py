"""The loop's read-outs: status, tracking means, rolling latency estimates and snapshots.

A mixin of TeleopLoop (see server/loop/teleop_loop.py); these run in the loop thread, at the
end of a tick.
"""

from __future__ import annotations

import time

import numpy as np

from controller.calibration import MappingCalibration
from controller.links import LINK_NAMES
from server.loop.snapshot import Snapshot


class LoopStatus:
    """Status and snapshots of a TeleopLoop."""

    # ------------------------------------------------------------------ estimates and state
    def _refresh_estimates(self) -> None:
        # Value, window and confidence of both (server/loop/latency.py); a value is None
        # ("no estimate", with the reason) rather than a doubtful number.
        try:
            estimates = self.latency.estimates(self.cfg.latency_window_s)
        except Exception as exc:  # noqa: BLE001 - an estimate must never stop the loop
            reason = f"estimation failed: {type(exc).__name__}: {exc}"
            none = {"value_ms": None, "window_s": 0.0, "confidence": 0.0, "reason": reason}
            estimates = {"end_to_end": dict(none), "control_delay": dict(none)}
        self._latest_estimates["e2e_ms"] = estimates["end_to_end"]["value_ms"]
        self._latest_estimates["control_delay_ms"] = estimates["control_delay"]["value_ms"]
        self._latest_estimates["estimates"] = estimates

    def tracking_means(self, recent: bool = False) -> dict[str, float] | None:
        """Mean E_pos, E_l_pos, E_l_rot over the run (or the last 5 s)."""
        if recent:
            if not self._recent_errors:
                return None
            errors = np.mean(self._recent_errors, axis=0)
        elif self._tracking_count:
            errors = self._tracking_sum / self._tracking_count
        else:
            return None
        # The pelvis is excluded from the local means (it is their frame).
        return {"E_pos": float(errors[0].mean()), "E_l_pos": float(errors[1, 1:].mean()),
                "E_l_rot": float(errors[2, 1:].mean())}

    def tracking_by_link(self) -> dict[str, dict[str, float]] | None:
        if not self._tracking_count:
            return None
        errors = self._tracking_sum / self._tracking_count
        return {name: {"E_pos": float(errors[0, i]), "E_l_pos": float(errors[1, i]),
                       "E_l_rot": float(errors[2, i])} for i, name in enumerate(LINK_NAMES)}

    def status(self) -> dict:
        wall = getattr(self, "_wall_start", None)
        rtf = None
        if wall is not None and self.cfg.realtime:
            rtf = self.sim.time / max((time.monotonic_ns() - wall) * 1e-9, 1e-9)
        return {
            "policy": self.policy.name, "base_mode": self.base_mode, "source": self.source,
            "sources": self.known_sources(), "realtime": self.cfg.realtime,
            "calibrated": self._mapping is not None, "calibration_name": self.calibration_name,
            "calibration_error": self.calibration_error,
            "calibration_check": self.calibration_check(),
            "calibration_origin": self.calibration_origin,
            "calibration": (calibration_summary(self.calibration)
                            if self.calibration is not None else None),
            "tuning": self.tuning.as_dict(), "ticks": self.ticks,
            "deadline_misses": self.deadline_misses, "stalls": self.stalls, "rtf": rtf,
            "timestep": self.cfg.timestep, "policy_hz": self.cfg.policy_hz,
            "latency": dict(self._latest_estimates), "tracking": self.tracking_means(True),
            "holds": self.safety.holds,
            "engage": {"progress": self.engage_progress, "duration_s": self.cfg.engage_s,
                       "gate_m": self.cfg.engage_gate_m},
            "policy_errors": self.policy_errors, "listener_errors": self.listener_errors,
            "last_policy_error": self.last_policy_error,
            "last_listener_error": self.last_listener_error,
            "commands": self.command_stats(),
            "policy_inputs": self.policy_inputs(),
            "handover": getattr(self, "handover", None),
            "scene": {**self.scene_status.as_dict(), "objects": list(self.sim.scene.objects),
                      "throw_speed_mps": self.throw_speed_mps},
            **{key: extra() for key, extra in self.status_extras.items()},
        }

    def policy_inputs(self) -> dict | None:
        """A learned policy's inputs against its training data (`policies.input_range`:
        whether the last 2 s were unlike training, the input furthest out); None for a policy
        without the read-out."""
        monitor = getattr(self.policy, "input_range", None)
        return None if monitor is None else monitor.summary()

    def command_stats(self) -> dict:
        """Commands answered, those still prepared off the loop thread (`preparing`: each in a
        few words, e.g. "policy loco-ik"), and the wall time the
        loop spent applying commands in a tick that applied any (last, median of the last
        512, max) [ms]: I/O and heavy construction run elsewhere, so this stays well under a
        policy period."""
        times = list(self.command_times_ms)
        return {"applied": self.commands_applied, "in_flight": len(self._in_flight),
                "preparing": [describe_command(item.pending.command)
                              for item in list(self._in_flight)],
                "last_ms": times[-1] if times else None,
                "median_ms": float(np.median(times)) if times else None,
                "max_ms": self.command_time_max_ms}

    def _make_snapshot(self, frame, targets, torque) -> Snapshot:
        sim = self.sim
        positions, quats = sim.link_poses()
        # The full status every 10 ticks, and at once after a command, so that a client reading
        # it right after a command's answer sees what the command did.
        fresh = self.ticks % 10 == 0 or self.ticks < 2 or self._status_dirty
        status = self.status() if fresh else {**self._snapshot.status, "ticks": self.ticks}
        self._status_dirty = False
        return Snapshot(
            tick=self.ticks, time_s=sim.time, qpos=sim.data.qpos.copy(), q=sim.q, qd=sim.qd,
            q_target=self._q_target.copy(),
            torque=np.zeros(29) if torque is None else torque, link_positions=positions,
            link_quats=quats,
            target_positions=None if targets is None else targets[0],
            target_quats=None if targets is None else targets[1],
            operator_positions=None if frame is None else frame.positions,
            operator_quats=None if frame is None else frame.quats,
            safety=self.safety.state, safety_reason=self.safety.reason, status=status)


def describe_command(command) -> str:
    """A command being prepared, in a few words ("policy loco-ik", "source replay:walk.npz")."""
    for attr, label in (("policy", "policy"), ("source", "source"), ("scene", "scene"),
                        ("name", "calibration")):
        value = getattr(command, attr, None)
        if isinstance(value, str):
            return f"{label} {value}"
    return type(command).__name__


def calibration_summary(calibration: MappingCalibration) -> dict:
    """Anthropometrics and scales of a calibration, for the console and API."""
    data = calibration.to_dict()
    keep = ("human_pelvis_height", "robot_pelvis_height", "scale", "human_arm_lengths",
            "robot_arm_lengths", "human_shoulders", "robot_shoulders", "heading", "origin")
    return {k: data[k] for k in keep if k in data}


