"""Commands applied by the loop: tuning, calibration, source, policy, motion, resume.

A mixin of TeleopLoop (see server/loop/teleop_loop.py). Commands are drained at the top of a
tick, in the loop thread; each answers through its Future with a result dict or the
CommandRejected that says why nothing changed. No command may kill the loop, and none may stall
it: what needs the disk, the network or a rebuild runs on a worker thread (`cmd.Deferred`).
"""

from __future__ import annotations

import time
from concurrent.futures import Future
from dataclasses import dataclass, replace
from pathlib import Path

from controller.calibration import MappingCalibration, calibrate
from controller.engage import hand_gap
from controller.errors import CalibrationError
from controller.mapping import CartesianMapping
from controller.pose_check import (
    STILL_WINDOW_S,
    check_calibration_pose,
    check_stillness,
    mean_sample,
)
from server.errors import CommandRejected, ServerError
from server.loop import commands as cmd
from server.loop.calibration_store import CalibrationStore
from server.loop.policy_building import policy_spec_or_refuse
from server.loop.status import calibration_summary
from server.loop.tuning import updated
from sim.errors import SimError
from sim.scenes import SceneStatus, check_throw_speed, scene_spec

# At most this many commands prepare off the loop thread at once; more are refused (a client
# cannot pile up threads and simulations without bound).
MAX_IN_FLIGHT = 4


@dataclass
class _InFlight:
    """A deferred command between its steps: `work` is the Future of its current off-loop step,
    `claimed` whether the loop has claimed it (its commit step then runs)."""

    pending: cmd._Pending
    deferred: cmd.Deferred
    work: Future
    claimed: bool = False


class LoopCommands:
    """Command handling of a TeleopLoop.

    A command that needs the file system, the network, a child process or heavy construction
    (a policy switch, a replay, saving or loading a calibration) is a `cmd.Deferred`: its work
    runs on a worker thread while the loop keeps ticking, and the loop only swaps the result
    in at the top of a later tick, where the command's Future resolves. Every other command is
    applied at once. In lock-step the loop waits for the worker in the same tick, so runs stay
    deterministic (simulated time does not move meanwhile).
    """

    def _apply_commands(self) -> None:
        start_ns = time.perf_counter_ns()
        answers: list = []
        worked = self._advance_in_flight(answers)
        for pending in self.commands.drain():
            worked = True
            if pending.future.cancelled():
                continue  # the sender timed out and cancelled it: it must not take effect
            try:
                deferred = self._deferred(pending.command)
            except Exception as exc:  # noqa: BLE001 - a refusal before anything started
                if cmd.claim(pending.future):
                    answers.append((pending.future, None, self._rejection(pending, exc)))
                continue
            if deferred is not None:
                self._start_in_flight(pending, deferred, answers)
                continue
            if not cmd.claim(pending.future):
                continue
            try:
                answers.append((pending.future, self._apply(pending.command), None))
            except Exception as exc:  # noqa: BLE001 - no command may kill the loop
                answers.append((pending.future, None, self._rejection(pending, exc)))
        if not self.cfg.realtime:
            while self._in_flight:  # lock-step: finish them in this tick
                self._in_flight[0].work.exception()  # waits, raises nothing
                self._advance_in_flight(answers)
        if answers:
            self._publish_and_answer(answers)
        if worked:
            elapsed_ms = (time.perf_counter_ns() - start_ns) * 1e-6
            self.command_times_ms.append(elapsed_ms)
            self.command_time_max_ms = max(self.command_time_max_ms, elapsed_ms)

    @staticmethod
    def _rejection(pending: cmd._Pending, exc: BaseException) -> CommandRejected:
        if isinstance(exc, (CommandRejected, CalibrationError)):
            return exc if isinstance(exc, CommandRejected) else CommandRejected(str(exc))
        return CommandRejected(
            f"{type(pending.command).__name__} failed: {type(exc).__name__}: {exc}")

    def _start_in_flight(self, pending: cmd._Pending, deferred: cmd.Deferred, answers) -> None:
        if len(self._in_flight) >= MAX_IN_FLIGHT:
            if cmd.claim(pending.future):
                answers.append((pending.future, None, CommandRejected(
                    f"the loop is still preparing {len(self._in_flight)} commands (a policy, "
                    "a replay or a calibration file): try again when they are done")))
            return
        self._in_flight.append(_InFlight(pending, deferred, cmd.run_off_loop(deferred.prepare)))

    def _advance_in_flight(self, answers) -> bool:
        """Take every deferred command whose off-loop step has finished one step further, in
        submission order among those finished; True if any moved."""
        moved = False
        still: list[_InFlight] = []
        for item in self._in_flight:
            if not item.work.done():
                still.append(item)
                continue
            moved = True
            future, deferred = item.pending.future, item.deferred
            error = item.work.exception()
            if error is not None:
                if item.claimed or cmd.claim(future):
                    answers.append((future, None, self._rejection(item.pending, error)))
                continue
            prepared = item.work.result()
            if not item.claimed:
                if not cmd.claim(future):  # cancelled while it was prepared: drop it
                    if deferred.discard is not None:
                        cmd.run_off_loop(lambda d=deferred.discard, p=prepared: d(p),
                                         name="loop-discard")
                    continue
                item.claimed = True
                if deferred.commit is not None:
                    item.work = cmd.run_off_loop(lambda c=deferred.commit, p=prepared: c(p),
                                                 name="loop-commit")
                    still.append(item)
                    continue
            try:
                answers.append((future, deferred.install(prepared), None))
            except Exception as exc:  # noqa: BLE001 - no command may kill the loop
                answers.append((future, None, self._rejection(item.pending, exc)))
        self._in_flight = still
        return moved

    def _publish_and_answer(self, answers) -> None:
        self.commands_applied += len(answers)
        # Publish the new state before answering, so whoever reads the status right after the
        # answer sees what the commands did.
        self._status_dirty = True
        previous, snapshot = self._snapshot, self._make_snapshot(None, None, None)
        if previous.qpos.shape == snapshot.qpos.shape:  # same robot: keep what it was tracking
            snapshot = replace(snapshot, target_positions=previous.target_positions,
                               target_quats=previous.target_quats,
                               operator_positions=previous.operator_positions,
                               operator_quats=previous.operator_quats)
        self._snapshot = snapshot
        for future, result, error in answers:
            cmd.resolve(future, result, error)

    def _deferred(self, command: cmd.Command) -> cmd.Deferred | None:
        """The off-loop plan of `command`, or None if it is applied at once. Runs in the loop
        thread before the command is claimed, so it changes nothing; it may refuse at once
        (CommandRejected) where a cheap check in memory suffices."""
        handler = self.deferred_handlers.get(type(command))
        if handler is not None:
            return handler(command)
        if isinstance(command, cmd.SetPolicy):
            policy_spec_or_refuse(command.policy)  # an unknown name needs no worker
            return cmd.Deferred(prepare=lambda: self._prepare_build(command.policy),
                                install=self._install_policy)
        if isinstance(command, cmd.SetScene) and command.scene != self.scene_name:
            scene = self._checked_scene(command)
            return cmd.Deferred(prepare=lambda: self._prepare_build(self._policy_name, scene),
                                install=self._install_scene)
        if isinstance(command, cmd.SetSource) and command.source.startswith("replay:"):
            return self._replay_plan(command.source)
        if isinstance(command, cmd.SaveCalibration):
            store = self._store()
            store.check_name(command.name)
            calibration = self.calibration
            if calibration is None:
                raise CommandRejected("nothing to save: calibrate first")

            def saved(path: Path) -> dict:
                if self.calibration is calibration:  # not replaced while it was written
                    self.calibration_name = command.name
                return {"saved": str(path)}

            return cmd.Deferred(prepare=lambda: store.prepare_save(command.name, calibration),
                                commit=store.commit_save, discard=store.abandon_save,
                                install=saved)
        if isinstance(command, cmd.LoadCalibration):
            store = self._store()
            store.check_name(command.name)

            def loaded(calibration: MappingCalibration) -> dict:
                self._set_calibration(calibration, command.name)
                return calibration_summary(calibration)

            return cmd.Deferred(prepare=lambda: store.load(command.name), install=loaded)
        if (isinstance(command, cmd.Calibrate) and command.operator
                and self.calibrations is not None):
            return self._calibrate_and_save_plan(command.operator)
        return None

    def _checked_scene(self, command) -> str:
        """The scene `command` asks for, with its throw speed taken, or CommandRejected."""
        try:
            scene = scene_spec(command.scene).name if hasattr(command, "scene") else None
            if command.throw_speed_mps is not None:
                self.throw_speed_mps = check_throw_speed(command.throw_speed_mps)
        except (SimError, ValueError) as exc:
            raise CommandRejected(str(exc)) from None
        return scene or self.scene_name

    def _scene_answer(self) -> dict:
        return {"scene": self.scene_name, "throw_speed_mps": self.throw_speed_mps,
                "objects": list(self.sim.scene.objects)}

    def _install_scene(self, built) -> dict:
        self._install_build(built)
        return self._scene_answer()

    def _install_policy(self, built) -> dict:
        self._install_build(built)
        return {"policy": self.policy.name, "base_mode": self.base_mode}

    def _replay_plan(self, source: str) -> cmd.Deferred:
        handler = self.source_handler
        if handler is None:
            raise CommandRejected("this server cannot replay files")
        path = source.removeprefix("replay:")

        def prepare():
            try:
                return handler(path)
            except (OSError, ValueError, ServerError) as exc:
                raise CommandRejected(f"cannot replay {source}: {exc}") from None

        def install(prepared) -> dict:
            # The handler returns (source id, start) to start publishing only once the switch
            # takes effect, or just the id of a stream it has started.
            source_id, start = prepared if isinstance(prepared, tuple) else (prepared, None)
            if start is not None:
                start()
            self.source = source_id
            self._last_seq = None
            self._first_capture_ns = None
            self._engage_pending = True  # another operator: engage softly onto their pose
            self.pose_window.clear()  # never calibrate one operator on another's frames
            return {"source": self.source}

        return cmd.Deferred(prepare=prepare, install=install)

    def _calibrate_and_save_plan(self, operator: str) -> cmd.Deferred:
        store = self._store()
        store.check_name(operator)  # refuse before changing anything
        calibration, origin = self._calibration_from_stream()

        def install(path: Path) -> dict:
            self._set_calibration(calibration, operator, origin)
            return {**calibration_summary(calibration), "saved": str(path)}

        return cmd.Deferred(prepare=lambda: store.prepare_save(operator, calibration),
                            commit=store.commit_save, discard=store.abandon_save,
                            install=install)

    def _calibration_from_stream(self) -> tuple[MappingCalibration, dict]:
        """A calibration from the active source's last half second of frames; refuses a missing
        or stale stream (saying why its frames are rejected, if they are), or an operator not
        still or not in the pose (CalibrationError). Returns it with what it was made from."""
        frame = self.store.latest(self.source)
        health = self.store.health().get(self.source)
        why = (f" (its frames are being rejected: {health.last_rejection})"
               if health is not None and health.last_rejection else "")
        if frame is None:
            raise CommandRejected(f"no frames from source {self.source!r}{why}: is the streamer "
                                  "running and mapped to all six links?")
        age_s = (self.clock_ns() - frame.receive_ns) * 1e-9
        if age_s > self.cfg.safety.stale_after_s:
            raise CommandRejected(f"the newest frame from {self.source!r} is {age_s:.1f} s "
                                  f"old{why}: calibrate on a live stream")
        return self._calibration_from_window()

    def calibration_check(self) -> dict:
        """Whether calibrating now would be accepted: {"ready": bool, "problems": [sentence]},
        the same checks as Calibrate on the same half second of frames (for a live read-out)."""
        frame = self.store.latest(self.source)
        if frame is None or (self.clock_ns() - frame.receive_ns
                             > self.cfg.safety.stale_after_s * 1e9):
            return {"ready": False, "problems": [f"no live frames from source {self.source!r}"]}
        times, positions, quats = self.pose_window.arrays(STILL_WINDOW_S)
        problems = check_stillness(times, positions)
        if len(times):
            problems += check_calibration_pose(*mean_sample(positions, quats))
        return {"ready": not problems, "problems": problems}

    def _calibration_from_window(self, window_s: float = STILL_WINDOW_S
                                 ) -> tuple[MappingCalibration, dict]:
        """A calibration on the mean pose of the last `window_s` [s] of the active source's
        frames (0: the newest frame); refuses an operator who moved in it, or one not in the pose
        (CalibrationError, every problem in words). Returns it with what it was made from: the
        source, the number of frames and their span [s]."""
        times, positions, quats = self.pose_window.arrays(window_s)
        problems = check_stillness(times, positions, window_s)
        mean_p, mean_q = mean_sample(positions, quats) if len(times) else (None, None)
        if mean_p is not None:
            problems += check_calibration_pose(mean_p, mean_q)
        if problems:
            raise CalibrationError(problems)
        calibration = calibrate(mean_p, mean_q, self.robot_pose)
        return calibration, {"source": self.source, "frames": int(len(times)),
                             "span_s": float(times[-1] - times[0])}

    def _apply(self, command: cmd.Command):
        handler = self.command_handlers.get(type(command))
        if handler is not None:
            return handler(command)
        if isinstance(command, cmd.SetTuning):
            fields = {k: v for k, v in vars(command).items() if v is not None}
            self.tuning = updated(self.tuning, **fields)
            self._kp, self._kd, self._eta = self.gains.compute(self.tuning)
            return self.tuning.as_dict()
        if isinstance(command, cmd.Calibrate):  # without a name to save it under
            calibration, origin = self._calibration_from_stream()
            self._set_calibration(calibration, None, origin)
            return calibration_summary(calibration)
        if isinstance(command, cmd.SetSource):
            if command.source not in self.known_sources():
                known = ", ".join(self.known_sources()) or "none seen yet"
                raise CommandRejected(f"unknown source {command.source!r} (seen: {known})")
            self.source = command.source
            self._last_seq = None
            self._first_capture_ns = None
            self._engage_pending = True  # another operator: engage softly onto their pose
            self.pose_window.clear()  # never calibrate one operator on another's frames
            return {"source": self.source}
        if isinstance(command, cmd.Resume):
            frame = self.store.latest(self.source)
            fresh = frame is not None and (
                self.clock_ns() - frame.receive_ns <= self.cfg.safety.stale_after_s * 1e9)
            if fresh and self._mapping is not None and not command.confirm:
                gap, hand = hand_gap(self._robot_state().link_positions,
                                     self._mapping(frame.positions, frame.quats)[0])
                if gap > self.cfg.engage_gate_m:
                    raise CommandRejected(
                        f"not resumed: the operator's {hand} maps {gap:.2f} m from the robot's "
                        f"(more than {self.cfg.engage_gate_m:.2f} m); move towards the robot's "
                        "pose, or confirm to engage anyway (the targets then travel there over "
                        f"{self.cfg.engage_s:g} s)")
            self.safety.resume(fresh, self._mapping is not None)
            self.policy.reset(self._robot_state(), self.default_pose)
            return {"safety": self.safety.state}
        if isinstance(command, (cmd.SetScene, cmd.ResetScene)):  # the scene in force
            self._checked_scene(command)
            self.sim.reset_scene(self.throw_speed_mps)
            self.scene_status = SceneStatus(self.scene_name, attempts=self.sim.scene.attempts)
            return self._scene_answer()
        if isinstance(command, cmd.SetMotion):
            if self.motion_handler is None:
                raise CommandRejected("this server runs no synthetic operator")
            try:
                return self.motion_handler(command.motion)
            except ServerError as exc:
                raise CommandRejected(str(exc)) from None
        raise CommandRejected(f"{type(command).__name__} is not supported by this server")

    def _store(self) -> CalibrationStore:
        if self.calibrations is None:
            raise CommandRejected("this server has no calibration folder")
        return self.calibrations

    def set_calibration(self, calibration: MappingCalibration, name: str | None = None) -> None:
        """Use `calibration` from now on (call from the loop thread, e.g. a command handler)."""
        self._set_calibration(calibration, name)

    def _set_calibration(self, calibration: MappingCalibration, name: str | None,
                         origin: dict | None = None) -> None:
        """Use `calibration`; `origin` says which frames it came from (None: a file)."""
        self.calibration = calibration
        self.calibration_name = name
        self.calibration_origin = {
            "at_s": self.sim.time, "name": name,
            **(origin or {"source": None, "frames": 0, "span_s": 0.0})}
        self.calibration_error = ""
        self._mapping = CartesianMapping(calibration)
        self.calibrated_at_s = self.sim.time
        self.latency.clear()
        self._engage_pending = True  # a new mapping: engage softly onto it
        # Teleoperation starts at the next tick that sees a fresh stream (SafetyMonitor.update).

    def load_calibration_file(self, path: str) -> None:
        """Use a saved calibration file instead of calibrating (e.g. `--calibration FILE`)."""
        from server.loop.calibration_store import load_calibration_file

        self._set_calibration(load_calibration_file(path), str(path))

    def known_sources(self) -> list[str]:
        sources = set(self.store.sources())
        if self.stream is not None:
            sources.add(getattr(self.stream, "source", self.source))
        return sorted(sources)

