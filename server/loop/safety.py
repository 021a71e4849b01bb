"""Safe hold when the operator's stream stops.

States:
    waiting: not calibrated yet, or no stream seen; the robot holds its default pose.
    running: teleoperating.
    hold: the stream went stale; targets are frozen (no feedforward) for `hold_s`.
    damped: still stale after `hold_s`; targets blend to the default pose with extra damping.
The robot leaves hold or damped only on the operator's Resume, and only with a fresh stream.
"""

from __future__ import annotations

from dataclasses import dataclass

from server.errors import CommandRejected

STATES = ("waiting", "running", "hold", "damped")


@dataclass(kw_only=True)
class SafetyCfg:
    """Stale-stream handling: safe hold, then a damped blend to the default pose.

    Attributes:
        stale_after_s: A stream whose newest frame is older than this is stale [s].
        hold_s: How long targets stay frozen before blending to the default pose [s].
        blend_s: Duration of the blend to the default pose [s].
        damping_scale: kd multiplier while damped.
    """

    stale_after_s: float = 0.25
    hold_s: float = 1.0
    blend_s: float = 2.0
    damping_scale: float = 2.0


class SafetyMonitor:
    def __init__(self, cfg: SafetyCfg | None = None):
        self.cfg = cfg or SafetyCfg()
        self.state = "waiting"
        self.reason = "waiting for calibration"
        self._stale_since: float | None = None
        self.holds = 0

    def update(self, time_s: float, stream_fresh: bool, calibrated: bool) -> str:
        """Advance the state machine at simulated time `time_s`; returns the state."""
        if self.state == "waiting":
            if calibrated and stream_fresh:
                self.state, self.reason = "running", ""
            else:
                self.reason = "waiting for calibration" if not calibrated else "no stream"
        elif self.state == "running" and not stream_fresh:
            self.state, self.reason = "hold", "operator stream stale"
            self._stale_since = time_s
            self.holds += 1
        elif self.state == "hold" and time_s - (self._stale_since or time_s) >= self.cfg.hold_s:
            self.state = "damped"
            self.reason = "operator stream stale: damped default pose"
        return self.state

    def damped_blend(self, time_s: float) -> float:
        """0 → 1 progress of the blend to the default pose."""
        if self.state != "damped" or self._stale_since is None:
            return 0.0
        elapsed = time_s - self._stale_since - self.cfg.hold_s
        return min(max(elapsed / self.cfg.blend_s, 0.0), 1.0)

    def resume(self, stream_fresh: bool, calibrated: bool) -> None:
        if not calibrated:
            raise CommandRejected("cannot resume: not calibrated; calibrate first")
        if not stream_fresh:
            raise CommandRejected("cannot resume: the operator stream is still stale")
        self.state, self.reason, self._stale_since = "running", "", None
