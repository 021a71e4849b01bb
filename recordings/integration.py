"""Wiring a Recorder to a running TeleopLoop from outside it.

`attach(loop, recorder)` adds the recorder as a tick listener, taps the frame store for the raw
input stream, records recalibrations as events, and answers `cmd.Recording` commands in the
loop thread (stop and discard never wait for the disk there; start creates the episode folder;
export runs on a thread of its own) through the loop's `command_handlers[cmd.Recording]` hook.
"""

from __future__ import annotations

from collections.abc import Callable

from recordings.errors import RecordingError
from server.app.scheduling import lower_current_thread
from server.errors import CommandRejected
from server.loop import commands as cmd

__all__ = ["attach", "loop_meta"]


def _scene(loop) -> tuple[str, list[str]]:
    """The loop's task scene and its objects' body names (the rows of the `objects` column)."""
    scene = getattr(loop, "scene_name", "none")
    runtime = getattr(loop.sim, "scene", None)
    return str(scene), list(getattr(runtime, "objects", ()))


def loop_meta(loop) -> dict:
    """What an episode stores about the loop: joint names, rates, policy, base mode, gains, the
    task scene ("scene"; "scene_objects": body names in the order of the `objects` column's
    rows; "throw_speed_mps": the `catch` scene's throw speed [m/s])."""
    cfg = loop.cfg
    scene, objects = _scene(loop)
    meta = {"joint_names": list(loop.sim.joint_names), "policy_hz": cfg.policy_hz,
            "timestep": cfg.timestep, "decimation": cfg.decimation,
            "policy": getattr(loop.policy, "name", str(loop.policy)),
            "base_mode": loop.base_mode, "source": loop.source, "realtime": cfg.realtime,
            "calibration_name": loop.calibration_name, "clock_ns": loop.clock_ns(),
            "sim_time_s": loop.sim.time, "scene": scene, "scene_objects": objects,
            "throw_speed_mps": getattr(loop, "throw_speed_mps", None)}
    tuning = getattr(loop, "tuning", None)
    if tuning is not None and hasattr(tuning, "as_dict"):
        meta["tuning"] = tuning.as_dict()
    return meta


def _calibration(loop) -> dict | None:
    calibration = getattr(loop, "calibration", None)
    return None if calibration is None else calibration.to_dict()


def _export_in_background(root, report: dict) -> dict:
    """Export every finished episode to `root/datasets/lerobot-<time>` off the loop thread;
    `report["last"]` follows it (exporting, then the summary or the error) for the status."""
    import threading
    import time
    from pathlib import Path

    from recordings.dataset.export_lerobot import ExportCfg, export_lerobot

    out = Path(root) / "datasets" / time.strftime("lerobot-%Y%m%d-%H%M%S")
    result: dict = {"out": str(out), "state": "exporting"}
    report["last"] = result

    def run() -> None:
        lower_current_thread()  # minutes of CPU (video): not at the server's real-time priority
        try:
            result.update(export_lerobot(
                ExportCfg(out=out, root=Path(root)), progress=False,
                on_progress=lambda state: result.__setitem__("progress", state)))
            result["state"] = "done"
        except Exception as exc:  # noqa: BLE001 - reported in the status, never raised
            result.update(state="failed", error=f"{type(exc).__name__}: {exc}")

    threading.Thread(target=run, name="export", daemon=True).start()
    return {"exporting": str(out)}


def attach(loop, recorder) -> Callable[[], None]:
    """Connect `recorder` to `loop`; returns a function that disconnects it.

    Besides the ticks, the episode gets an event when the calibration ("calibration": its
    `to_dict()`), the tuning ("tuning": ω_n, ζ, η per group, `Tuning.as_dict()`), the policy
    ("policy": name and base mode) or the task scene ("scene": name and objects) changes
    mid-episode; per-tick kp, kd, η and the scene's columns follow in the ticks.
    """
    seen = {"calibration": getattr(loop, "calibration", None),
            "tuning": getattr(loop, "tuning", None), "policy": getattr(loop, "policy", None),
            "scene": getattr(loop, "scene_name", "none")}
    exports: dict = {"last": None}
    if hasattr(loop, "status_extras"):
        loop.status_extras["export"] = lambda: exports["last"]

    def on_tick(record) -> None:
        recorder.on_tick(record)
        calibration = loop.calibration
        if calibration is not seen["calibration"]:
            seen["calibration"] = calibration
            if calibration is not None and recorder.is_recording:
                recorder.on_event("calibration", calibration.to_dict(), record.time_s)
        # Identity checks only (a change makes new objects): nothing here costs the loop.
        tuning = getattr(loop, "tuning", None)
        if tuning is not seen["tuning"]:
            seen["tuning"] = tuning
            if recorder.is_recording and hasattr(tuning, "as_dict"):
                recorder.on_event("tuning", tuning.as_dict(), record.time_s)
        policy = getattr(loop, "policy", None)
        if policy is not seen["policy"]:
            seen["policy"] = policy
            if recorder.is_recording:
                recorder.on_event("policy", {"policy": getattr(policy, "name", str(policy)),
                                             "base_mode": getattr(loop, "base_mode", None)},
                                  record.time_s)
        scene_name = getattr(loop, "scene_name", "none")
        if scene_name != seen["scene"]:  # one string comparison a tick
            seen["scene"] = scene_name
            if recorder.is_recording:
                scene, objects = _scene(loop)
                recorder.on_event("scene", {"scene": scene, "objects": objects}, record.time_s)

    def handle(command: cmd.Recording) -> dict:
        try:
            if command.action == "start":
                episode = recorder.start(command.task, _calibration(loop), loop_meta(loop))
                # An episode's success is its own: the scene's tally starts again with it (the
                # objects stay where they are; a reset is the operator's choice).
                runtime = getattr(getattr(loop, "sim", None), "scene", None)
                if runtime is not None:
                    runtime.clear_tally()
                return {"episode": episode, "task": command.task, "status": "recording"}
            if command.action == "stop":
                return recorder.stop(wait=False)
            if command.action == "discard":
                return recorder.discard(wait=False)
            if command.action == "export":
                return _export_in_background(recorder.root, exports)
        except RecordingError as exc:
            raise CommandRejected(str(exc)) from None
        raise CommandRejected(f"unknown recording action {command.action!r} "
                              "(choose start, stop, discard or export)")

    loop.listeners.append(on_tick)
    store = getattr(loop, "store", None)
    tap = recorder.tap  # one bound method: remove_tap compares by identity
    if hasattr(store, "add_tap"):
        store.add_tap(tap)
    loop.command_handlers[cmd.Recording] = handle

    def detach() -> None:
        if on_tick in loop.listeners:
            loop.listeners.remove(on_tick)
        if hasattr(store, "remove_tap"):
            store.remove_tap(tap)
        loop.command_handlers.pop(cmd.Recording, None)

    return detach
