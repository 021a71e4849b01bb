"""The headless report (docs/report.md): an external source's report carries no synthetic motion
or theory, but the source's frames and when and from what the calibration was made."""

from __future__ import annotations

from server.app.headless import HeadlessCfg, build_report
from server.io.ingest import FrameStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator


def test_a_streamed_source_reports_its_frames_and_calibration_but_no_motion():
    stream = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="reach")), source="mocap")
    cfg = HeadlessCfg(loop=LoopCfg(realtime=False, source="mocap"), duration_s=2.0)
    loop = TeleopLoop(cfg.loop, FrameStore(), stream=stream)
    loop.run_lockstep(2.0)
    report = build_report(loop, cfg, 1.0, loop.store)
    assert report["operator"] == "stream" and report["source"] == "mocap"
    assert not {"motion", "motion_frequency_hz", "theory_ms"} & set(report)
    # 120 Hz for 2 s, the loop takes the newest frame each tick: every frame it pumped counted.
    assert report["frames"]["accepted"] == loop.store.health()["mocap"].frames > 200
    assert report["frames"]["rejected"] == {}
    calibration = report["calibration"]
    assert calibration["source"] == "mocap" and calibration["at_s"] == loop.calibrated_at_s
    assert calibration["frames"] >= 20 and 0.4 <= calibration["span_s"] <= 0.5
    assert calibration["scale"] == loop.calibration.scale

    synthetic = build_report(loop, cfg, 1.0, loop.store, synthetic=True)
    assert synthetic["operator"] == "synthetic" and synthetic["motion"] == "reciprocate"
    assert synthetic["theory_ms"]["e2e"] > synthetic["theory_ms"]["control_delay_exact_H"]
