"""FrameStore: newest valid frame per source, sequence rules, stale detection, stream health,
body maps, thread safety. Times are the lock-step clock passed in, never the wall clock."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from controller.links import LINK_NAMES, TORSO
from controller.mapping import torso_quat_from_headset
from server.io.body_map import DEFAULT_OPTITRACK_MAP, BodyMap, load_body_map
from server.io.ingest import FrameStore
from server.io.wire import encode, encode_message
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

MS = 1_000_000  # ns
OPERATOR = SyntheticOperator(HumanBody(), MotionCfg(motion="reach", calibration_s=0.2))


def stream(source="mocap", style="optitrack", basis="motive_yup") -> SyntheticStream:
    return SyntheticStream(OPERATOR, source=source, style=style, basis=basis)


def message(names, seq=0, source="mocap", ids=None, style="optitrack", t=1.0) -> bytes:
    positions, quats = OPERATOR.tracker_poses(t)
    index = {"pelvis": 0, "torso": 1, "left_hand": 2, "right_hand": 3, "left_foot": 4,
             "right_foot": 5, "head": 6}
    rows = [index.get(n, i % 7) for i, n in enumerate(names)]
    return encode(source=source, seq=seq, capture_ns=seq, style=style, names=names,
                  positions=positions[rows], quats=quats[rows], ids=ids)


# ------------------------------------------------------------------ newest frame, sequence
def test_the_store_keeps_the_newest_valid_frame_of_each_source():
    store = FrameStore()
    a, b = stream("a"), stream("b", style="steamvr", basis="steamvr")
    for n in range(5):
        store.receive(a.payload(n), n * 8 * MS)
    store.receive(b.payload(0), 0)
    assert store.latest("a").seq == 4 and store.latest("b").seq == 0
    assert store.sources() == ["a", "b"]
    # Its poses are the operator's at the capture time, in our frame (encoded in Motive axes).
    positions, _ = OPERATOR.link_poses(a.time_ns(4) / 1e9)
    np.testing.assert_allclose(store.latest("a").positions, positions, atol=1e-12)
    assert not store.latest("a").positions.flags.writeable


def test_older_or_repeated_sequence_numbers_are_out_of_order():
    store = FrameStore()
    s = stream()
    store.receive(s.payload(10), 0)
    assert store.receive(s.payload(10), 1 * MS) is None
    assert store.receive(s.payload(3), 2 * MS) is None
    assert store.receive(s.payload(11), 3 * MS).seq == 11
    assert store.rejected()["out_of_order"] == 2
    assert store.health(3 * MS)["mocap"].rejected == {"out_of_order": 2}


def test_a_restarted_streamer_is_accepted_once_the_source_went_stale():
    store = FrameStore(stale_after_s=0.25)
    s = stream()
    store.receive(s.payload(500), 0)
    assert store.receive(s.payload(0), 200 * MS) is None  # within 0.25 s: a duplicate stream
    frame = store.receive(s.payload(0), 300 * MS)         # 0.3 s of silence: a restart
    assert frame is not None and frame.seq == 0
    assert store.receive(s.payload(1), 308 * MS).seq == 1
    assert store.health(308 * MS)["mocap"].restarts == 1


def test_stale_detection_follows_the_clock_it_is_given():
    store = FrameStore(stale_after_s=0.1)
    assert store.is_stale("mocap", 0)  # nothing yet
    store.receive(stream().payload(0), 1000 * MS)
    assert not store.is_stale("mocap", 1100 * MS)
    assert store.is_stale("mocap", 1101 * MS)
    health = store.health(1101 * MS)["mocap"]
    assert health.stale and health.age_ms == pytest.approx(101.0)


def test_health_rate_and_jitter_over_the_recent_window():
    # Arrivals alternate 7 ms and 9 ms apart: mean 8 ms -> 125 Hz; every gap is 1 ms off the
    # mean, so the standard deviation of the gaps is exactly 1 ms.
    store = FrameStore(window_s=2.0)
    s, t = stream(), 0
    for n in range(101):
        store.receive(s.payload(n), t)
        t += (7 if n % 2 == 0 else 9) * MS
    now = t - 7 * MS  # the last arrival (n = 100 added its 7 ms after arriving)
    health = store.health(now)["mocap"]
    assert health.frames == 101 and health.last_seq == 100
    assert health.rate_hz == pytest.approx(125.0)
    assert health.jitter_ms == pytest.approx(1.0)
    assert not health.stale
    # Ten seconds later nothing is in the window: no rate, stale.
    later = store.health(now + 10_000 * MS)["mocap"]
    assert later.rate_hz == 0.0 and later.stale and later.frames == 101


def test_rejections_are_counted_per_source_and_in_total():
    store = FrameStore()
    store.receive(b"garbage", 0)  # no source to charge it to
    bad = json.loads(stream().payload(0))
    bad["bodies"][0]["quat_xyzw"] = [0, 0, 0, 2]
    store.receive(encode_message(bad), 0)
    totals = store.rejected()
    assert totals["malformed"] == 1 and totals["non_unit_quaternion"] == 1
    health = store.health(0)
    assert list(health) == ["mocap"] and health["mocap"].frames == 0
    assert health["mocap"].rejected == {"non_unit_quaternion": 1}
    assert health["mocap"].as_dict()["age_ms"] is None  # JSON-safe before the first frame
    assert store.last_rejection()[0] == "non_unit_quaternion"
    store.receive(stream().payload(1), 0)
    assert store.health(0)["mocap"].rejected == {"non_unit_quaternion": 1}  # kept when valid


@pytest.mark.parametrize("style", ["optitrack", "steamvr"])
def test_a_full_occlusion_and_a_bad_version_are_counted_under_their_source(style):
    # Every body untracked (all markers occluded): no pose at all, which the body map refuses
    # as missing bodies; the version checks come after the source is read.
    store = FrameStore()
    occluded = json.loads(stream(source=f"occ-{style}", style=style).payload(0))
    for body in occluded["bodies"]:
        body["tracked"] = False
    assert store.receive(encode_message(occluded), 0) is None
    versions = []
    for n, version in enumerate(["1", 1.0, None, 99]):
        msg = json.loads(stream(source=f"ver-{style}", style=style).payload(n))
        msg["version"] = version
        versions.append(msg)
    del versions[2]["version"]  # none at all
    for msg in versions:
        assert store.receive(encode_message(msg), 0) is None
    health = store.health(0)
    assert health[f"occ-{style}"].rejected == {"missing_body": 1}
    assert health[f"ver-{style}"].rejected == {"malformed": 3, "unknown_version": 1}
    assert store.rejected()["malformed"] == 3  # none of them charged to no source


def test_made_up_source_ids_cannot_grow_the_store():
    store = FrameStore(max_sources=2)
    for name in ("a", "b", "c"):
        store.receive(stream(name).payload(0), 0)
    assert store.sources() == ["a", "b"] and store.rejected()["too_many_sources"] == 1
    store.forget("a")
    assert store.receive(stream("c").payload(0), 0) is not None
    assert store.sources() == ["b", "c"] and store.latest("a") is None


def test_wait_for_returns_a_frame_or_none_on_timeout():
    store = FrameStore()
    assert store.wait_for("mocap", timeout_s=0.01) is None
    threading.Timer(0.05, store.receive, args=(stream().payload(0), 0)).start()
    assert store.wait_for("mocap", timeout_s=5.0).seq == 0


def test_taps_see_every_message_and_cannot_break_ingestion():
    store = FrameStore()
    seen = []
    store.add_tap(lambda payload, receive_ns, frame: seen.append((receive_ns, frame is None)))
    store.add_tap(lambda *_: 1 / 0)
    store.receive(b"junk", 5)
    assert store.receive(stream().payload(0), 6) is not None
    assert seen == [(5, True), (6, False)] and store.tap_errors == 2


def test_concurrent_writer_and_readers_never_see_a_torn_or_older_frame():
    store = FrameStore()
    s = stream()
    payloads = [s.payload(n) for n in range(600)]
    errors, done = [], threading.Event()

    def read():
        last = -1
        while not done.is_set():
            frame = store.latest("mocap")
            store.health()
            if frame is not None:
                if frame.seq < last or frame.positions.shape != (6, 3):
                    errors.append(frame.seq)
                last = frame.seq

    readers = [threading.Thread(target=read) for _ in range(2)]
    for r in readers:
        r.start()
    for n, p in enumerate(payloads):
        store.receive(p, n * MS)
    done.set()
    for r in readers:
        r.join()
    assert errors == [] and store.latest("mocap").seq == 599 and store.accepted() == 600


# ------------------------------------------------------------------ body maps
def test_motive_skeleton_bone_names_work_with_the_default_map():
    names = ["Hip", "Chest", "LHand", "RHand", "LFoot", "RFoot", "Ab", "Neck", "LUArm"]
    rows_like = ["pelvis", "torso", "left_hand", "right_hand", "left_foot", "right_foot"]
    store = FrameStore()
    frame = store.receive(message(names), 0)
    assert frame is not None, store.last_rejection()
    reference = store.receive(message(rows_like, source="ref"), 0)
    np.testing.assert_allclose(frame.positions, reference.positions)


def test_a_custom_map_by_id_and_its_unknown_body_policy(tmp_path):
    names = [f"rb{i}" for i in range(6)] + ["extra"]
    payload = message(names, ids=list(range(10, 17)))
    path = tmp_path / "map.json"
    path.write_text(json.dumps({"links": {str(10 + i): link for i, link in
                                          enumerate(LINK_NAMES)}, "ignore_unknown": False}))
    strict = load_body_map(path)
    store = FrameStore(body_maps={"mocap": strict})
    assert store.receive(payload, 0) is None and store.rejected()["unknown_body"] == 1
    lenient = BodyMap(links=strict.links, ignore_unknown=True)
    store = FrameStore(body_maps={"mocap": lenient})
    frame = store.receive(payload, 0)
    assert frame is not None
    positions, _ = OPERATOR.tracker_poses(1.0)
    np.testing.assert_allclose(frame.positions, positions[:6], atol=1e-12)


def test_body_map_targets_are_checked():
    with pytest.raises(ValueError, match="target must be one of"):
        BodyMap(links={"x": "elbow"})
    with pytest.raises(ValueError):
        BodyMap.from_dict({"links": ["pelvis"]})


def test_the_headset_feeds_the_torso_unless_a_torso_body_is_present():
    positions, quats = OPERATOR.tracker_poses(1.0)
    with_head = ["pelvis", "head", "left_hand", "right_hand", "left_foot", "right_foot"]
    store = FrameStore()
    frame = store.receive(message(with_head), 0)
    np.testing.assert_allclose(frame.positions[TORSO], positions[6], atol=1e-12)
    expected = torso_quat_from_headset(positions[0], quats[0], positions[6])
    np.testing.assert_allclose(frame.quats[TORSO], expected, atol=1e-12)
    both = store.receive(message(with_head + ["torso"], seq=1), 0)
    np.testing.assert_allclose(both.positions[TORSO], positions[1], atol=1e-12)
    assert DEFAULT_OPTITRACK_MAP.links["Head"] == "headset"


def test_steamvr_frames_estimate_the_torso_from_the_headset():
    s = stream("vr", style="steamvr", basis="steamvr")
    frame = FrameStore().receive(s.payload(200), 0)
    positions, quats = OPERATOR.tracker_poses(s.time_ns(200) / 1e9)
    np.testing.assert_allclose(frame.positions[TORSO], positions[6], atol=1e-12)
    np.testing.assert_allclose(frame.quats[TORSO],
                               torso_quat_from_headset(positions[0], quats[0], positions[6]),
                               atol=1e-12)
    for link in (0, 2, 3, 4, 5):  # the other links are the trackers themselves
        np.testing.assert_allclose(frame.positions[link], positions[link], atol=1e-12)
        assert abs(abs(np.dot(frame.quats[link], quats[link])) - 1) < 1e-12
