"""Calibration as data: saved, loaded again, maps the same frames to the same targets."""

from __future__ import annotations

import numpy as np
import pytest

from controller.mapping import CartesianMapping
from server.errors import CommandRejected
from server.io.ingest import FrameStore
from server.loop import commands as cmd
from server.loop.calibration_store import CalibrationStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator


def run_command(loop, command):
    future = loop.submit(command)
    loop.tick()
    return future.result(timeout=1)


def test_saved_calibration_loaded_again_gives_the_same_targets(tmp_path):
    store = CalibrationStore(tmp_path)
    stream = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="reach")))
    loop = TeleopLoop(LoopCfg(realtime=False, auto_calibrate_after_s=None), FrameStore(),
                      stream=stream, calibrations=store)
    loop.run_lockstep(1.0)  # the operator holds the calibration pose for 2 s
    summary = run_command(loop, cmd.Calibrate())
    assert summary["scale"] == pytest.approx(
        loop.robot_pose.pelvis_height / summary["human_pelvis_height"])
    run_command(loop, cmd.SaveCalibration("alice"))
    assert store.names() == ["alice"]

    live = CartesianMapping(loop.calibration)
    reloaded = CartesianMapping(store.load("alice"))
    frames = [SyntheticOperator(motion=MotionCfg(motion="walk_turn")).link_poses(t)
              for t in np.linspace(0, 8, 40)]
    for positions, quats in frames:
        for a, b in zip(live(positions, quats), reloaded(positions, quats), strict=True):
            np.testing.assert_array_equal(a, b)


def test_bad_names_and_unknown_calibrations_are_refused(tmp_path):
    store = CalibrationStore(tmp_path)
    with pytest.raises(CommandRejected, match="not valid"):
        store.load("../etc/passwd")
    with pytest.raises(CommandRejected, match="no calibration named"):
        store.load("bob")
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(CommandRejected, match="cannot read"):
        store.load("broken")
