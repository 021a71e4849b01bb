"""The 3D view and the calibration picture from the real G1 model, without a browser.

The scene is drawn from a snapshot of a real loop (lock-step, synthetic operator) into a real
viser server; the expected poses come from MuJoCo's kinematics of the snapshot's qpos on a fresh
MjData, computed here.
"""

from __future__ import annotations

import socket

import mujoco
import numpy as np
import pytest
import viser

from console.picture import SIZE, calibration_pose_image, drawn_figure
from console.scene import BESIDE_M, RobotScene
from server.io.ingest import FrameStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator

pytestmark = pytest.mark.slow


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def loop():
    stream = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="reciprocate")))
    loop = TeleopLoop(LoopCfg(realtime=False), FrameStore(), stream=stream)
    loop.run_lockstep(2.5)  # calibrated after 1 s, then tracking
    assert loop.snapshot.safety == "running"
    return loop


@pytest.fixture(scope="module")
def server():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield server
    server.stop()


def test_scene_draws_the_snapshot_without_touching_the_loops_model_or_data(loop, server):
    model = loop.sim.model
    framewidth = float(model.vis.scale.framewidth)
    qpos = loop.sim.data.qpos.copy()
    scene = RobotScene(server, model)
    scene.view.follow = False
    scene.apply_view()
    snapshot = loop.snapshot
    assert scene.update(snapshot)
    # mjviser rescales model.vis; it got a copy, and the loop's data was never written.
    assert float(model.vis.scale.framewidth) == framewidth
    np.testing.assert_array_equal(loop.sim.data.qpos, qpos)

    expected = mujoco.MjData(model)
    expected.qpos[:] = snapshot.qpos
    mujoco.mj_kinematics(model, expected)
    # mjviser's batched handles, one per distinct geometry; hidden ones (collision geoms) are
    # not moved.
    groups = [g for g in scene._mj._mesh_groups if g.handle.visible]
    assert len(groups) >= 20
    for group in groups:
        np.testing.assert_allclose(group.handle.batched_positions,
                                   expected.xpos[group.body_ids], atol=1e-5)
    np.testing.assert_allclose(scene._target_ghosts.batched_positions,
                               snapshot.target_positions, atol=1e-5)
    np.testing.assert_allclose(scene._operator_dots.batched_positions,
                               snapshot.operator_positions + BESIDE_M, atol=1e-5)


def test_follow_camera_shifts_the_world_so_the_pelvis_is_at_the_origin(loop, server):
    scene = RobotScene(server, loop.sim.model)
    assert scene.view.follow
    snapshot = loop.snapshot
    scene.update(snapshot)
    pelvis = loop.sim.model.body("pelvis").id
    expected = mujoco.MjData(loop.sim.model)
    expected.qpos[:] = snapshot.qpos
    mujoco.mj_kinematics(loop.sim.model, expected)
    np.testing.assert_allclose(scene.offset(), -expected.xpos[pelvis], atol=1e-9)
    np.testing.assert_allclose(scene._overlay.position, -expected.xpos[pelvis], atol=1e-5)


def test_a_snapshot_of_another_model_is_not_drawn(loop, server):
    scene = RobotScene(server, loop.sim.model)
    frames = scene.frames
    bad = type(loop.snapshot)(**{**vars(loop.snapshot), "qpos": np.zeros(3)})
    assert not scene.update(bad)
    assert scene.frames == frames


def test_calibration_picture_is_rendered_offscreen(loop):
    image, how = calibration_pose_image(loop.sim.model)
    assert image.dtype == np.uint8 and image.shape == (SIZE[1], SIZE[0], 3)
    assert how in ("egl", "osmesa", "glfw", "drawn")
    assert image.std() > 10.0  # a picture, not a blank buffer


def test_drawn_figure_when_nothing_renders(loop):
    image = drawn_figure(loop.sim.model)
    assert image.shape == (SIZE[1], SIZE[0], 3)
    # Dark bones on a white figure: both present.
    assert (image < 100).any() and (image > 200).any()


def test_the_console_redraws_a_simulation_the_loop_rebuilt():
    from console.app import ConsoleServer
    from server.loop import commands as cmd

    loop = TeleopLoop(LoopCfg(realtime=False), FrameStore(),
                      stream=SyntheticStream(SyntheticOperator()))
    console = ConsoleServer(loop, port=free_port()).start()
    try:
        first = console.scene
        assert first.source_model is loop.sim.model
        # A new policy in the same base mode: a new simulation on the same compiled model
        # (sim.shared_g1_model), so the scene stays and draws the new simulation's state.
        sim, frames = loop.sim, first.frames
        future = loop.submit(cmd.SetPolicy("ik"))
        loop.tick()
        assert future.result(timeout=1.0)["policy"] == "ik" and loop.sim is not sim
        console._render(loop.snapshot)
        assert console.scene is first and first.frames == frames + 1
        # The free base is another model, with the harness's mocap target gone but the same
        # joints and geometry: the drawn robot stays (no mesh reload for the browsers) and
        # draws the new model's state, checked against MuJoCo's kinematics of its qpos.
        future = loop.submit(cmd.SetPolicy("loco-ik"))
        loop.tick()
        assert future.result(timeout=5.0)["base_mode"] == "free"
        console._render(loop.snapshot)
        assert console.scene is first and first.source_model is loop.sim.model
        expected = mujoco.MjData(loop.sim.model)
        expected.qpos[:] = loop.snapshot.qpos
        mujoco.mj_kinematics(loop.sim.model, expected)
        shift = -expected.xpos[first.tracked]  # the follow camera keeps the pelvis at 0
        groups = [g for g in first._mj._mesh_groups if g.handle.visible]
        for group in groups:
            np.testing.assert_allclose(group.handle.batched_positions,
                                       expected.xpos[group.body_ids] + shift, atol=1e-5)
        # A fixed base has other joints (no floating base): that scene cannot draw it.
        from sim.model import G1ModelCfg, build_g1_model

        assert first.can_draw(loop.sim.model)
        assert not first.can_draw(build_g1_model(G1ModelCfg(base_mode="fixed")))
    finally:
        console.stop()


def test_every_icon_the_panels_use_is_warmed_at_start():
    """An icon missing from console.layout.ICONS would be read from viser's zip during the
    first page load, holding the interpreter lock from the loop (the page-load stall)."""
    import re
    from pathlib import Path

    from console.layout import ICONS

    used = set()
    for source in Path("console").rglob("*.py"):
        used |= set(re.findall(r"viser\.Icon\.([A-Z_]+)", source.read_text()))
    assert used and used <= set(ICONS), sorted(used - set(ICONS))
