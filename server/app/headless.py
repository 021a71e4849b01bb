"""Headless runs: the server with an operator source for a fixed duration, then a report JSON.

`extremcontrol serve --headless --source synthetic --motion reciprocate --duration 20 --eta 0.9
--omega-n 10 --report out.json`. With `--fast` the run is lock-step on simulated time
(deterministic, as fast as the CPU allows); otherwise it runs in real time with the operator
publishing over zenoh like an external streamer.

A real-time run publishes the robot's state on `extremcontrol/g1/state` at the policy rate, as
the interactive server does (`server.app.state_out.StatePublisher` on the ingest session; off
with `--no-publish-state`). A lock-step run does not: it opens no zenoh session at all (so fast
runs, CI's many of them side by side included, need no free endpoint and touch no network), and
its ticks come at CPU speed, tens of times the policy rate, which is not the stream a watcher of
the state key expects.
"""

from __future__ import annotations

import resource
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from controller.theory import delay_exact, zoh_delay
from server.app.state_out import StatePublisher
from server.io.ingest import FrameStore, ZenohIngest, load_body_maps
from server.io.zenoh_config import ZenohCfg
from server.loop.status import calibration_summary
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.source_registry import make_stream
from server.operators.streams import SyntheticStream, ZenohPublisherThread
from server.operators.synthetic_operator import HumanBody, MotionCfg


@dataclass(kw_only=True)
class OperatorCfg:
    """The synthetic operator: body, motion and stream style.

    Attributes:
        body: The operator's body (height, arm length, ...).
        motion: What the operator does.
        style: Wire style of its stream, "optitrack" or "steamvr".
        rate_hz: Message rate of its stream [Hz].
    """

    body: HumanBody = field(default_factory=HumanBody)
    motion: MotionCfg = field(default_factory=MotionCfg)
    style: str = "optitrack"
    rate_hz: float = 120.0


@dataclass(kw_only=True)
class HeadlessCfg:
    """A headless run: the server for a fixed duration with an operator source, then a report.

    Attributes:
        loop: The loop's configuration (its `realtime` flag picks the clock).
        duration_s: Simulated seconds to run (for an external source: seconds of its stream).
        operator: The synthetic operator, when `loop.source` is "synthetic".
        zenoh: The server's zenoh session (real time only).
        settle_s: Seconds after calibration excluded from the latency estimates.
        wait_for_source_s: How long to wait for an external source's first frame [s].
        calibration_file: Load this calibration at start instead of calibrating.
        body_maps: Per source id, a body map file (docs/wire-format.md) mapping that source's
            rigid bodies or devices to the tracked links; other sources use their style's
            default map.
        publish_state: Publish robot state and targets on zenoh at the policy rate (real time
            only; see the module's docstring).
    """

    loop: LoopCfg = field(default_factory=LoopCfg)
    duration_s: float = 20.0
    operator: OperatorCfg = field(default_factory=OperatorCfg)
    zenoh: ZenohCfg = field(default_factory=ZenohCfg)
    settle_s: float = 2.0
    wait_for_source_s: float = 30.0
    calibration_file: str | None = None
    body_maps: dict[str, str] = field(default_factory=dict)
    publish_state: bool = True


def _stream_for(cfg: HeadlessCfg):
    """The in-process stream of the source (server/operators/source_registry.py), None for zenoh."""
    return make_stream(cfg.loop.source, cfg.operator)


def run_headless(cfg: HeadlessCfg, progress: bool = True) -> dict:
    """Run and return the report (with "state_messages": the state messages published, None in
    lock-step)."""
    stream = _stream_for(cfg)
    if stream is not None:
        cfg.loop.source = stream.source
    store = FrameStore(body_maps=load_body_maps(cfg.body_maps),
                       stale_after_s=cfg.loop.safety.stale_after_s)
    wall_start = time.monotonic()
    state_messages = None
    if not cfg.loop.realtime:
        if stream is None:
            raise ValueError("--fast (lock-step) needs --source synthetic or replay:FILE; an "
                             "external streamer runs in real time")
        loop = TeleopLoop(cfg.loop, store, stream=stream)
        if cfg.calibration_file:
            loop.load_calibration_file(cfg.calibration_file)
        bar = _progress(cfg.duration_s, progress)
        loop.run_lockstep(cfg.duration_s, progress=bar)
        bar(None)
    else:
        loop, state_messages = _run_realtime(cfg, store, stream, progress)
    wall = time.monotonic() - wall_start
    synthetic = isinstance(stream, SyntheticStream)
    return {**build_report(loop, cfg, wall, store, synthetic), "state_messages": state_messages}


def _run_realtime(cfg: HeadlessCfg, store: FrameStore, stream, progress: bool
                  ) -> tuple[TeleopLoop, int | None]:
    """The real-time run; returns the loop and the state messages published (None: off)."""
    # The loop is built before anything can arrive, so the first frames it sees are the
    # stream's first (the operator starts in the calibration pose).
    loop = TeleopLoop(cfg.loop, store)
    if cfg.calibration_file:
        loop.load_calibration_file(cfg.calibration_file)
    with ZenohIngest(store, cfg.zenoh) as ingest:
        state = None
        if cfg.publish_state:  # on the ingest session, as the interactive server does
            state = StatePublisher(ingest.session, loop.sim.joint_names)
            loop.listeners.append(state.on_tick)
        publisher = None
        if stream is not None:
            publisher = ZenohPublisherThread(stream, ZenohCfg(
                mode=cfg.zenoh.mode, listen=[], connect=list(cfg.zenoh.listen)))
        try:
            if publisher is not None:
                publisher.start()
            _wait_for(store, cfg.loop.source, cfg.wait_for_source_s)
            bar = _progress(cfg.duration_s, progress)
            end = cfg.duration_s
            loop.run_realtime(lambda: loop.sim.time >= end or bar(loop.sim.time) is False)
            bar(None)
        finally:
            if publisher is not None:
                publisher.stop()
            if state is not None:
                loop.listeners.remove(state.on_tick)
                state.close()
    return loop, None if state is None else state.sent


def _wait_for(store: FrameStore, source: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while store.latest(source) is None:
        if time.monotonic() > deadline:
            seen = ", ".join(store.sources()) or "none"
            raise ValueError(f"no frames from source {source!r} within {timeout_s:g} s "
                             f"(sources seen: {seen}); is the streamer publishing to this "
                             "server's zenoh endpoint?")
        time.sleep(0.01)


def _progress(total_s: float, enabled: bool):
    """A tqdm bar in simulated seconds; call with None to close."""
    from tqdm import tqdm

    bar = tqdm(total=round(total_s, 1), unit="sim s", disable=not enabled, file=sys.stderr,
               leave=False, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}]")

    def update(t: float | None):
        if t is None:
            bar.close()
            return None
        bar.n = round(min(t, total_s), 1)
        bar.refresh() if int(t * 10) % 5 == 0 else None
        return None

    return update


def build_report(loop: TeleopLoop, cfg: HeadlessCfg, wall_s: float, store: FrameStore,
                 synthetic: bool | None = None) -> dict:
    """The report JSON of a finished run (every field: docs/report.md).

    Args:
        synthetic: Whether the source was the in-process synthetic operator, whose motion and
            its theory the report then carries; None infers it from the source's id.
    """
    calibrated_at = loop.calibrated_at_s
    window = None
    if calibrated_at is not None:
        window = max(loop.sim.time - calibrated_at - cfg.settle_s, 1.0)
    tuning = loop.tuning
    if synthetic is None:
        synthetic = loop.source == "synthetic"
    operator: dict = {"kind": "synthetic" if synthetic else "stream"}
    if synthetic:
        motion = cfg.operator.motion
        omega = 2 * np.pi * motion.frequency_hz
        eta_arms = tuning.eta_by_group["arms"]
        period = cfg.loop.policy_period_s
        # q̇_t differenced over the policy period, or read at the newest sample (LoopCfg).
        velocity = "backward" if cfg.loop.target_velocity == "backward" else "sampled"
        hold = float(zoh_delay(omega, tuning.omega_n, eta_arms, period, tuning.zeta,
                               velocity=velocity))
        exact = float(delay_exact(omega, tuning.omega_n, eta_arms, tuning.zeta))
        half_stream = 0.5 / cfg.operator.rate_hz
        operator.update({
            "motion": motion.motion, "motion_frequency_hz": motion.frequency_hz,
            "theory_ms": {
                "control_delay_exact_H": 1e3 * exact,
                "control_delay_with_hold": 1e3 * hold,
                "e2e": 1e3 * (hold + half_stream),
                "note": "exact -phi/omega of H(s) at the motion's frequency; plus the "
                        "policy-rate hold with the loop's feedforward velocity (zoh_delay: "
                        f"{velocity}); plus half the stream period (the mean age of the newest "
                        "sample at a tick)",
            }})
    health = store.health().get(loop.source)
    frames = {"source": loop.source, "accepted": 0 if health is None else health.frames,
              "rejected": {} if health is None else dict(health.rejected),
              "restarts": 0 if health is None else health.restarts,
              "rate_hz": None if health is None else health.rate_hz}
    # Over the run from settle_s after calibration on: value, window and confidence of each,
    # or None with the reason ("no estimate") rather than a doubtful number.
    estimates = loop.latency.estimates(window if window is not None else 10.0)
    return {
        "e2e_latency_ms": estimates["end_to_end"]["value_ms"],
        "control_delay_ms": estimates["control_delay"]["value_ms"],
        "latency_estimates": estimates,
        # The synthetic operator's motion and its theory sit at the top level, as before.
        **{k: v for k, v in operator.items() if k != "kind"},
        "operator": operator["kind"],
        "frames": frames,
        "tracking": loop.tracking_means(),
        "tracking_by_link": loop.tracking_by_link(),
        "stage_latency_ms": {k: {s: v[s] for s in ("p50", "p99", "max")}
                             for k, v in loop.timing.summary().items()
                             if k != "sample_to_targets"},
        "sample_to_targets_ms": {s: loop.timing.summary()["sample_to_targets"][s]
                                 for s in ("p50", "p99", "max")},
        "rtf": loop.run_sim_s / max(loop.run_wall_s, 1e-9),
        "deadline_misses": loop.deadline_misses,
        "stalls": loop.stalls,
        "ticks": loop.ticks,
        "rejected": store.rejected(),
        "policy": loop.policy.name,
        "base_mode": loop.base_mode,
        "source": loop.source,
        "realtime": cfg.loop.realtime,
        "duration_s": loop.sim.time,
        "wall_s": wall_s,
        "eta": tuning.eta_by_group,
        "eta_indirect": tuning.eta_indirect,
        "omega_n": tuning.omega_n,
        "policy_hz": cfg.loop.policy_hz,
        "timestep": cfg.loop.timestep,
        "calibrated": loop.calibration is not None,
        "calibration_error": loop.calibration_error or None,
        # When and from what it calibrated (frames of which source over which span, or a file),
        # with the measured dimensions and scales.
        "calibration": (None if loop.calibration is None else {
            **loop.calibration_origin, **calibration_summary(loop.calibration)}),
        "safety_holds": loop.safety.holds,
        "policy_inputs": loop.policy_inputs(),
        "handover": loop.handover,
        "pelvis_height_min_m": loop.pelvis_height_min_m,
        # The task scene's state at the end (sim/scenes.py): success, tally, best, attempts.
        "scene": {**loop.scene_status.as_dict(), "objects": list(loop.sim.scene.objects)},
        "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
