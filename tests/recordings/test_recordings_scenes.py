"""Task scenes in recordings: the objects' state and the task's success in the tick table, in
the LeRobot export (`observation.objects_state`, `complementary_info.scene`, `scene/*` per
episode), and seen by the head camera in the video.

One short run of the real lock-step loop in the `box` scene (no operator engaged: the robot
stands, the box lies on the table) records two episodes: 40 ticks in which the test lifts the
box by hand between two ticks (the scene counts a lift and the box falls back), then, after a
scene reset (success counts since the last one), 4 ticks with the box moved to the robot's left
on the table (for the video). The objects' state is checked
against the simulation's own qpos and qvel read by a listener after each tick (the state at the
next tick's start), independently of the recorder. An episode recorded before the scene's
columns existed is made from a real one by dropping them from its Arrow file.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import stat

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc
import pyarrow.parquet as pq
import pytest

pytest.importorskip("server.operators.streams")

from recordings import (  # noqa: E402
    EpisodeReader,
    ExportCfg,
    Recorder,
    RecordingError,
    attach,
    export_lerobot,
)
from recordings.dataset.lerobot_layout import objects_state_names  # noqa: E402
from recordings.synthetic_ticks import synthetic_tick  # noqa: E402
from server.io.ingest import FrameStore  # noqa: E402
from server.loop import commands as cmd  # noqa: E402
from server.loop.teleop_loop import LoopCfg, TeleopLoop  # noqa: E402
from server.operators.streams import SyntheticStream  # noqa: E402
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator  # noqa: E402
from sim.scenes import BOX_REST, LIFT_M, SceneStatus  # noqa: E402

SCENE_COLUMNS = ("objects", "scene", "scene_success", "scene_count")
LIFT_AFTER = 25  # ticks of episode A before the box is lifted
LEFT_Y = 0.25  # where episode B's box lies, on the robot's left [m]


def _free_joint_slices(model, body: str) -> tuple[slice, slice]:
    joint = model.body(body).jntadr[0]
    qpos, qvel = int(model.jnt_qposadr[joint]), int(model.jnt_dofadr[joint])
    return slice(qpos, qpos + 7), slice(qvel, qvel + 6)


def _place_box(loop, position) -> None:
    """Put the box at `position` [m], upright and at rest, between two ticks."""
    qpos, qvel = _free_joint_slices(loop.sim.model, "box")
    loop.sim.data.qpos[qpos] = [*position, 1.0, 0.0, 0.0, 0.0]
    loop.sim.data.qvel[qvel] = 0.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes") / "data"
    cfg = LoopCfg(realtime=False, source="synthetic", scene="box")
    stream = SyntheticStream(SyntheticOperator(HumanBody(), MotionCfg(motion="reciprocate")),
                             source="synthetic", rate_hz=120.0)
    loop = TeleopLoop(cfg, FrameStore(stale_after_s=cfg.safety.stale_after_s), stream=stream)
    qpos, qvel = _free_joint_slices(loop.sim.model, "box")
    after: dict[int, np.ndarray] = {}  # tick -> the box's qpos and qvel after it

    def read_sim(record) -> None:
        after[record.tick] = np.concatenate([loop.sim.data.qpos[qpos], loop.sim.data.qvel[qvel]])

    with Recorder(root) as recorder:
        attach(loop, recorder)
        loop.listeners.append(read_sim)
        loop.run_lockstep(0.1)
        a = loop.submit(cmd.Recording("start", task="lift the box"))
        loop.run_lockstep(LIFT_AFTER / 50)
        lifted_tick = loop.ticks + 1
        _place_box(loop, (BOX_REST[0], BOX_REST[1], BOX_REST[2] + 0.2))  # 0.2 m up, by hand
        loop.run_lockstep((40 - LIFT_AFTER) / 50)
        loop.submit(cmd.Recording("stop"))
        loop.run_lockstep(0.04)
        reset = loop.submit(cmd.ResetScene())  # the box back on its table
        loop.run_lockstep(0.02)
        _place_box(loop, (BOX_REST[0], LEFT_Y, BOX_REST[2]))
        loop.run_lockstep(0.02)
        b = loop.submit(cmd.Recording("start", task="look at the box"))
        loop.run_lockstep(4 / 50)
        loop.submit(cmd.Recording("stop"))
        loop.run_lockstep(0.04)
    assert reset.result(0)["scene"] == "box"
    return {"root": root, "a": a.result(0)["episode"], "b": b.result(0)["episode"],
            "after": after, "lifted_tick": lifted_tick}


@pytest.fixture(scope="module")
def exported(recorded, tmp_path_factory):
    out = tmp_path_factory.mktemp("scenes-export") / "lerobot"
    summary = export_lerobot(ExportCfg(out=out, root=recorded["root"],
                                       episodes=[recorded["a"], recorded["b"]]), progress=False)
    return out, summary


def _older_episode(recorded, tmp_path) -> EpisodeReader:
    """Episode A as a recorder without the scene's columns would have left it: its Arrow file
    without them, its meta without the scene."""
    source = recorded["root"] / "episodes" / recorded["a"]
    folder = tmp_path / "data" / "episodes" / (recorded["a"][:-6] + "0ld000")
    shutil.copytree(source, folder)
    for path in folder.iterdir():
        path.chmod(path.stat().st_mode | stat.S_IWUSR)
    ticks = folder / "ticks.arrows"
    with pa.memory_map(str(ticks)) as f:
        table = ipc.open_stream(f).read_all()
    table = table.drop_columns(list(SCENE_COLUMNS))
    with ipc.new_stream(str(ticks), table.schema) as writer:
        writer.write_table(table)
    info = json.loads((folder / "episode.json").read_text())
    for key in ("scene", "scene_objects", "throw_speed_mps"):
        info["meta"].pop(key)
    (folder / "episode.json").write_text(json.dumps(info))
    return EpisodeReader(folder)


def test_the_tick_table_holds_the_objects_and_the_task(recorded):
    reader = EpisodeReader(recorded["root"] / "episodes" / recorded["a"])
    assert reader.scene == "box" and reader.scene_objects == ["box"]
    assert reader.meta["scene"] == "box" and reader.meta["scene_objects"] == ["box"]
    got = reader.arrays(["tick", *SCENE_COLUMNS])
    ticks, objects = got["tick"], got["objects"]
    assert objects.shape == (40, 1, 13)
    # Each tick's objects are the simulation's state at its start: what the listener read
    # right after the tick before (the lifted tick's start was set by hand, not simulated).
    lifted = recorded["lifted_tick"]
    compared = 0
    for k, tick in enumerate(ticks):
        if tick != lifted:
            np.testing.assert_array_equal(objects[k, 0], recorded["after"][tick - 1])
            compared += 1
    assert compared == 39
    # At rest on the table before the lift: where the scene puts it, within 1 mm.
    np.testing.assert_allclose(objects[:LIFT_AFTER, 0, :3], [BOX_REST] * LIFT_AFTER, atol=1e-3)
    np.testing.assert_allclose(objects[:LIFT_AFTER, 0, 3:7], [[1, 0, 0, 0]] * LIFT_AFTER,
                               atol=1e-3)
    i = int(np.flatnonzero(ticks == lifted)[0])
    assert i == LIFT_AFTER and objects[i, 0, 2] >= BOX_REST[2] + LIFT_M
    # The scene counts the lift from that tick on: success and count 1.
    assert list(got["scene"]) == ["box"] * 40
    np.testing.assert_array_equal(got["scene_success"], (np.arange(40) >= i).astype(int))
    np.testing.assert_array_equal(got["scene_count"], (np.arange(40) >= i).astype(int))
    # It fell back to the table by the episode's end.
    assert objects[-1, 0, 2] < BOX_REST[2] + 0.01


def test_the_export_has_the_objects_state_and_the_scene_per_episode(recorded, exported):
    out, summary = exported
    assert summary["scene"] == "box"
    info = json.loads((out / "meta/info.json").read_text())
    feature = info["features"]["observation.objects_state"]
    names = ["box.x", "box.y", "box.z", "box.qw", "box.qx", "box.qy", "box.qz",
             "box.vx", "box.vy", "box.vz", "box.wx", "box.wy", "box.wz"]
    assert feature == {"dtype": "float32", "shape": [13], "names": names}
    assert objects_state_names(["box"]) == names
    assert info["features"]["complementary_info.scene"]["names"] == ["success", "count"]
    data = pq.read_table(sorted((out / "data").rglob("*.parquet"))).to_pydict()
    episodes = np.asarray(data["episode_index"])
    reader = EpisodeReader(recorded["root"] / "episodes" / recorded["a"])
    expected = reader.arrays(["objects", "scene_success", "scene_count"])
    state = np.asarray(data["observation.objects_state"], np.float32)
    np.testing.assert_array_equal(state[episodes == 0],
                                  expected["objects"].reshape(40, 13).astype(np.float32))
    scene = np.asarray(data["complementary_info.scene"])[episodes == 0]
    np.testing.assert_array_equal(scene[:, 0], expected["scene_success"])
    np.testing.assert_array_equal(scene[:, 1], expected["scene_count"])
    rows = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [r["tasks"] for r in rows] == [["lift the box"], ["look at the box"]]
    assert [r["scene/name"] for r in rows] == ["box", "box"]
    assert [r["scene/objects"] for r in rows] == [["box"], ["box"]]
    assert [r["scene/success"] for r in rows] == [True, False]
    assert [r["scene/first_success_frame"] for r in rows] == [LIFT_AFTER, None]
    stats = json.loads((out / "meta/stats.json").read_text())["observation.objects_state"]
    assert np.asarray(stats["max"])[2] >= BOX_REST[2] + LIFT_M
    meta = json.loads((out / "meta/extremcontrol.json").read_text())["episodes"][0]
    assert meta["scene"] == {"name": "box", "objects": ["box"], "success": True,
                             "first_success_frame": LIFT_AFTER}
    assert meta["loop"]["scene"] == "box"


def test_an_older_episode_without_the_scene_columns_reads_and_exports(recorded, tmp_path):
    old = _older_episode(recorded, tmp_path)
    assert old.scene == "none" and old.scene_objects == []
    got = old.arrays(["tick", *SCENE_COLUMNS])
    assert got["objects"].shape == (40, 0, 13)
    assert (got["scene_success"] == -1).all() and (got["scene_count"] == -1).all()
    assert list(got["scene"]) == [None] * 40
    out = tmp_path / "lerobot"
    summary = export_lerobot(ExportCfg(out=out, root=tmp_path / "data"), progress=False)
    assert summary["frames"] == 40 and summary["scene"] == "none"
    info = json.loads((out / "meta/info.json").read_text())
    assert "observation.objects_state" not in info["features"]
    (row,) = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert row["scene/name"] == "none" and row["scene/objects"] == []
    assert row["scene/success"] is None


def test_episodes_of_different_scenes_are_refused_together(recorded, tmp_path):
    old = _older_episode(recorded, tmp_path)
    out = tmp_path / "mixed"
    with pytest.raises(RecordingError) as error:
        export_lerobot(ExportCfg(out=out, root=recorded["root"],
                                 episodes=[recorded["a"], str(old.folder), recorded["b"]]),
                       progress=False)
    message = str(error.value)
    assert "\n" not in message and "different task scenes" in message
    assert f"'box' [box] ({recorded['a']}, {recorded['b']})" in message
    assert f"'none' ({old.id})" in message
    assert not out.exists()


def test_a_scene_changed_mid_episode_is_refused(tmp_path, meta):
    """Rows in another scene than the episode started in have no one layout with the rest."""
    root = tmp_path / "data"
    with Recorder(root) as rec:
        rec.start("kick", None, {**meta, "scene": "box", "scene_objects": ["box"]})
        for k in range(6):
            scene = SceneStatus("box" if k < 4 else "kick")
            state = np.array([[0.4, 0.0, 0.8, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0.01 * k]])
            rec.on_tick(dataclasses.replace(synthetic_tick(k), objects=state, scene=scene))
        rec.stop()
    with pytest.raises(RecordingError, match=r"frame 4 \(tick 5\) is in scene 'kick', the "
                                             r"episode started in 'box'"):
        export_lerobot(ExportCfg(out=tmp_path / "out", root=root), progress=False)


def _orange(frame: np.ndarray) -> np.ndarray:
    """(H, W) mask of the box's orange (rgba 0.90, 0.45, 0.10): neither the brown table, the
    grey floor nor the robot."""
    r, g, b = (frame[..., c].astype(int) for c in range(3))
    return (r > 100) & (r > 1.6 * g) & (b < 0.4 * r)


@pytest.mark.slow
def test_the_video_export_shows_the_objects_from_the_head_camera(recorded, tmp_path):
    av = pytest.importorskip("av")
    out = tmp_path / "lerobot"
    export_lerobot(ExportCfg(out=out, root=recorded["root"], episodes=[recorded["b"]],
                             video=True, video_size=(64, 48)), progress=False)
    info = json.loads((out / "meta/info.json").read_text())
    head = info["features"]["observation.images.head"]
    assert head["dtype"] == "video" and head["shape"] == [144, 256, 3]
    assert head["info"]["video.width"] == 256 and head["info"]["video.fps"] == 50
    assert info["features"]["observation.images.render"]["shape"] == [48, 64, 3]
    (row,) = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert row["videos/observation.images.head/to_timestamp"] == pytest.approx(4 / 50)
    frames = {}
    for key in ("observation.images.render", "observation.images.head"):
        path = out / info["video_path"].format(video_key=key, chunk_index=0, file_index=0)
        with av.open(str(path)) as container:
            frames[key] = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
        assert len(frames[key]) == 4
    head_frames, render_frames = frames["observation.images.head"], frames[
        "observation.images.render"]
    assert head_frames[0].shape == (144, 256, 3) and render_frames[0].shape == (48, 64, 3)
    # The head camera looks down at the table: the box, recorded on the robot's left, is big
    # in the picture's left half (its x axis is the torso's -y); an unposed box would be in
    # the middle. The third-person view shows it too.
    for frame in head_frames:
        mask = _orange(frame)
        assert mask.mean() > 0.02
        assert np.flatnonzero(mask.any(axis=0)).mean() < 256 / 2 - 20
    assert _orange(render_frames[0]).sum() > 0
    stats = json.loads((out / "meta/stats.json").read_text())["observation.images.head"]
    assert stats["count"] == [4] and np.asarray(stats["mean"]).shape == (3, 1, 1)
