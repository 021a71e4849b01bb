"""`--video`: each episode rendered from its recorded states with MuJoCo's offscreen renderer,
stored as LeRobot expects (one MP4 per episode under videos/, the video feature in info.json,
from/to timestamps in the episodes table), every frame shown at its tick's true time, so an
episode with ticks missing has the same gap in its video as in its data. Tiny: a few frames at
64×48."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from recordings import ExportCfg, Recorder, export_lerobot
from recordings.synthetic_ticks import synthetic_tick

av = pytest.importorskip("av")


@pytest.fixture(scope="module")
def g1_joint_names():
    from sim.model import actuated_joint_names, load_g1_spec

    return actuated_joint_names(load_g1_spec())


@pytest.mark.slow
def test_video_export(tmp_path, meta, g1_joint_names):
    root = tmp_path / "data"
    ticks = ([0, 1, 4, 5], [0, 1, 2])  # the first episode lacks ticks 2 and 3
    lengths = tuple(len(t) for t in ticks)
    with Recorder(root) as rec:
        for kept in ticks:
            rec.start("walk", None, {**meta, "joint_names": g1_joint_names})
            for k in kept:
                tick = synthetic_tick(k)
                links, quats = tick.link_positions.copy(), tick.link_quats.copy()
                links[0] = [0.0, 0.3 * k, 0.78]  # the pelvis walks sideways through the view
                quats[0] = [1.0, 0.0, 0.0, 0.0]
                rec.on_tick(dataclasses.replace(tick, q=np.zeros(29), link_positions=links,
                                                link_quats=quats))
            rec.stop()
    out = tmp_path / "lerobot"
    # The head camera's video is tested in test_recordings_scenes.py; here only the render.
    export_lerobot(ExportCfg(out=out, root=root, video=True, video_size=(64, 48),
                             head_video=False), progress=False)
    info = json.loads((out / "meta/info.json").read_text())
    feature = info["features"]["observation.images.render"]
    assert feature["dtype"] == "video" and feature["shape"] == [48, 64, 3]
    assert feature["info"]["video.fps"] == 50 and feature["info"]["video.codec"] == "av1"
    assert info["video_path"] == ("videos/{video_key}/chunk-{chunk_index:03d}/"
                                  "file-{file_index:03d}.mp4")
    episodes = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    for e, (kept, row) in enumerate(zip(ticks, episodes, strict=True)):
        n = len(kept)
        key = "videos/observation.images.render"
        assert (row[f"{key}/chunk_index"], row[f"{key}/file_index"]) == (0, e)
        assert row[f"{key}/from_timestamp"] == 0.0
        assert row[f"{key}/to_timestamp"] == pytest.approx((kept[-1] + 1) / 50)
        path = out / info["video_path"].format(video_key="observation.images.render",
                                               chunk_index=0, file_index=e)
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            decoded = list(container.decode(stream))
            frames = [f.to_ndarray(format="rgb24") for f in decoded]
            assert int(stream.base_rate) == 50
        # Each frame at its tick's time, as the data rows' timestamps (tick / 50 Hz).
        np.testing.assert_allclose([float(f.time) for f in decoded], np.array(kept) / 50,
                                   atol=1e-6)
        assert len(frames) == n and frames[0].shape == (48, 64, 3)
        # The robot moved between the first and the last frame, so the pictures differ.
        assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).mean() > 1.0
        stats = row["stats/observation.images.render/mean"]
        assert np.asarray(stats).shape == (3, 1, 1)
    stats = json.loads((out / "meta/stats.json").read_text())["observation.images.render"]
    assert np.asarray(stats["min"]).shape == (3, 1, 1)
    assert 0.0 <= np.min(stats["min"]) <= np.max(stats["max"]) <= 1.0
    assert stats["count"] == [sum(lengths)]
