"""`bridge openvr` and `bridge pico`: recorded SDK answers → the real reader, run loop and zenoh
→ a real FrameStore. The SDKs need hardware (SteamVR with a headset, a PICO headset), so their
adapters are replaced by replays of specified poses; everything after the adapter is the product.

Expected poses come from the SteamVR → ours basis worked out by hand (as in
test_bridges_steamvr.py): OpenVR and PICO are Y up, −Z forward, X right, so ours = (−z, −x, y),
a rotation about their Y (up) is one about our Z, one about their X is one about our −Y.
"""

from __future__ import annotations

import importlib.util
import io
import json
import math
import threading

import pytest

from server.io.ingest import FrameStore, ZenohIngest
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint
from server.operators.bridges import (
    ROLES,
    DevicePose,
    OpenVRCfg,
    OpenVRReader,
    PicoCfg,
    PicoReader,
    PicoState,
    PollClock,
    assign_roles,
    load_roles,
    pico_bodies,
    run_bridge,
)
from server.operators.bridges.common import BridgeError
from tests.bridges.test_bridges_optitrack import cli, wait_until

S45 = C45 = math.sqrt(0.5)
S10, C10 = math.sin(math.radians(10)), math.cos(math.radians(10))
C20, S20 = math.cos(math.radians(20)), math.sin(math.radians(20))
# Rotations written out by hand: 90° about Y (up), 20° about X (right).
ROT_Y90 = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))
ROT_X20 = ((1.0, 0.0, 0.0), (0.0, C20, -S20), (0.0, S20, C20))
EYE = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def m34(rot, t):
    return tuple((*row, ti) for row, ti in zip(rot, t, strict=True))


# A SteamVR rig: headset and controllers by their own OpenVR role, three trackers by serial.
# The left controller's serial sorts after the right's: the role, not the order, decides.
RIG = {
    "LHR-HMD": DevicePose(m34(EYE, (0.0, 1.63, -0.08)), True, "hmd"),
    "LHR-CTRL-B": DevicePose(m34(ROT_Y90, (-0.18, 1.43, -0.63)), True, "left_controller"),
    "LHR-CTRL-A": DevicePose(m34(ROT_X20, (0.18, 1.43, -0.63)), True, "right_controller"),
    "LHR-WAIST": DevicePose(m34(EYE, (0.0, 0.93, 0.0)), True),
    "LHR-LFOOT": DevicePose(m34(EYE, (-0.1, 0.08, 0.0)), True),
    "LHR-RFOOT": DevicePose(m34(EYE, (0.1, 0.08, 0.0)), True),
    "LHR-SPARE": DevicePose(m34(EYE, (1.0, 1.0, 1.0)), True),  # in no role
}
RIG_ROLES = {"LHR-WAIST": "waist", "LHR-LFOOT": "left_foot", "LHR-RFOOT": "right_foot"}


class Replay:
    """A recorded SDK: each poll answers the next item; the last one sets `stop`, so the bridge
    publishes exactly the sequence and ends."""

    def __init__(self, items, stop: threading.Event) -> None:
        self.items, self.stop, self.polls = list(items), stop, 0
        self.connected = self.closed = False

    def connect(self) -> None:
        self.connected = True

    def _next(self):
        item = self.items[min(self.polls, len(self.items) - 1)]
        self.polls += 1
        if self.polls >= len(self.items):
            self.stop.set()
        return item

    poses = state = _next

    def close(self) -> None:
        self.closed = True


def run_replay(cfg, make_reader, items, expect_frames):
    """Run the bridge over a replay into a FrameStore on loopback; (summary, store, reader,
    status text)."""
    store, stop, status = FrameStore(), threading.Event(), io.StringIO()
    replay = Replay(items, stop)
    reader = make_reader(replay)
    result: dict = {}
    with ZenohIngest(store, ZenohCfg(listen=cfg.connect)):
        def target():
            try:
                result["summary"] = run_bridge(cfg, reader, stop, out=status)
            except BaseException as exc:  # noqa: BLE001 - reported by the test
                result["error"] = exc
        thread = threading.Thread(target=target, daemon=True)
        thread.start()
        thread.join(20)
        assert wait_until(lambda: store.accepted() + sum(store.rejected().values())
                          >= expect_frames)
    assert "error" not in result, result
    assert replay.connected and replay.closed
    return result["summary"], store, reader, status.getvalue()


def check_hands(frame):
    # Link order: pelvis, torso, left_hand, right_hand, left_foot, right_foot.
    assert frame.positions[2] == pytest.approx([0.63, 0.18, 1.43], abs=1e-6)
    assert frame.positions[0] == pytest.approx([0.0, 0.0, 0.93], abs=1e-6)
    assert frame.positions[1] == pytest.approx([0.08, 0.0, 1.63], abs=1e-6)  # the headset
    assert frame.quats[2] == pytest.approx([C45, 0, 0, S45], abs=1e-6)  # 90° about our Z
    assert frame.quats[3] == pytest.approx([C10, 0, -S10, 0], abs=1e-6)  # their X = our −Y


def test_openvr_bridge_end_to_end_roles_untracked_and_seq(tmp_path):
    roles_file = tmp_path / "roles.json"
    roles_file.write_text(json.dumps(RIG_ROLES))
    # Poll 0 is open()'s look at the rig; then 40 polls: the left foot's pose not valid in
    # 10..12, the right controller disconnected in 20.
    polls = [RIG]
    for n in range(40):
        rig = dict(RIG)
        if 10 <= n <= 12:
            rig["LHR-LFOOT"] = rig["LHR-LFOOT"]._replace(valid=False)
        if n == 20:
            del rig["LHR-CTRL-A"]
        polls.append(rig)
    cfg = OpenVRCfg(connect=[free_tcp_endpoint()], source="vr", roles=str(roles_file),
                    rate_hz=100.0, wait_s=30.0)
    summary, store, reader, status = run_replay(
        cfg, lambda replay: OpenVRReader(cfg, cfg.load_roles(), devices=replay), polls, 40)
    assert (summary["sent"], summary["untracked_frames"]) == (40, 4)
    health = store.health()["vr"]
    assert health.rejected == {"missing_body": 4} and sum(store.rejected().values()) == 4
    assert health.frames == 36
    # seq = the poll's deadline index: consecutive, a late poll leaves the gap it skipped.
    assert summary["dropped"] == reader.skipped
    assert health.last_seq == summary["sent"] - 1 + summary["dropped"]
    check_hands(store.latest("vr"))
    assert reader.left_out == {"LHR-SPARE"}
    first = status.splitlines()[0]
    assert "left_controller LHR-CTRL-B" in first and "waist LHR-WAIST" in first
    assert "playing no role: LHR-SPARE" in first


def test_openvr_role_assignment_by_serial_and_own_role():
    devices = [("LHR-HMD", "hmd"), ("C1", "left_controller"), ("C2", "right_controller"),
               ("T1", None), ("T2", None)]
    # The file names a controller as the waist: that controller plays only the waist.
    played, left_out = assign_roles(devices, {"T1": "left_foot", "C2": "waist",
                                              "GONE": "right_foot"})
    assert played == {"hmd": "LHR-HMD", "left_controller": "C1", "right_controller": None,
                      "waist": "C2", "left_foot": "T1", "right_foot": "GONE"}
    assert left_out == ["T2"]
    assert list(played) == list(ROLES)


def test_roles_file_errors_are_one_line(tmp_path, capsys):
    cases = {"list.json": "[1]", "role.json": '{"LHR-1": "elbow"}',
             "twice.json": '{"LHR-1": "waist", "LHR-2": "waist"}', "bad.json": "{nope"}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(BridgeError, match=name):
            load_roles(tmp_path / name)
    with pytest.raises(BridgeError, match="both play waist"):
        load_roles(tmp_path / "twice.json")
    code, err = cli(capsys, "openvr", "--roles", str(tmp_path / "role.json"))
    assert code == 2 and "elbow" in err and "left_foot" in err and "Traceback" not in err
    code, err = cli(capsys, "pico", "--roles", str(tmp_path / "missing.json"))
    assert code == 2 and "missing.json" in err
    code, err = cli(capsys, "openvr", "--rate", "0")
    assert code == 2 and "1..1000" in err


@pytest.mark.parametrize(("kind", "module", "extra"), [("openvr", "openvr", "openvr"),
                                                       ("pico", "xrobotoolkit_sdk", "pico")])
def test_missing_sdk_is_a_one_line_error(capsys, kind, module, extra):
    if importlib.util.find_spec(module) is not None:
        pytest.skip(f"{module} is installed here")
    code, err = cli(capsys, kind, "--connect", free_tcp_endpoint())
    assert code == 2 and f"pip install -e '.[{extra}]'" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_poll_clock_keeps_absolute_deadlines_and_counts_skips():
    # 100 Hz from t = 0: deadlines at 0, 10, 20, ... ms (by hand).
    clock = PollClock(100.0, 0.0)
    assert clock.wait_s(0.0) == 0.0 and clock.tick(0.0) == (0, 0)
    assert clock.wait_s(0.004) == pytest.approx(0.006)
    assert clock.tick(0.0101) == (1, 0)  # 0.1 ms late: no drift, the next is still at 20 ms
    assert clock.wait_s(0.012) == pytest.approx(0.008)
    assert clock.tick(0.0455) == (4, 2)  # 20 and 30 ms passed unpolled; 40 ms answered
    assert clock.wait_s(0.046) == pytest.approx(0.004)
    assert clock.tick(0.05) == (5, 0)


def pico(stamp, *, motion=0, **devices):
    rig = {"headset": (0.0, 1.63, -0.08, 0, 0, 0, 1),
           "left_controller": (-0.18, 1.43, -0.63, 0, S45, 0, C45),
           "right_controller": (0.18, 1.43, -0.63, S10, 0, 0, C10)}
    trackers = {"PC-W": (0.0, 0.93, 0.0, 0, 0, 0, 1), "PC-L": (-0.1, 0.08, 0.0, 0, 0, 0, 1),
                "PC-R": (0.1, 0.08, 0.0, 0, 0, 0, 1)}
    rig.update({k: v for k, v in devices.items() if k in rig})
    trackers.update({k.replace("_", "-"): v for k, v in devices.items() if k not in rig})
    return PicoState(timestamp_ns=stamp, motion_timestamp_ns=motion,
                     trackers={k: v for k, v in trackers.items() if v is not None}, **rig)


PICO_ROLES = {"PC-W": "waist", "PC-L": "left_foot", "PC-R": "right_foot"}
ZEROS = (0.0,) * 7  # what the SDK returns for a device that is not valid


def test_pico_poses_to_bodies_by_hand():
    bodies, untracked, left_out, bad = pico_bodies(
        pico(5, right_controller=ZEROS, PC_R=None, PC_X=(0, 0, 0, 0, 0, 0, 1),
             headset=(0.0, math.nan, 0, 0, 0, 0, 1)), PICO_ROLES)
    by_role = {b["role"]: b for b in bodies}
    assert [b["role"] for b in bodies] == list(ROLES)
    # 90° about Y, quaternion (x, y, z, w) = (0, s45, 0, c45): the matrix written out by hand.
    expected = [[0, 0, 1, -0.18], [0, 1, 0, 1.43], [-1, 0, 0, -0.63]]
    for row, want in zip(by_role["left_controller"]["matrix_3x4"], expected, strict=True):
        assert row == pytest.approx(want, abs=1e-12)
    assert by_role["waist"]["serial"] == "PC-W"
    assert by_role["right_foot"] == {"role": "right_foot", "tracked": False, "serial": "PC-R"}
    assert untracked == ("hmd", "right_controller", "right_foot")
    assert bad == 1 and left_out == ["PC-X"]  # the NaN headset; a tracker in no role


def test_pico_bridge_end_to_end_skips_repeats_and_counts_untracked():
    # open() sees stamp 1. Then 30 frames with new stamps (the left controller not valid in
    # one), each fifth repeated (the headset had no new frame: 6 polls send nothing), a poll
    # with stamps 0 after the 12th (the SDK cleared everything: nothing sent), and a last
    # frame without the left foot tracker: 31 sent, 2 of them untracked.
    states = [pico(1)]
    for n in range(2, 32):
        states.append(pico(n * 1000, motion=n, **({"left_controller": ZEROS} if n == 20 else {})))
        if n % 5 == 0:
            states.append(states[-1])
        if n == 12:
            states.append(pico(0))
    states.append(pico(99_000, motion=99, PC_L=None))
    # 100 Hz and a long wait for the subscriber: on two busy cores a faster burst lost frames to
    # zenoh's dropping congestion control (seen once under the load run).
    cfg = PicoCfg(connect=[free_tcp_endpoint()], source="pico", rate_hz=100.0, wait_s=30.0)
    summary, store, reader, status = run_replay(
        cfg, lambda replay: PicoReader(cfg, PICO_ROLES, devices=replay), states, 31)
    assert (summary["sent"], summary["untracked_frames"], reader.repeats) == (31, 2, 6)
    health = store.health()["pico"]
    assert health.rejected == {"missing_body": 2} and sum(store.rejected().values()) == 2
    assert health.frames == 29
    # No frame counter: seq 0..30 consecutive, nothing dropped; the last accepted is the 30th
    # (seq 29), the 31st being the rejected one.
    assert health.last_seq == 29 and summary["dropped"] == 0
    check_hands(store.latest("pico"))
    assert "waist PC-W" in status.splitlines()[0]


def test_openvr_adapter_reads_pyopenvr_structures():
    """OpenVRDevices against pyopenvr's own ctypes structures, SteamVR's IVRSystem answered by
    a stand-in (where the optional `openvr` package is installed)."""
    openvr = pytest.importorskip("openvr")
    from server.operators.bridges import OpenVRDevices

    classes = {0: openvr.TrackedDeviceClass_HMD, 1: openvr.TrackedDeviceClass_Controller,
               2: openvr.TrackedDeviceClass_GenericTracker,
               3: openvr.TrackedDeviceClass_TrackingReference}

    class System:  # slot i: matrix entries 10 i + 4 r + c; the tracker's pose not valid
        serial_reads = 0

        def getDeviceToAbsoluteTrackingPose(self, origin, predicted, poses):
            assert origin == openvr.TrackingUniverseStanding and predicted == 0.0
            for i in classes:
                poses[i].bDeviceIsConnected, poses[i].bPoseIsValid = True, i != 2
                for r in range(3):
                    for c in range(4):
                        poses[i].mDeviceToAbsoluteTracking.m[r][c] = 10 * i + 4 * r + c

        def getTrackedDeviceClass(self, i):
            return classes.get(i, openvr.TrackedDeviceClass_Invalid)

        def getStringTrackedDeviceProperty(self, i, prop):
            System.serial_reads += 1
            return f"LHR-{i}"

        def getControllerRoleForTrackedDeviceIndex(self, i):
            return openvr.TrackedControllerRole_LeftHand

    saved = openvr.init, openvr.shutdown
    openvr.init, openvr.shutdown = (lambda app: System()), (lambda: None)
    try:
        devices = OpenVRDevices()
        devices.connect()
        devices.poses()
        poses = devices.poses()
        devices.close()
    finally:
        openvr.init, openvr.shutdown = saved
    assert set(poses) == {"LHR-0", "LHR-1", "LHR-2"}  # no base station
    assert poses["LHR-1"].matrix[2] == (18.0, 19.0, 20.0, 21.0)
    assert [poses[k].own_role for k in sorted(poses)] == ["hmd", "left_controller", None]
    assert not poses["LHR-2"].valid and System.serial_reads == 4  # serials read once a slot


def test_pico_adapter_without_service_sends_nothing_and_keeps_stdout(capfd):
    """The real SDK with no PC Service running: stamps 0, so nothing is sent, and its chatter
    goes to stderr (where the optional `xrobotoolkit_sdk` package is installed)."""
    pytest.importorskip("xrobotoolkit_sdk")
    from server.operators.bridges import PicoDevices

    devices = PicoDevices()
    devices.connect()
    try:
        state = devices.state()
        reader = PicoReader(PicoCfg(), {}, devices=Replay([state, state], threading.Event()))
        assert reader.poll(0, 0) is None
    finally:
        devices.close()
    print("after")
    out, _ = capfd.readouterr()
    assert state.timestamp_ns == 0 and state.headset == (0.0,) * 7
    assert out == "after\n"  # the SDK's own lines ("initialize sdk", ...) went to stderr
