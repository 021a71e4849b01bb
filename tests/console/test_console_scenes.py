"""The Scene tab: the task scene control, its read-out in the header and the tab, and the head
camera drawn in the console.

The read-outs are pure functions, tested alone. The rest runs a real loop in lock-step (the test
thread ticks it, as the loop thread would) and a real console, with a real websocket client in
place of a browser: viser builds its session and panels as for a browser, and the tests call the
panels' callbacks directly and refresh them from `gather(loop)`. The head camera's pictures are
rendered here with MuJoCo (EGL), from real snapshots.
"""

from __future__ import annotations

import dataclasses
import io
import socket
import threading
import time

import msgspec
import mujoco
import numpy as np
import pytest
import trimesh
import viser
from viser._messages import ViewerCameraMessage
from websockets.sync.client import connect

from console.config import ConsoleCfg
from console.format import activity_line, status_line
from console.head_view import HeadView
from console.panels.header_panel import HeaderPanel
from console.panels.scene_panel import ScenePanel, head_note
from console.scene_readout import (
    scene_header_text,
    scene_markdown,
    switching_to,
    throw_speed_or_refusal,
)
from console.view import gather
from server.io.ingest import FrameStore
from server.loop import commands as cmd
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator
from sim.head_camera import HEAD_IMAGE_SIZE
from sim.scenes import CATCH_RADIUS_M, KICK_RADIUS_M

BOX = {"scene": "box", "success": True, "count": 2, "best": 2, "attempts": 3,
       "text": "box +12 cm, lifted 2×", "objects": ["box"], "throw_speed_mps": 4.0}
CATCH = {"scene": "catch", "success": False, "count": 0, "best": 0, "attempts": 5,
         "text": "thrown", "objects": ["ball"], "throw_speed_mps": 6.5}


def _plain(text: str) -> None:
    for repr_mark in ("{'", "None", "}", "'"):
        assert repr_mark not in text, text


# ------------------------------------------------------------------ pure read-outs
def test_the_scene_readout_says_success_tally_best_and_attempts_in_words():
    text = scene_markdown(BOX)
    _plain(text)
    assert "Scene **box**: a table with a box to lift with both hands" in text
    assert "| task | ✔ success |" in text
    assert "| so far | lifted 2× |" in text and "| best | lifted 2× |" in text
    assert "| attempts | 3 (resets) |" in text and "| now | box +12 cm, lifted 2× |" in text
    assert "throw speed" not in text  # only the catch scene throws
    catch = scene_markdown(CATCH)
    _plain(catch)
    assert "| task | ○ not yet |" in catch and "| so far | touched 0 throws |" in catch
    assert "| attempts | 5 (resets, throws) |" in catch and "| throw speed | 6.5 m/s |" in catch
    assert scene_markdown({**BOX, "scene": "none"}).startswith("Scene **none**: the G1 alone")
    assert scene_markdown(None) == "The loop reports no task scene."


def test_the_header_names_the_scene_and_its_success_only_when_there_is_one():
    status = {"policy": "ik", "base_mode": "harness", "source": "synthetic"}
    bare = status_line("running", "", status)
    assert status_line("running", "", {**status, "scene": {**BOX, "scene": "none"}}) == bare
    line = status_line("running", "", {**status, "scene": BOX})
    assert line == bare + " · scene **box** ✔ success · lifted 2×"
    assert scene_header_text({**CATCH, "count": 0}) == "scene **catch**"  # no tally yet
    assert scene_header_text({**CATCH, "count": 1}) == "scene **catch** · touched 1 throws"


def test_a_scene_switch_in_progress_is_named_in_the_header_and_the_tab():
    status = {"commands": {"preparing": ["policy ik", "scene paddle"]}}
    assert switching_to(status) == "paddle"
    assert switching_to({"commands": {"preparing": ["policy ik"]}}) is None
    assert ("⏳ switching to scene paddle (building it; the robot restarts standing)"
            in activity_line(status))


def test_the_throw_speed_field_refuses_garbage_and_out_of_range_in_words():
    assert throw_speed_or_refusal("6") == (6.0, "")
    assert throw_speed_or_refusal(12) == (12.0, "")
    for garbage in ("abc", "", None, float("nan"), float("inf")):
        speed, why = throw_speed_or_refusal(garbage)
        assert speed is None and why.startswith("the throw speed is not a number"), garbage
    for far in (0.5, 50.0, -4.0):
        speed, why = throw_speed_or_refusal(far)
        assert speed is None and "is outside the allowed 1-12 m/s" in why, far


def test_the_head_camera_note_says_off_why_not_or_its_rate_and_cost():
    assert "off" in head_note(0.0, "", 0, [])
    assert head_note(2.0, "no head camera picture: no GL", 0, []) == (
        "⚠ no head camera picture: no GL")
    assert "waiting for the first picture" in head_note(2.0, "", 0, [])
    assert head_note(2.0, "", 3, [80.0, 90.0, 100.0]).endswith("2 pictures/s, 90 ms each to render")


# ------------------------------------------------------------------ a real loop and console
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Client:
    """A websocket client that viser takes for a browser: it sends the camera message a page
    sends when it opens (viser's sign that a client connected) and reads what comes back."""

    def __init__(self, port: int):
        self.ws = connect(f"ws://127.0.0.1:{port}", max_size=None,
                          subprotocols=[f"viser-v{viser.__version__}"])  # type: ignore[list-item]
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        camera = ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(3.0, 0.0, 1.0), fov=1.0, near=0.01, far=100.0,
            image_height=600, image_width=800, look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0))
        self.ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))

    def _read(self) -> None:
        try:
            while True:
                self.ws.recv()
        except Exception:  # noqa: BLE001 - closed at the end of the module
            return

    def close(self) -> None:
        self.ws.close()


def _wait(condition, timeout_s: float = 20.0, loop: TeleopLoop | None = None) -> None:
    """Wait until `condition()`, ticking `loop` meanwhile (it runs in lock-step)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        if loop is not None:
            loop.tick()
        else:
            time.sleep(0.02)


@pytest.fixture(scope="module")
def served():
    stream = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="reciprocate")))
    loop = TeleopLoop(LoopCfg(realtime=False), FrameStore(), stream=stream)
    loop.run_lockstep(1.5)  # calibrated after 1 s, then tracking
    from console.app import ConsoleServer

    console = ConsoleServer(loop, port=_free_port(), cfg=ConsoleCfg(head_camera_hz=4.0)).start()
    time.sleep(0.6)  # the head camera waits for a browser
    frames_before_a_browser = console.head.frames
    client = _Client(console.port)
    try:
        _wait(lambda: console.sessions())
        session = console.sessions()[0]
        assert session.in_control()  # the first browser to connect
        yield loop, console, session, frames_before_a_browser
    finally:
        client.close()
        console.stop()


def _panel(session, kind):
    return next(p for p in session.panels if isinstance(p, kind))


def _ball_radius(console, loop) -> float:
    """The radius of the ball the 3D view draws [m] (from the mesh sent to the browsers)."""
    ball = loop.sim.model.body("ball").id
    group = next(g for g in console.scene._mj._mesh_groups if ball in g.body_ids)
    mesh = trimesh.load(io.BytesIO(group.handle.glb_data), file_type="glb", force="mesh")
    assert isinstance(mesh, trimesh.Trimesh)
    return float(np.linalg.norm(mesh.vertices, axis=1).max())


def _answer_is(panel: ScenePanel, start: str) -> bool:
    return panel.answer.content.startswith(start)


@pytest.mark.slow
def test_the_scene_control_switches_the_scene_and_the_dropdown_shows_the_one_in_force(served):
    loop, console, session, _ = served
    panel, header = _panel(session, ScenePanel), _panel(session, HeaderPanel)
    session.refresh(gather(loop))
    assert panel.scene.value == "none" and "scene" not in header.state.content
    assert panel.reset.disabled  # nothing to reset in the empty scene
    first_scene = console.scene
    # The operator picks "box" and presses Use this scene: SetScene reaches the loop, which
    # rebuilds the simulation with the table and the box.
    panel.scene.value = "box"
    panel._use_scene(None)
    assert panel.answer.content.startswith("⏳ switching to **box**")
    _wait(lambda: _answer_is(panel, "✔"), loop=loop)
    assert loop.scene_name == "box" and loop.sim.scene.objects == ("box",)
    assert panel.answer.content == "✔ scene **box** in force, reset"
    session.refresh(gather(loop))
    assert panel.scene.value == "box" and not panel.reset.disabled
    assert "scene **box**" in header.state.content
    assert "Scene **box**: a table with a box" in panel.state.content
    assert "| task | ○ not yet |" in panel.state.content

    # The 3D view is rebuilt for the new model: the table (world geometry) and the box (a
    # free body) are drawn, the box where MuJoCo's kinematics of the snapshot puts it.
    console._render(loop.snapshot)
    scene = console.scene
    assert scene is not first_scene and scene.source_model is loop.sim.model
    assert console.server.scene.get_handle_by_name("/fixed_bodies/world/group0") is not None
    box = loop.sim.model.body("box").id
    expected = mujoco.MjData(loop.sim.model)
    expected.qpos[:] = loop.snapshot.qpos
    mujoco.mj_kinematics(loop.sim.model, expected)
    group = next(g for g in scene._mj._mesh_groups if box in g.body_ids)
    row = list(group.body_ids).index(box)
    np.testing.assert_allclose(group.handle.batched_positions[row],
                               expected.xpos[box] + scene.offset(), atol=1e-5)

    # A switch made elsewhere (the API, another browser) shows in the dropdown and the header.
    future = loop.submit(cmd.SetScene("kick"))
    _wait(future.done, loop=loop)
    session.refresh(gather(loop))
    assert panel.scene.value == "kick" and "scene **kick**" in header.state.content


@pytest.mark.slow
def test_a_throw_speed_out_of_range_or_garbage_is_refused_in_words_and_changes_nothing(served):
    loop, console, session, _ = served
    panel = _panel(session, ScenePanel)
    assert loop.scene_name == "kick"  # the previous test's
    console._render(loop.snapshot)
    assert _ball_radius(console, loop) == pytest.approx(KICK_RADIUS_M, rel=0.02)
    scene, speed = loop.scene_name, loop.throw_speed_mps
    applied = loop.snapshot.status["commands"]["applied"]
    panel.scene.value = "catch"
    for typed, words in ((50.0, "throw speed 50.0 m/s is outside the allowed 1-12 m/s"),
                         (float("nan"), "the throw speed is not a number")):
        panel.throw.value = typed
        panel._use_scene(None)
        assert panel.answer.content.startswith(f"✖ **refused:** {words}"), panel.answer.content
        assert panel.answer.content.endswith("— nothing changed")
        for _ in range(3):
            loop.tick()
        assert loop.scene_name == scene and loop.throw_speed_mps == speed
        assert loop.snapshot.status["commands"]["applied"] == applied  # nothing was sent
        _wait(lambda: panel.throw.value == speed)  # the field shows the speed in force again

    # A refusal by the loop's side (here: another browser took control) is shown in words too.
    console.arbiter.take(session.client_id + 1)
    try:
        panel.throw.value = 6.0
        panel._use_scene(None)
        assert panel.answer.content.startswith(
            f"✖ **refused:** browser {session.client_id + 2} holds control"), panel.answer.content
    finally:
        console.arbiter.take(session.client_id)
    assert loop.scene_name == scene

    # In range: the catch scene, throwing at the typed speed, and the read-out says so.
    panel.throw.value = 6.0
    panel._use_scene(None)
    _wait(lambda: _answer_is(panel, "✔"), loop=loop)
    assert loop.scene_name == "catch" and loop.throw_speed_mps == 6.0
    assert panel.answer.content == "✔ scene **catch** in force, reset · throws at 6 m/s"
    session.refresh(gather(loop))
    assert "| throw speed | 6 m/s |" in panel.state.content and not panel.throw.disabled
    # Reset throws again, at a new speed.
    attempts = loop.snapshot.status["scene"]["attempts"]
    panel.throw.value = 8.0
    panel._reset(None)
    _wait(lambda: loop.throw_speed_mps == 8.0 and _answer_is(panel, "✔"), loop=loop)
    loop.tick()
    assert loop.snapshot.status["scene"]["attempts"] > attempts

    # The 3D view draws the catch scene's ball (a kick ball has the same joints and geom count,
    # not the same look), where it is, also once it flies (thrown when the operator has driven
    # the robot for a second).
    ball = loop.sim.model.body("ball").id
    console._render(loop.snapshot)
    assert _ball_radius(console, loop) == pytest.approx(CATCH_RADIUS_M, rel=0.02)
    group = next(g for g in console.scene._mj._mesh_groups if ball in g.body_ids)
    row = list(group.body_ids).index(ball)
    start = group.handle.batched_positions[row].copy()
    since, dof = loop.snapshot.time_s, int(loop.sim.model.jnt_dofadr[loop.sim.model.body(
        ball).jntadr[0]])
    _wait(lambda: np.linalg.norm(loop.sim.data.qvel[dof:dof + 3]) > 1.0, loop=loop)
    assert loop.snapshot.time_s - since < 5.0  # thrown within a few seconds of driving
    for _ in range(10):  # 0.2 s of flight
        loop.tick()
    console._render(loop.snapshot)
    expected = mujoco.MjData(loop.sim.model)
    expected.qpos[:] = loop.snapshot.qpos
    mujoco.mj_kinematics(loop.sim.model, expected)
    drawn = group.handle.batched_positions[row]
    np.testing.assert_allclose(drawn, expected.xpos[ball] + console.scene.offset(), atol=1e-5)
    assert np.linalg.norm(drawn - start) > 0.2  # it moved, and the view followed


@pytest.mark.slow
def test_the_head_camera_sees_the_objects_move_and_never_touches_the_loop(served):
    loop, console, session, _ = served
    if loop.scene_name != "box":
        future = loop.submit(cmd.SetScene("box"))
        _wait(future.done, loop=loop)
    loop.tick()
    snapshot = loop.snapshot
    qpos = loop.sim.data.qpos.copy()
    view = HeadView()
    try:
        picture = view.render(loop.sim.model, snapshot)
        assert picture is not None, view.note
        width, height = HEAD_IMAGE_SIZE
        assert picture.shape == (height, width, 3) == (144, 256, 3)
        assert picture.dtype == np.uint8 and picture.std() > 10.0  # a picture, not a blank
        # The box lifted 10 cm off the table: the head camera sees it move.
        box = loop.sim.model.body("box")
        lifted = snapshot.qpos.copy()
        lifted[loop.sim.model.jnt_qposadr[box.jntadr[0]] + 2] += 0.10
        moved = view.render(loop.sim.model, dataclasses.replace(snapshot, qpos=lifted))
        assert moved is not None
        changed = np.abs(moved.astype(int) - picture.astype(int)).max(axis=2) > 30
        assert changed.mean() > 0.01, changed.mean()  # >1 % of the pixels
        assert view.frames == 2 and len(view.render_ms) == 2
        # A snapshot of another model (a switch under way) is skipped, not drawn wrongly.
        short = dataclasses.replace(snapshot, qpos=snapshot.qpos[:-7])
        assert view.render(loop.sim.model, short) is None and view.note == ""
    finally:
        view.close()
    np.testing.assert_array_equal(loop.sim.data.qpos, qpos)  # the loop's data untouched

    # Unavailable pictures become a one-line note.
    missing = HeadView(camera="no_such_camera")
    assert missing.render(loop.sim.model, snapshot) is None
    assert missing.note == "no head camera picture: the model has no camera 'no_such_camera'"


@pytest.mark.slow
def test_the_console_shows_head_camera_pictures_only_while_a_browser_watches(served):
    loop, console, session, frames_before_a_browser = served
    panel = _panel(session, ScenePanel)
    assert frames_before_a_browser == 0
    loop.tick()
    _wait(lambda: console.head.frames >= 1 and console.head_picture is not None)
    picture = console.head_picture
    assert picture.shape == (144, 256, 3)
    _wait(lambda: panel.head.image is console.head_picture)  # shown on the Scene tab
    session.refresh(gather(loop))
    assert "4 pictures/s" in panel.head_note.content
    console.cfg.head_camera_hz = 0.0
    session.refresh(gather(loop))
    assert "off" in panel.head_note.content
