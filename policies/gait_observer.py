"""The loco-ik expert's locomotion interface, for a student that must step as it does.

The expert (`policies.loco_ik`) turns the mapped pelvis targets into a velocity command
(`OperatorCommand`) and runs the locomotion network's two-foot gait clock on it
(`policies.locomotion.GaitClock`); the network steps by that clock. `GaitObserver` runs the same
two pieces on the same inputs, so a student given its output (the `gait_command` and
`gait_clock` observation terms) sees the phase its expert's labels follow. Everything it reads
is what a live run has: the targets and the robot's own state.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from policies.base import RobotState
from policies.loco_ik import LocoIKCfg, OperatorCommand
from policies.locomotion import GaitClock

__all__ = ["GAIT_FIELDS", "GaitObserver"]

#: The LocoIKCfg fields the command depends on (recorded in a gait student's training entry).
GAIT_FIELDS = ("velocity_filter_s", "position_gain", "yaw_gain", "integral_gain",
               "integral_limit", "dead_band_mps", "dead_band_radps", "max_forward_mps",
               "max_lateral_mps", "max_yaw_rate")


class GaitObserver:
    """Command and gait clock from the targets, one call per policy tick.

    Args:
        command: `LocoIKCfg` values of GAIT_FIELDS (None: loco-ik's defaults, as the
            training's expert runs by default).
        gait_period_s: The clock's period [s].
        policy_period_s: One tick [s].
        stand_threshold: Command norm below which the clock freezes.
    """

    def __init__(self, command: dict | None = None, gait_period_s: float = 1.0,
                 policy_period_s: float = 0.02, stand_threshold: float = 0.01):
        values = dict(command or {})
        unknown = sorted(set(values) - set(GAIT_FIELDS))
        if unknown:
            raise ValueError(f"unknown gait command settings: {', '.join(unknown)}")
        self.cfg = dataclasses.replace(LocoIKCfg(), **values)
        self.command = OperatorCommand(self.cfg)
        self.clock = GaitClock(gait_period_s, policy_period_s, stand_threshold)

    def reset(self) -> None:
        self.command.reset()
        self.clock.reset()

    def __call__(self, state: RobotState, positions: np.ndarray, quats: np.ndarray,
                 period_s: float) -> np.ndarray:
        """(7,) command (vx, vy [m/s], yaw rate [rad/s]) then cos and sin of the phases."""
        command = self.command(state, np.asarray(positions, float), np.asarray(quats, float),
                               period_s)
        self.clock.advance(command)
        return np.concatenate([command, np.cos(self.clock.phase), np.sin(self.clock.phase)])
