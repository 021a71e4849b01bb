"""Commands applied by the loop: tuning, calibration, source, policy, motion, resume.

A mixin of TeleopLoop (see server/loop/teleop_loop.py). Commands are drained at the top of a
tick, in the loop thread; each answers through its Future with a result dict or the
CommandRejected that says why nothing changed. No command may kill the loop.
"""

from __future__ import annotations

from dataclasses import replace

from controller.calibration import MappingCalibration, calibrate
from controller.errors import CalibrationError
from controller.mapping import CartesianMapping
from server.errors import CommandRejected, ServerError
from server.loop import commands as cmd
from server.loop.calibration_store import CalibrationStore
from server.loop.policy_building import policy_base_mode
from server.loop.status import calibration_summary
from server.loop.tuning import updated


class LoopCommands:
    """Command handling of a TeleopLoop."""

    def _apply_commands(self) -> None:
        answers = []
        for pending in self.commands.drain():
            if not cmd.claim(pending.future):
                continue  # the sender timed out and cancelled it: it must not take effect
            try:
                answers.append((pending.future, self._apply(pending.command), None))
            except (CommandRejected, CalibrationError) as exc:
                answers.append((pending.future, None, CommandRejected(str(exc))))
            except Exception as exc:  # noqa: BLE001 - no command may kill the loop
                answers.append((pending.future, None, CommandRejected(
                    f"{type(pending.command).__name__} failed: {type(exc).__name__}: {exc}")))
        if not answers:
            return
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

    def _apply(self, command: cmd.Command):
        handler = self.command_handlers.get(type(command))
        if handler is not None:
            return handler(command)
        if isinstance(command, cmd.SetTuning):
            fields = {k: v for k, v in vars(command).items() if v is not None}
            self.tuning = updated(self.tuning, **fields)
            self._kp, self._kd, self._eta = self.gains.compute(self.tuning)
            return self.tuning.as_dict()
        if isinstance(command, cmd.Calibrate):
            frame = self.store.latest(self.source)
            if frame is None:
                raise CommandRejected(f"no frames from source {self.source!r}: is the streamer "
                                      "running and mapped to all six links?")
            age_s = (self.clock_ns() - frame.receive_ns) * 1e-9
            if age_s > self.cfg.safety.stale_after_s:
                raise CommandRejected(f"the newest frame from {self.source!r} is {age_s:.1f} s "
                                      "old: calibrate on a live stream")
            if command.operator and self.calibrations is not None:
                self.calibrations.check_name(command.operator)  # refuse before changing anything
            calibration = calibrate(frame.positions, frame.quats, self.robot_pose)
            self._set_calibration(calibration, command.operator)
            summary = calibration_summary(calibration)
            if command.operator and self.calibrations is not None:
                summary["saved"] = str(self.calibrations.save(command.operator, calibration))
            return summary
        if isinstance(command, cmd.SaveCalibration):
            if self.calibration is None:
                raise CommandRejected("nothing to save: calibrate first")
            path = self._store().save(command.name, self.calibration)
            self.calibration_name = command.name
            return {"saved": str(path)}
        if isinstance(command, cmd.LoadCalibration):
            calibration = self._store().load(command.name)
            self._set_calibration(calibration, command.name)
            return calibration_summary(calibration)
        if isinstance(command, cmd.SetSource) and command.source.startswith("replay:"):
            if self.source_handler is None:
                raise CommandRejected("this server cannot replay files")
            try:
                source = self.source_handler(command.source.removeprefix("replay:"))
            except (OSError, ValueError, ServerError) as exc:
                raise CommandRejected(f"cannot replay {command.source}: {exc}") from None
            self.source = source
            self._last_seq = None
            self._first_capture_ns = None
            return {"source": self.source}
        if isinstance(command, cmd.SetSource):
            if command.source not in self.known_sources():
                known = ", ".join(self.known_sources()) or "none seen yet"
                raise CommandRejected(f"unknown source {command.source!r} (seen: {known})")
            self.source = command.source
            self._last_seq = None
            self._first_capture_ns = None
            return {"source": self.source}
        if isinstance(command, cmd.SetPolicy):
            policy_base_mode(command.policy)  # validates the name first
            self._build(command.policy)
            return {"policy": self.policy.name, "base_mode": self.base_mode}
        if isinstance(command, cmd.Resume):
            frame = self.store.latest(self.source)
            fresh = frame is not None and (
                self.clock_ns() - frame.receive_ns <= self.cfg.safety.stale_after_s * 1e9)
            self.safety.resume(fresh, self._mapping is not None)
            self.policy.reset(self._robot_state(), self.default_pose)
            return {"safety": self.safety.state}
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

    def _set_calibration(self, calibration: MappingCalibration, name: str | None) -> None:
        self.calibration = calibration
        self.calibration_name = name
        self.calibration_error = ""
        self._mapping = CartesianMapping(calibration)
        self.calibrated_at_s = self.sim.time
        self.latency.clear()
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

