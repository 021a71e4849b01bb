"""Commands change everything they say or nothing at all, and none reaches past its sender."""

from __future__ import annotations

import pytest

from server.errors import CommandRejected
from server.io.ingest import FrameStore
from server.loop import commands as cmd
from server.loop.calibration_store import CalibrationStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator


class CutStream:
    """The synthetic stream, cut off at `stop_s` (a streamer that dies)."""

    def __init__(self, stop_s: float = 1e9):
        self.inner = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="reach")))
        self.source, self.stop_s = self.inner.source, stop_s

    def payloads_until(self, t_s: float):
        return self.inner.payloads_until(min(t_s, self.stop_s))


def loop_with(tmp_path, stop_s: float = 1e9, **cfg) -> TeleopLoop:
    return TeleopLoop(LoopCfg(realtime=False, **cfg), FrameStore(), stream=CutStream(stop_s),
                      calibrations=CalibrationStore(tmp_path))


def apply(loop: TeleopLoop, command: cmd.Command):
    future = loop.submit(command)
    loop.tick()
    return future.result(timeout=1)


def test_a_policy_that_cannot_run_here_changes_nothing(tmp_path):
    loop = loop_with(tmp_path, policy_hz=100.0)  # loco-ik's network runs at 50 Hz only
    loop.run_lockstep(1.5)
    sim, time_s = loop.sim, loop.sim.time
    with pytest.raises(CommandRejected, match="50 Hz"):
        apply(loop, cmd.SetPolicy("loco-ik"))
    assert loop.policy.name == "ik" and loop.base_mode == "harness" and loop.sim is sim
    assert loop.sim.time >= time_s


def test_a_policy_switch_keeps_simulated_time(tmp_path):
    loop = loop_with(tmp_path)
    loop.run_lockstep(2.0)
    apply(loop, cmd.SetPolicy("ik"))
    assert loop.sim.time == pytest.approx(2.02, abs=1e-9)  # 100 ticks, the switch's tick, +1


def test_a_command_its_sender_cancelled_is_not_applied(tmp_path):
    loop = loop_with(tmp_path)
    future = loop.submit(cmd.SetTuning(eta=0.5))
    assert future.cancel()  # the API gave up waiting (and answered 503)
    loop.tick()
    assert loop.tuning.eta_by_group["arms"] == 0.9


def test_calibrating_under_a_bad_name_changes_nothing(tmp_path):
    loop = loop_with(tmp_path, auto_calibrate_after_s=None)
    loop.run_lockstep(1.0)
    with pytest.raises(CommandRejected, match="not valid"):
        apply(loop, cmd.Calibrate(operator="../bob"))
    assert loop.calibration is None and CalibrationStore(tmp_path).names() == []
    summary = apply(loop, cmd.Calibrate(operator="bob"))
    assert summary["saved"].endswith("bob.json") and loop.calibration_name == "bob"


def test_calibrating_on_a_dead_stream_is_refused(tmp_path):
    loop = loop_with(tmp_path, stop_s=1.0, auto_calibrate_after_s=None)
    loop.run_lockstep(2.0)
    with pytest.raises(CommandRejected, match="old: calibrate on a live stream"):
        apply(loop, cmd.Calibrate())
    assert loop.calibration is None


def test_a_loaded_calibration_waits_for_the_stream_instead_of_holding(tmp_path):
    first = loop_with(tmp_path)
    first.run_lockstep(1.5)
    apply(first, cmd.SaveCalibration("alice"))
    loop = TeleopLoop(LoopCfg(realtime=False), FrameStore(), stream=None,
                      calibrations=CalibrationStore(tmp_path))
    loop.load_calibration_file(str(tmp_path / "alice.json"))
    loop.run_lockstep(1.0)  # no operator yet: waiting, not a safe hold
    assert loop.snapshot.safety == "waiting" and loop.safety.holds == 0
    loop.stream = CutStream()
    loop.run_lockstep(1.0)
    assert loop.snapshot.safety == "running" and loop.safety.holds == 0
