"""The loop that owns the simulation: mapping → policy → feedforward PD → MuJoCo every tick, the
commands it applies, its status and snapshots, safe hold, tuning, latency estimates and the
calibration store."""

from server.loop.teleop_loop import LoopCfg, TeleopLoop

__all__ = ["LoopCfg", "TeleopLoop"]
