"""`extremcontrol bench scenes`: what each task scene costs the loop.

Every scene (sim/scenes.py) with the empty scene as the baseline, run through the server's own
loop (`TeleopLoop`, lock-step, the synthetic operator performing a motion that suits the task),
interleaved `repeats` times in one process so that the machine's drift hits them alike. Per
scene: the wall time of a policy tick (median, p99: mapping, policy and the `decimation` physics
steps with their contacts), the real-time factor (simulated / wall time; above 1 the loop keeps
real time with that much slack), the mean and peak number of active contacts, and the task's
tally at the end.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from tqdm import tqdm

from server.app.headless import OperatorCfg
from server.io.ingest import FrameStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.source_registry import make_stream
from server.operators.synthetic_operator import MotionCfg
from sim.scenes import SCENES

# What the synthetic operator does in each scene: the paddle's beat, a still pose for the
# others (the box stays on its table, the thrown ball hits the chest, the kick ball lies).
SCENE_MOTIONS: dict[str, MotionCfg] = {
    "none": MotionCfg(motion="reciprocate"),
    "box": MotionCfg(motion="calibration"),
    "paddle": MotionCfg(motion="reciprocate", frequency_hz=2.0, amplitude_m=0.07),
    "catch": MotionCfg(motion="calibration"),
    "kick": MotionCfg(motion="step"),
}


def _one_run(scene: str, policy: str, duration_s: float) -> dict:
    stream = make_stream("synthetic", OperatorCfg(motion=SCENE_MOTIONS[scene]))
    loop = TeleopLoop(LoopCfg(policy=policy, scene=scene, realtime=False, source=stream.source),
                      FrameStore(), stream=stream)
    ticks = round(duration_s / loop.cfg.policy_period_s)
    tick_s = np.empty(ticks)
    contacts = np.empty(ticks)
    for k in range(ticks):
        start = time.perf_counter()
        loop.tick()
        tick_s[k] = time.perf_counter() - start
        contacts[k] = loop.sim.data.ncon
    return {"tick_s": tick_s, "contacts": contacts, "status": loop.scene_status.as_dict(),
            "simulated_s": ticks * loop.cfg.policy_period_s}


def run_scene_benchmark(scenes: list[str] | None = None, policy: str = "ik",
                        duration_s: float = 10.0, repeats: int = 2) -> dict:
    """Run the benchmark and return its JSON-able result.

    Args:
        scenes: Scenes to run (the empty scene is always run too, as the baseline).
        policy: The policy driving the robot.
        duration_s: Simulated seconds per run [s].
        repeats: Runs per scene, interleaved.
    """
    names = ["none", *[s for s in (scenes or list(SCENES)) if s != "none"]]
    runs: dict[str, list[dict]] = {name: [] for name in names}
    with tqdm(total=len(names) * repeats, desc="scene runs", unit="run", file=sys.stderr,
              disable=not sys.stderr.isatty()) as bar:
        for _ in range(repeats):
            for name in names:
                runs[name].append(_one_run(name, policy, duration_s))
                bar.update()
    period_s = LoopCfg().policy_period_s
    rows = []
    for name in names:
        tick_ms = 1e3 * np.concatenate([r["tick_s"] for r in runs[name]])
        contacts = np.concatenate([r["contacts"] for r in runs[name]])
        rtf = [r["simulated_s"] / r["tick_s"].sum() for r in runs[name]]
        rows.append({
            "scene": name, "tick_ms_median": float(np.median(tick_ms)),
            "tick_ms_p99": float(np.percentile(tick_ms, 99)),
            "rtf_median": float(np.median(rtf)),
            "over_period_fraction": float(np.mean(tick_ms > 1e3 * period_s)),
            "contacts_mean": float(contacts.mean()), "contacts_max": int(contacts.max()),
            "task": runs[name][-1]["status"]})
    base = rows[0]["tick_ms_median"]
    for row in rows:
        row["tick_vs_none"] = row["tick_ms_median"] / base
    return {"benchmark": "scenes", "policy": policy, "duration_s": duration_s,
            "repeats": repeats, "policy_period_ms": 1e3 * period_s,
            "motions": {k: v.motion for k, v in SCENE_MOTIONS.items()}, "rows": rows}
