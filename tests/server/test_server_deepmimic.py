"""DeepMimic clips as six links (server/operators/deepmimic.py), stored as a six-link clip
(server/operators/six_link_clip.py) and played as a clip.

The humanoid is a small hand-written URDF of DeepMimic's layout (pybullet's own is ~100 MB away
in a wheel): straight segments along -y of known lengths. Expected values come from that
geometry, summed by hand, and from the Y-up → Z-up turn written out as (x, y, z) → (x, -z, y),
not from the module's kinematics; the calibration sample is checked by the project's own
calibration pose check and calibrated against the G1's pose.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from controller.calibration import calibrate
from controller.pose_check import check_calibration_pose
from controller.quaternion import quat_from_axis_angle, quat_to_matrix
from policies.training.motions import clip_files, split_clips
from server.bench.floor_bench import ClipOperator
from server.operators.deepmimic import FRAME_JOINTS, FRAME_SIZE, six_link_clip
from server.operators.six_link_clip import read_six_link_clip, write_six_link_clip

# Joint -> (parent, type, offset in the parent's frame at URDF scale, i.e. 4x the metres).
_TREE = {
    "chest": ("root", "spherical", (0.0, 0.8, 0.0)),
    "neck": ("chest", "spherical", (0.0, 0.8, 0.0)),
    "right_hip": ("root", "spherical", (0.0, 0.0, 0.4)),
    "right_knee": ("right_hip", "revolute", (0.0, -1.6, 0.0)),
    "right_ankle": ("right_knee", "spherical", (0.0, -1.6, 0.0)),
    "right_shoulder": ("chest", "spherical", (0.0, 0.8, 0.8)),
    "right_elbow": ("right_shoulder", "revolute", (0.0, -1.2, 0.0)),
    "right_wrist": ("right_elbow", "fixed", (0.0, -1.0, 0.0)),
    "left_hip": ("root", "spherical", (0.0, 0.0, -0.4)),
    "left_knee": ("left_hip", "revolute", (0.0, -1.6, 0.0)),
    "left_ankle": ("left_knee", "spherical", (0.0, -1.6, 0.0)),
    "left_shoulder": ("chest", "spherical", (0.0, 0.8, -0.8)),
    "left_elbow": ("left_shoulder", "revolute", (0.0, -1.2, 0.0)),
    "left_wrist": ("left_elbow", "fixed", (0.0, -1.0, 0.0)),
}
_URDF = "<robot name='humanoid'>" + "".join(
    f"<link name='{n}'/>" for n in ("base", "root", *_TREE)) + (
    "<joint name='root' type='fixed'><parent link='base'/><child link='root'/>"
    "<origin rpy='0 0 0' xyz='0 0 0'/></joint>") + "".join(
    f"<joint name='{n}' type='{kind}'><parent link='{parent}'/><child link='{n}'/>"
    f"<origin rpy='0 0 0' xyz='{x} {y} {z}'/><axis xyz='0 0 1'/></joint>"
    for n, (parent, kind, (x, y, z)) in _TREE.items()) + "</robot>\x00"  # pybullet's NUL


def _z_up(v) -> np.ndarray:
    x, y, z = v
    return np.array([x, -z, y])


def _frame(root=(0.0, 0.9, 0.0), root_quat=(1.0, 0.0, 0.0, 0.0), dt=0.1, **joints):
    """One key frame: every joint at zero unless given (a quaternion or an angle)."""
    row = [dt, *root, *root_quat]
    for name, size in FRAME_JOINTS:
        value = joints.get(name, (1.0, 0.0, 0.0, 0.0) if size == 4 else 0.0)
        row += list(np.atleast_1d(value))
    assert len(row) == FRAME_SIZE
    return row


def _motion(frames, loop="none") -> str:
    return json.dumps({"Loop": loop, "Frames": frames})


def test_forward_kinematics_of_a_straight_pose_a_bent_knee_and_a_turned_root():
    straight = six_link_clip(_motion([_frame(), _frame()]), _URDF)
    p = straight.positions[0]
    # Pelvis, chest, hands (root + chest + shoulder + upper arm + forearm), ankles: by hand.
    np.testing.assert_allclose(p[0], _z_up((0.0, 0.9, 0.0)), atol=1e-12)
    np.testing.assert_allclose(p[1], _z_up((0.0, 1.1, 0.0)), atol=1e-12)
    np.testing.assert_allclose(p[2], _z_up((0.0, 0.9 + 0.2 + 0.2 - 0.3 - 0.25, -0.2)), atol=1e-12)
    np.testing.assert_allclose(p[3], _z_up((0.0, 0.75, 0.2)), atol=1e-12)
    np.testing.assert_allclose(p[4], _z_up((0.0, 0.9 - 0.8, -0.1)), atol=1e-12)
    np.testing.assert_allclose(p[5], _z_up((0.0, 0.1, 0.1)), atol=1e-12)
    assert p[2, 1] > 0.0 > p[3, 1]  # left is +y in our frame
    # The right knee at 90° about its z axis swings the shin from -y to +x.
    bent = six_link_clip(_motion([_frame(right_knee=math.pi / 2), _frame()]), _URDF)
    np.testing.assert_allclose(bent.positions[0, 5], _z_up((0.4, 0.5, 0.1)), atol=1e-12)
    # The root turned 90° about y (Y up) turns the person to face +y in our frame (yaw +90°).
    turn = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), math.pi / 2)
    turned = six_link_clip(_motion([_frame(root_quat=turn), _frame()]), _URDF)
    np.testing.assert_allclose(quat_to_matrix(turned.quats[0, 0]) @ [1.0, 0.0, 0.0],
                               [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(turned.positions[0, 4] - turned.positions[0, 0],
                               [-0.1, 0.0, -0.8], atol=1e-12)  # facing +y, left is -x
    assert straight.fps == pytest.approx(10.0)


def test_a_wrap_loop_repeats_moved_on_by_the_root_and_a_clip_without_one_plays_once():
    frames = [_frame(root=(0.0, 0.9, 0.0)), _frame(root=(0.5, 0.9, -0.2))]
    looped = six_link_clip(_motion(frames, "wrap"), _URDF, min_s=0.25)
    pelvis = looped.positions[:, 0]
    # Cycles of 0.1 s repeated to 0.3 s: the root moves on by (0.5, ·, -0.2) per cycle.
    np.testing.assert_allclose(pelvis[:, 0], [0.0, 0.5, 1.0, 1.5], atol=1e-12)
    np.testing.assert_allclose(pelvis[:, 1], [0.0, 0.2, 0.4, 0.6], atol=1e-12)
    np.testing.assert_allclose(pelvis[:, 2], 0.9, atol=1e-12)
    once = six_link_clip(_motion(frames), _URDF, min_s=0.25)
    assert len(once.positions) == 2
    # A cycle that also turns 0.3 rad about the vertical: each repeat starts where and as the
    # last one ended, so the pelvis's heading goes 0, 0.3, 0.6 and each step turns with it.
    turn = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.3)
    frames = [_frame(root=(0.0, 0.9, 0.0)), _frame(root=(0.5, 0.9, 0.0), root_quat=turn)]
    curved = six_link_clip(_motion(frames, "wrap"), _URDF, min_s=0.25)
    headings = [math.atan2(*(quat_to_matrix(q) @ [1.0, 0.0, 0.0])[1::-1])
                for q in curved.quats[:, 0]]
    np.testing.assert_allclose(headings, [0.0, 0.3, 0.6, 0.9], atol=1e-12)
    expected = np.cumsum([[0.0, 0.0]] + [[0.5 * math.cos(a), 0.5 * math.sin(a)]
                                         for a in (0.0, 0.3, 0.6)], axis=0)
    np.testing.assert_allclose(curved.positions[:, 0, :2], expected, atol=1e-12)
    np.testing.assert_allclose(curved.positions[:, 0, 2], 0.9, atol=1e-12)


def test_the_calibration_sample_is_the_calibration_pose_and_calibrates_the_g1():
    from sim.calibration_pose import robot_calibration_pose

    lean = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.4)
    heading = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.7)
    stride = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), -0.5)
    frames = [_frame(root=(1.0, 0.85, 2.0), root_quat=heading, chest=lean, right_hip=stride),
              _frame()]
    clip = six_link_clip(_motion(frames), _URDF)
    pose, quats = clip.calibration_positions, clip.calibration_quats
    assert check_calibration_pose(pose, quats) == []
    forward = np.array([math.cos(0.7), math.sin(0.7), 0.0])  # yaw 0.7 in our frame
    for hand in (2, 3):  # straight forward at shoulder height, 0.55 m from the shoulder
        shoulder = pose[hand] - 0.55 * forward
        assert shoulder[2] == pytest.approx(pose[0, 2] + 0.4)
        assert pose[hand, 2] == pytest.approx(shoulder[2])
    lowest_ankle = clip.positions[:, 4:, 2].min()
    np.testing.assert_allclose(pose[4:, 2], lowest_ankle)  # standing on the clip's floor
    np.testing.assert_allclose(pose[0, :2], clip.positions[0, 0, :2])  # where it stands
    calibration = calibrate(pose, quats, robot_calibration_pose())
    assert calibration.heading == pytest.approx(0.7, abs=1e-9)


def test_a_stored_clip_reads_back_plays_at_its_rate_and_is_found_beside_omomo(tmp_path):
    frames = [_frame(root=(0.1 * k, 0.9, 0.0), dt=0.05) for k in range(21)]
    clip = six_link_clip(_motion(frames), _URDF, source="test")
    path = tmp_path / "clips" / "deepmimic_test.npz"
    write_six_link_clip(clip, path)
    back = read_six_link_clip(path)
    np.testing.assert_array_equal(back.positions, clip.positions)
    assert back.fps == pytest.approx(20.0) and back.source == "test"
    operator = ClipOperator(path)
    assert operator.captured_s == pytest.approx(1.0)
    np.testing.assert_allclose(operator.tracker_poses(1.0)[0], clip.calibration_positions)
    # 0.5 s into the motion at 20 fps: frame 10, the root 1.0 m on.
    p, _ = operator.tracker_poses(operator.motion_start_s + 0.5)
    np.testing.assert_allclose(p, clip.positions[10], atol=1e-9)
    (tmp_path / "clips" / "sub3.pt").write_bytes(b"")
    assert sorted(clip_files(tmp_path / "clips")) == ["deepmimic_test", "sub3"]
    split = split_clips(tmp_path / "clips", None, ("deepmimic_test",))
    assert [c.name for c in split.train] == ["sub3"]
    assert [c.name for c in split.held_out] == ["deepmimic_test"]
    (tmp_path / "clips" / "sub3.npz").write_bytes(b"")
    with pytest.raises(ValueError, match="two clips named 'sub3'"):
        clip_files(tmp_path / "clips")


def test_bad_motion_files_and_bad_clip_files_are_refused_with_one_line(tmp_path):
    with pytest.raises(ValueError, match="not a DeepMimic motion file"):
        six_link_clip("{not json", _URDF)
    with pytest.raises(ValueError, match=f"{FRAME_SIZE} numbers"):
        six_link_clip(_motion([[0.1, 0.0, 0.9]] * 2), _URDF)
    with pytest.raises(ValueError, match="evenly spaced"):
        six_link_clip(_motion([_frame(dt=0.1), _frame(dt=0.2), _frame()]), _URDF)
    with pytest.raises(ValueError, match="lacks the links"):
        six_link_clip(_motion([_frame(), _frame()]),
                      _URDF.replace("left_wrist", "left_hand"))
    bad = tmp_path / "bad.npz"
    np.savez(bad, positions=np.zeros((3, 6, 3)))
    with pytest.raises(ValueError, match="not a six-link clip"):
        read_six_link_clip(bad)
    np.savez(bad, positions=np.zeros((3, 5, 3)), quats=np.zeros((3, 6, 4)),
             calibration_positions=np.zeros((6, 3)), calibration_quats=np.zeros((6, 4)),
             fps=30.0, source="x")
    with pytest.raises(ValueError, match=r"positions \(T, 6, 3\)"):
        read_six_link_clip(bad)
    good = {"positions": np.zeros((3, 6, 3)), "quats": np.tile([1.0, 0, 0, 0], (3, 6, 1)),
            "calibration_positions": np.zeros((6, 3)),
            "calibration_quats": np.tile([1.0, 0, 0, 0], (6, 1)), "fps": 30.0, "source": "x"}
    np.savez(bad, **{**good, "positions": np.full((3, 6, 3), np.nan)})
    with pytest.raises(ValueError, match="NaN or infinite"):
        read_six_link_clip(bad)
    np.savez(bad, **{**good, "quats": np.tile([1.0, 1.0, 0, 0], (3, 6, 1))})
    with pytest.raises(ValueError, match="not unit"):
        read_six_link_clip(bad)
    np.savez(bad, **good)
    assert read_six_link_clip(bad).fps == 30.0
    bad.write_bytes(b"")  # an empty or broken file: one line, not a traceback
    with pytest.raises(ValueError, match="not a six-link clip: EOFError"):
        read_six_link_clip(bad)
    with pytest.raises(ValueError, match="does not parse"):
        six_link_clip(_motion([_frame(), _frame()]), "<robot><joint")
    with pytest.raises(ValueError, match="turned by rpy"):
        six_link_clip(_motion([_frame(), _frame()]),
                      _URDF.replace("<origin rpy='0 0 0' xyz='0.0 -1.6 0.0'/>",
                                    "<origin rpy='0.1 0 0' xyz='0.0 -1.6 0.0'/>", 1))
    with pytest.raises(ValueError, match="lacks or garbles"):
        six_link_clip(_motion([_frame(), _frame()]),
                      _URDF.replace("<parent link='root'/>", "", 1))
    # Training refuses a clip that does not read before it trains anything.
    from policies.training.config import quick_cfg
    from policies.training.train import train_student

    with pytest.raises(ValueError, match="clip bad: .* not a six-link clip"):
        train_student(quick_cfg(clip_dir=str(tmp_path), clips=("bad",),
                                out=str(tmp_path / "s.onnx")),
                      progress=False)
    assert not (tmp_path / "s.onnx").exists()
