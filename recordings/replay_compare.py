"""Re-run a recorded episode through the loop (lock-step), under its recorded settings or
other gains or another policy, and report it like a headless run.

    extremcontrol replay-compare EPISODE --eta 0.5

The replay drives a fresh loop with the episode's raw input (`EpisodeReplay`) and its recorded
calibration, loaded before the first tick, so the operator's frames map exactly as they did
live. Needs the server's loop, ingest and headless report.
"""

from __future__ import annotations

import time
from pathlib import Path

from recordings.episode_replay import EpisodeReplay
from recordings.errors import RecordingError

__all__ = ["replay_episode"]


def replay_episode(episode: str | Path, root: str | Path = "data", *, policy: str | None = None,
                   eta: float | None = None, omega_n: float | None = None,
                   settle_s: float = 2.0, progress: bool = False) -> dict:
    """Replay `episode`; returns the headless report of the run (plus "episode", "overrides").

    Args:
        episode: Episode id (under `root`) or folder.
        root: The data folder.
        policy: Another policy than the recorded one.
        eta: Feedforward ratio for arms, legs and waist instead of the recorded ones.
        omega_n: Natural frequency [rad/s] instead of the recorded one.
        settle_s: Seconds after the start left out of the latency estimates.
        progress: Show a progress bar.
    """
    from controller.calibration import MappingCalibration
    from server.app.headless import HeadlessCfg, build_report
    from server.io.ingest import FrameStore
    from server.loop import commands as cmd
    from server.loop.teleop_loop import LoopCfg, TeleopLoop

    replay = EpisodeReplay(episode, root)
    meta = replay.reader.meta
    tuning = meta.get("tuning") or {}
    etas = tuning.get("eta") if isinstance(tuning.get("eta"), dict) else {}
    if "timestep" not in meta:
        raise RecordingError(f"episode {replay.reader.id} does not record the loop's timestep; "
                             "it was not recorded by the server")
    cfg = LoopCfg(
        timestep=float(meta["timestep"]), policy_hz=float(meta["policy_hz"]),
        policy=policy or meta.get("policy") or "ik",
        base_mode=None if policy else meta.get("base_mode"), source=replay.source,
        omega_n=float(omega_n if omega_n is not None else tuning.get("omega_n", 10.0)),
        zeta=float(tuning.get("zeta", 1.0)),
        eta=float(eta if eta is not None else etas.get("arms", 0.9)),
        eta_indirect=float(tuning.get("eta_indirect", 0.0)), realtime=False,
        auto_calibrate_after_s=None if replay.calibration else 1.0,
        # The episode was recorded engaged: its targets are the mapped ones from its first tick,
        # so the replay hands them over at once too (no soft engage), to compare like with like.
        engage_s=0.0)
    store = FrameStore(stale_after_s=cfg.safety.stale_after_s)
    loop = TeleopLoop(cfg, store, stream=replay)
    if replay.calibration:
        calibration = MappingCalibration.from_dict(replay.calibration)
        setter = getattr(loop, "set_calibration", None) or loop._set_calibration
        setter(calibration, f"recorded:{replay.reader.id}")
    if eta is None and etas:  # the recorded per-group ratios, applied before the first tick
        loop.submit(cmd.SetTuning(**{f"eta_{group}": float(value) for group, value
                                     in etas.items() if group in ("arms", "legs", "waist")}))
    # As many ticks as the recording has, so both runs cover the same stretch of input.
    duration_s = replay.reader.num_ticks / cfg.policy_hz or replay.duration_s
    start = time.monotonic()
    loop.run_lockstep(duration_s)
    head = HeadlessCfg(loop=cfg, duration_s=duration_s, settle_s=settle_s)
    report = build_report(loop, head, time.monotonic() - start, store)
    report["episode"] = replay.reader.id
    report["overrides"] = {"policy": policy, "eta": eta, "omega_n": omega_n}
    return report
