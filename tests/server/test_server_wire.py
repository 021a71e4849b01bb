"""Wire format v1: axis presets, encode/decode round trips, every rejection cause, the docs."""

from __future__ import annotations

import json
import math
import pathlib
import re

import numpy as np
import pytest

from controller.mapping import torso_quat_from_headset
from controller.quaternion import (
    matrix_to_quat,
    quat_from_axis_angle,
    quat_mul,
    quat_to_matrix,
)
from server.io._fastrot import matrices_to_quats, torso_from_headset
from server.io.bases import BASIS_PRESETS, BasisError, basis_matrix
from server.io.ingest import FrameStore
from server.io.wire import WireError, decode, encode, encode_message

DOCS = pathlib.Path(__file__).resolve().parents[2] / "docs" / "wire-format.md"
H = math.sqrt(0.5)  # cos 45 deg = sin 45 deg


def optitrack_message(**overrides) -> dict:
    bodies = [{"name": n, "position": [0.1 * i, 0.2, 0.3], "quat_xyzw": [0.0, 0.0, 0.0, 1.0]}
              for i, n in enumerate(("pelvis", "torso", "left_hand", "right_hand", "left_foot",
                                     "right_foot"))]
    msg = {"version": 1, "source": "mocap", "seq": 1, "capture_ns": 10, "style": "optitrack",
           "basis": "zup", "bodies": bodies}
    msg.update(overrides)
    return msg


def one_body(style: str, basis, pose: dict) -> bytes:
    key = {"role": "waist"} if style == "steamvr" else {"name": "pelvis"}
    return encode_message({"version": 1, "source": "s", "seq": 0, "capture_ns": 0,
                           "style": style, "basis": basis, "bodies": [key | pose]})


def same_rotation(a, b, atol=1e-9) -> bool:
    return abs(abs(float(np.dot(a, b))) - 1.0) < atol


# ------------------------------------------------------------------ presets, derived by hand
def test_motive_preset_maps_y_up_z_forward_x_left_to_ours():
    # Motive position (x=1 left, y=2 up, z=3 forward) is ours (forward 3, left 1, up 2). A turn
    # of +90 deg about Motive's up axis takes forward (+z) to left (+x): in ours forward (+X) to
    # left (+Y), i.e. +90 deg about +Z: (w, x, y, z) = (cos 45, 0, 0, sin 45).
    frame = decode(one_body("optitrack", "motive_yup",
                            {"position": [1.0, 2.0, 3.0], "quat_xyzw": [0.0, H, 0.0, H]}))
    np.testing.assert_allclose(frame.positions[0], [3.0, 1.0, 2.0], atol=1e-12)
    assert same_rotation(frame.quats[0], [H, 0.0, 0.0, H])


def test_steamvr_preset_maps_y_up_minus_z_forward_x_right_to_ours():
    # SteamVR translation (x=1 right, y=2 up, z=3 backward) is ours (forward -3, left -1, up 2).
    # R_y(+90 deg) = [[0,0,1],[0,1,0],[-1,0,0]] takes forward (0,0,-1) to (-1,0,0) = left, so in
    # ours it is +90 deg about +Z again.
    m = [[0.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 2.0], [-1.0, 0.0, 0.0, 3.0]]
    frame = decode(one_body("steamvr", "steamvr", {"matrix_3x4": m}))
    np.testing.assert_allclose(frame.positions[0], [-3.0, -1.0, 2.0], atol=1e-12)
    assert same_rotation(frame.quats[0], [H, 0.0, 0.0, H])


def test_steamvr_pitch_about_its_right_axis_is_a_pitch_about_our_minus_y():
    # R_x(+90 deg) = [[1,0,0],[0,0,-1],[0,1,0]] takes forward (0,0,-1) to up (0,1,0). Ours:
    # forward (+X) to up (+Z) is -90 deg about +Y: (cos 45, 0, -sin 45, 0).
    m = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0]]
    frame = decode(one_body("steamvr", "steamvr", {"matrix_3x4": m}))
    assert same_rotation(frame.quats[0], [H, 0.0, -H, 0.0])


def test_zup_is_the_identity_and_a_declared_matrix_equals_its_preset():
    pose = {"position": [1.0, 2.0, 3.0], "quat_xyzw": [0.0, H, 0.0, H]}
    frame = decode(one_body("optitrack", "zup", pose))
    np.testing.assert_allclose(frame.positions[0], [1.0, 2.0, 3.0])
    assert same_rotation(frame.quats[0], [H, 0.0, H, 0.0])
    by_matrix = decode(one_body("optitrack", [[0, 0, 1], [1, 0, 0], [0, 1, 0]], pose))
    by_name = decode(one_body("optitrack", "motive_yup", pose))
    np.testing.assert_allclose(by_matrix.positions, by_name.positions)
    np.testing.assert_allclose(by_matrix.quats, by_name.quats)


@pytest.mark.parametrize("basis", [
    [[1, 0, 0], [0, 1, 0], [0, 0, -1]],       # a mirror (Unity's handedness)
    [[1, 0, 0], [0, 2, 0], [0, 0, 1]],        # a scale
    [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]],      # a shear
    "yup",                                     # not a preset
    [[1, 0, 0], [0, 1, 0]],                    # wrong shape
    [["1", 0, 0], [0, 1, 0], [0, 0, 1]],       # strings are not numbers
])
def test_a_basis_that_is_not_a_rotation_is_rejected(basis):
    with pytest.raises(WireError) as info:
        decode(one_body("optitrack", basis, {"position": [0, 0, 0], "quat_xyzw": [0, 0, 0, 1]}))
    assert info.value.cause == "bad_basis"
    if not isinstance(basis, list) or len(basis) == 3 and all(
            isinstance(x, int | float) for row in basis for x in row):
        with pytest.raises(BasisError):
            basis_matrix(basis)


def test_presets_are_proper_rotations():
    for name, b in BASIS_PRESETS.items():
        np.testing.assert_allclose(b @ b.T, np.eye(3), err_msg=name)
        assert np.linalg.det(b) == pytest.approx(1.0)


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("style", ["optitrack", "steamvr"])
@pytest.mark.parametrize("basis", ["zup", "motive_yup", "steamvr",
                                   quat_to_matrix(quat_from_axis_angle([1, 2, 3], 0.7)).tolist()])
def test_encode_then_decode_returns_the_poses_in_our_frame(style, basis):
    rng = np.random.default_rng(1)
    positions = rng.normal(size=(6, 3))
    quats = rng.normal(size=(6, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    names = [f"b{i}" for i in range(6)]
    frame = decode(encode(source="s", seq=3, capture_ns=7, style=style, names=names,
                          positions=positions, quats=quats, basis=basis))
    assert (frame.source, frame.seq, frame.capture_ns, frame.style) == ("s", 3, 7, style)
    assert frame.names == tuple(names)
    np.testing.assert_allclose(frame.positions, positions, atol=1e-12)
    for got, want in zip(frame.quats, quats, strict=True):
        assert same_rotation(got, want)


def test_optitrack_quaternions_are_x_y_z_w_on_the_wire():
    # 90 deg about our Z: (w, x, y, z) = (H, 0, 0, H) must be written [0, 0, H, H].
    msg = json.loads(encode(source="s", seq=0, capture_ns=0, style="optitrack", names=["p"],
                            positions=[[0, 0, 0]], quats=[[H, 0, 0, H]], basis="zup"))
    np.testing.assert_allclose(msg["bodies"][0]["quat_xyzw"], [0, 0, H, H])


def test_steamvr_matrix_is_row_major_rotation_then_translation():
    q = quat_from_axis_angle([0, 0, 1], 0.4)
    msg = json.loads(encode(source="s", seq=0, capture_ns=0, style="steamvr", names=["waist"],
                            positions=[[1, 2, 3]], quats=[q], basis="zup"))
    m = np.array(msg["bodies"][0]["matrix_3x4"])
    np.testing.assert_allclose(m[:, :3], quat_to_matrix(q), atol=1e-15)
    np.testing.assert_allclose(m[:, 3], [1, 2, 3])


# ------------------------------------------------------------------ every rejection cause
def _bodies_with(index: int, **changes) -> list:
    bodies = optitrack_message()["bodies"]
    bodies[index] = bodies[index] | changes
    return bodies


CASES = {
    "not json": (b"{not json", "malformed"),
    "not utf-8": (b'{"version": 1, "source": "\xff"}', "malformed"),
    "array": (b"[1, 2, 3]", "malformed"),
    "no version": (encode_message({k: v for k, v in optitrack_message().items()
                                   if k != "version"}), "malformed"),
    "string version": (encode_message(optitrack_message(version="1")), "malformed"),
    "version 2": (encode_message(optitrack_message(version=2)), "unknown_version"),
    "bad source": (encode_message(optitrack_message(source="a/b")), "malformed"),
    "negative seq": (encode_message(optitrack_message(seq=-1)), "malformed"),
    "float capture": (encode_message(optitrack_message(capture_ns=1.5)), "malformed"),
    "unknown style": (encode_message(optitrack_message(style="vicon")), "malformed"),
    "no basis": (encode_message({k: v for k, v in optitrack_message().items()
                                 if k != "basis"}), "malformed"),
    "mirror basis": (encode_message(optitrack_message(basis=[[1, 0, 0], [0, 1, 0],
                                                             [0, 0, -1]])), "bad_basis"),
    "bool in position": (encode_message(optitrack_message(bodies=_bodies_with(
        0, position=[True, 0, 0]))), "malformed"),
    "short quaternion": (encode_message(optitrack_message(bodies=_bodies_with(
        1, quat_xyzw=[0, 0, 1]))), "malformed"),
    "nameless body": (encode_message(optitrack_message(bodies=[
        {"position": [0, 0, 0], "quat_xyzw": [0, 0, 0, 1]}])), "malformed"),
    "NaN position": (json.dumps(optitrack_message(bodies=_bodies_with(
        2, position=[float("nan"), 0, 0]))).encode(), "non_finite"),
    "Infinity quaternion": (json.dumps(optitrack_message(bodies=_bodies_with(
        2, quat_xyzw=[0, 0, 0, float("inf")]))).encode(), "non_finite"),
    "huge integer": (encode_message(optitrack_message(bodies=_bodies_with(
        3, position=[10**400, 0, 0]))), "non_finite"),
    "position a kilometre away": (encode_message(optitrack_message(bodies=_bodies_with(
        3, position=[0, 1e6, 0]))), "out_of_range"),
    "long quaternion": (encode_message(optitrack_message(bodies=_bodies_with(
        4, quat_xyzw=[0, 0, 0, 1.01]))), "non_unit_quaternion"),
    "zero quaternion": (encode_message(optitrack_message(bodies=_bodies_with(
        4, quat_xyzw=[0, 0, 0, 0]))), "non_unit_quaternion"),
    "unknown body": (encode_message(optitrack_message(bodies=_bodies_with(
        5, name="left_elbow"))), "unknown_body"),
    "duplicate body": (encode_message(optitrack_message(bodies=_bodies_with(
        5, name="pelvis"))), "duplicate_body"),
    "missing body": (encode_message(optitrack_message(
        bodies=optitrack_message()["bodies"][:5])), "missing_body"),
    "untracked body": (encode_message(optitrack_message(bodies=_bodies_with(
        5, tracked=False))), "missing_body"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_each_bad_message_is_rejected_for_its_cause_and_counted(name):
    payload, cause = CASES[name]
    store = FrameStore()
    assert store.receive(payload, 0) is None
    rejected = store.rejected()
    assert rejected[cause] == 1 and sum(rejected.values()) == 1, rejected
    assert store.latest("mocap") is None and store.sources() == []


def test_a_steamvr_matrix_that_is_not_a_rotation_is_rejected():
    sheared = [[1.0, 0.2, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]
    mirrored = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0]]
    for m in (sheared, mirrored):
        with pytest.raises(WireError) as info:
            decode(one_body("steamvr", "steamvr", {"matrix_3x4": m}))
        assert info.value.cause == "non_unit_quaternion"


def test_a_slightly_denormalised_quaternion_is_accepted_and_renormalised():
    frame = decode(one_body("optitrack", "zup", {"position": [0, 0, 0],
                                                 "quat_xyzw": [0, 0, 0, 1.0005]}))
    np.testing.assert_allclose(frame.quats[0], [1, 0, 0, 0])


def test_the_source_must_match_its_key():
    store = FrameStore()
    payload = encode_message(optitrack_message())
    assert store.receive(payload, 0, key="extremcontrol/g1/input/other") is None
    assert store.rejected()["malformed"] == 1
    assert store.receive(payload, 0, key="extremcontrol/g1/input/mocap") is not None


# ------------------------------------------------------------------ the documented examples
def _doc_examples() -> list[bytes]:
    blocks = re.findall(r"```json\n(.*?)```", DOCS.read_text(), flags=re.S)
    return [b.encode() for b in blocks]


def test_both_documented_examples_are_accepted_and_describe_the_same_pose():
    optitrack, steamvr = _doc_examples()
    store = FrameStore()
    a, b = store.receive(optitrack, 0), store.receive(steamvr, 0)
    assert a is not None and b is not None, store.last_rejection()
    assert (a.style, b.style) == ("optitrack", "steamvr")
    # By hand from the Motive example: pelvis (0, 0.9275, 0) -> ours (z, x, y) = (0, 0, 0.9275);
    # left hand (0.1837, 1.435, 0.63) -> (0.63, 0.1837, 1.435).
    np.testing.assert_allclose(a.positions[0], [0.0, 0.0, 0.9275])
    np.testing.assert_allclose(a.positions[2], [0.63, 0.1837, 1.435])
    # The SteamVR example is the same operator in other axes: pelvis, hands and feet agree to
    # the examples' 4-digit rounding.
    for link in (0, 2, 3, 4, 5):
        np.testing.assert_allclose(b.positions[link], a.positions[link], atol=2e-4)
        assert same_rotation(b.quats[link], a.quats[link], atol=1e-3)


# ------------------------------------------------------------------ the scalar fast paths
def test_fast_matrix_to_quat_matches_the_controller_including_near_180_degrees():
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(200, 3))
    angles = np.concatenate([rng.uniform(-np.pi, np.pi, 190), np.full(10, np.pi - 1e-9)])
    rotations = quat_to_matrix(quat_from_axis_angle(axes, angles))
    got, want = matrices_to_quats(rotations), matrix_to_quat(rotations)
    for g, w in zip(got, want, strict=True):
        assert same_rotation(g, w, atol=1e-12)
    np.testing.assert_allclose(got[:190], want[:190], atol=1e-12)


def test_fast_torso_estimate_matches_the_controller():
    rng = np.random.default_rng(2)
    for _ in range(100):
        pelvis_q = rng.normal(size=4)
        pelvis_q /= np.linalg.norm(pelvis_q)
        pelvis_p, head_p = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(torso_from_headset(pelvis_p, pelvis_q, head_p),
                                   torso_quat_from_headset(pelvis_p, pelvis_q, head_p),
                                   atol=1e-12)
    # The antiparallel case (headset straight below the pelvis) takes the same fixed axis.
    q = quat_mul(quat_from_axis_angle([0, 0, 1], 0.3), [1.0, 0, 0, 0])
    below = [0.0, 0.0, -0.5]
    np.testing.assert_allclose(torso_from_headset([0, 0, 0], q, below),
                               torso_quat_from_headset(np.zeros(3), q, np.array(below)),
                               atol=1e-12)
