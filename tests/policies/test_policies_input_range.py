"""The read-out of how far a student's inputs lie from its training data (policies/input_range.py).

Expected values come from the definition |z| = |o - mean| / std, computed here on vectors built
for it; the shipped student's own normalisation is read independently from its ONNX graph with
`onnx`; the loop's status is read from a real lock-step run with the shipped student.
"""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from onnx import numpy_helper

from console.format import latency_tracking_markdown
from controller.links import LINK_NAMES
from policies.input_range import UNLIKE_TRAINING_Z, InputRange, input_names
from policies.observation import student_gait_layout
from policies.training.student_policy import SHIPPED_STUDENT, StudentPolicy

JOINTS = [f"joint_{k}" for k in range(29)]


def test_the_window_median_of_the_largest_deviation_decides_and_names_the_input():
    names = ["a", "b", "c"]
    monitor = InputRange(np.zeros(3), np.array([1.0, 2.0, 0.5]), names, window_ticks=4,
                         period_s=0.02)
    assert monitor.summary()["median_z"] is None and not monitor.unlike_training
    for _ in range(3):  # until the window is full there is no median
        monitor.update(np.array([0.0, 40.0, 0.0]))
    assert monitor.median_z is None and monitor.summary()["worst_input"] == "b"
    monitor.reset()
    for _ in range(4):  # |z| = (1, 1.5, 2): largest 2 at "c"
        monitor.update(np.array([1.0, -3.0, 1.0]))
    summary = monitor.summary()
    assert summary["median_z"] == pytest.approx(2.0) and not summary["unlike_training"]
    # One tick far out does not make the window unlike training; half of the window does.
    monitor.update(np.array([0.0, 40.0, 0.0]))  # |z| 20 at "b"
    assert not monitor.unlike_training and monitor.summary()["worst_input"] == "b"
    assert monitor.summary()["worst_z"] == pytest.approx(20.0)
    monitor.update(np.array([0.0, 40.0, 0.0]))
    monitor.update(np.array([0.0, 0.0, 9.0]))  # |z| 18 at "c"
    assert monitor.median_z == pytest.approx((18.0 + 20.0) / 2)  # window: 2, 20, 20, 18
    assert monitor.unlike_training and monitor.first_unlike_tick == 9  # 3 + 4 + 2
    assert monitor.unlike_s == pytest.approx(0.04)  # two ticks of 20 ms so far
    assert monitor.summary()["peak_median_z"] == pytest.approx(19.0)
    monitor.reset()
    assert monitor.median_z is None and monitor.unlike_s == pytest.approx(0.04)
    with pytest.raises(ValueError, match="one size"):
        InputRange(np.zeros(3), np.ones(2), names, 4, 0.02)
    with pytest.raises(ValueError, match="positive"):
        InputRange(np.zeros(3), np.array([1.0, 0.0, 1.0]), names, 4, 0.02)


def test_inputs_are_named_by_term_link_and_joint():
    layout = student_gait_layout()
    names = input_names(layout, JOINTS)
    assert len(names) == layout.size
    velocities = layout.slices()["ref_link_velocities"]
    # Six numbers per link in LINK_NAMES order: linear (3), then angular (3).
    right_foot = velocities.start + 6 * LINK_NAMES.index("right_foot")
    assert names[right_foot] == "ref_link_velocities: right_foot linear"
    assert names[right_foot + 3] == "ref_link_velocities: right_foot angular"
    poses = layout.slices()["ref_link_poses"]  # nine per link, the pelvis left out
    assert names[poses.start] == f"ref_link_poses: {LINK_NAMES[1]} position"
    assert names[poses.start + 3] == f"ref_link_poses: {LINK_NAMES[1]} rotation"
    assert names[layout.slices()["joint_vel"].start + 7] == "joint_vel: joint_7"


def test_the_student_reads_its_own_normalisation_and_flags_an_input_far_out():
    from policies.training.config import quick_cfg
    from policies.training.rollout import training_setup

    student = StudentPolicy(SHIPPED_STUDENT, training_setup(quick_cfg()).joint_names)
    weights = {t.name: numpy_helper.to_array(t)
               for t in onnx.load(str(SHIPPED_STUDENT)).graph.initializer}
    mean, std = weights["obs_mean"].astype(float), weights["obs_std"].astype(float)
    monitor = student.input_range
    assert monitor is not None
    for _ in range(100):  # the training mean: no input is out
        student.act(mean.astype(np.float32))
    assert monitor.summary()["median_z"] == pytest.approx(0.0, abs=1e-3)
    far = mean.copy()
    k = student_gait_layout().slices()["ref_link_velocities"].start + 6 * 5 + 2
    far[k] += 20.0 * std[k]  # the right foot rising 20 standard deviations fast
    for _ in range(100):
        student.act(far.astype(np.float32))
    summary = monitor.summary()
    assert summary["unlike_training"] and summary["median_z"] == pytest.approx(20.0, rel=1e-3)
    assert summary["worst_input"] == "ref_link_velocities: right_foot linear"
    assert summary["threshold"] == UNLIKE_TRAINING_Z
    text = latency_tracking_markdown({"policy_inputs": summary})
    assert "unlike training" in text and "right_foot linear" in text and "20σ" in text


def test_a_run_with_the_student_reports_its_inputs_and_another_policy_does_not():
    from policies.training.config import TrainCfg
    from policies.training.rollout import STREAM_HZ, make_loop
    from server.operators.streams import SyntheticStream
    from server.operators.synthetic_operator import MotionCfg, SyntheticOperator

    def loop_of(policy: str):
        stream = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="calibration")),
                                 source="synthetic", rate_hz=STREAM_HZ)
        loop = make_loop(TrainCfg(), stream, policy=policy)
        for _ in range(250):  # 5 s: calibrated at 2 s, engaged by then
            loop.tick()
        return loop

    student = loop_of("student")
    inputs = student.status()["policy_inputs"]
    # Standing in the calibration pose, a motion it trained on: like training.
    assert inputs["median_z"] is not None and not inputs["unlike_training"]
    assert inputs["median_z"] < UNLIKE_TRAINING_Z and inputs["unlike_s"] == 0.0
    assert "like training" in latency_tracking_markdown(student.status())
    other = loop_of("loco-ik")
    assert other.status()["policy_inputs"] is None
    assert "student inputs" not in latency_tracking_markdown(other.status())
