"""The 3D view: the G1 with its meshes, the floor, the operator's tracked poses and the mapped link
targets, drawn from snapshots.

The robot is drawn by mjviser (the mjlab team's MuJoCo-to-viser scene): it batches the model's
meshes by body, so one update per frame moves every mesh. It gets a copy of the loop's model,
because it rescales `model.vis` for its overlays, and a private MjData whose qpos comes from the
snapshot: the loop's own MjData is never read. Follow camera is mjviser's body tracking: the
world shifts so the tracked body (the pelvis) stays at the origin; the overlays shift with it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
import viser
from mjviser.conversions import get_body_name, is_fixed_body
from mjviser.scene import ViserMujocoScene

from server.loop.snapshot import Snapshot

LAYERS: tuple[str, ...] = ("robot", "floor", "operator", "targets")
OPERATOR_RGB = (255, 140, 30)
STALE_RGB = (120, 120, 120)  # the operator's figure when the stream is stale: the last pose
HOLD_RGB = (224, 49, 49)
LABEL_LIFT_M = np.array([0.0, 0.0, 0.35])  # labels this far above the head link [m]
TARGET_RGB = (40, 200, 255)
FLOOR_M = 30.0  # side of the drawn floor grid [m]
BESIDE_M = np.array([0.0, 1.0, 0.0])  # where "beside the robot" draws the operator [m]
# The operator's stick figure, as link index pairs (controller.links order).
BONES = np.array([[0, 1], [1, 2], [1, 3], [0, 4], [0, 5]])


@dataclass
class SceneMarks:
    """What the scene marks besides the poses, set by the console's refresh thread.

    Attributes:
        stale: The active stream is stale: the operator's figure shows its last pose, greyed.
        recording: An episode is being recorded ("● REC" above the robot).
    """

    stale: bool = False
    recording: bool = False


@dataclass
class ViewState:
    """What the shared 3D view shows (one for all browsers: the scene is shared)."""

    robot: bool = True
    floor: bool = True
    operator: bool = True
    targets: bool = True
    follow: bool = True
    operator_beside: bool = True
    shadows: bool = False  # off: under software WebGL they cost most of each frame

    def as_dict(self) -> dict[str, bool]:
        return dict(vars(self))


def _spheres(server: viser.ViserServer, name: str, rgb, radius: float, opacity: float):
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    return server.scene.add_batched_meshes_simple(
        name, sphere.vertices, sphere.faces,
        batched_wxyzs=np.tile([1.0, 0, 0, 0], (6, 1)), batched_positions=np.zeros((6, 3)),
        batched_colors=np.tile(np.array(rgb, np.uint8), (6, 1)),
        batched_opacities=None if opacity >= 1 else np.full(6, opacity, np.float32),
        cast_shadow=False, receive_shadow=False, lod="off", visible=False)


class RobotScene:
    """Owns the scene nodes; `update(snapshot)` moves them (call from one thread).

    Args:
        server: The viser server.
        model: The loop's model (read, never written: a copy is drawn).
    """

    def __init__(self, server: viser.ViserServer, model: mujoco.MjModel):
        self.server = server
        self.source_model = model
        self.model = copy.deepcopy(model)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        self.view = ViewState()
        server.scene.set_up_direction("+z")
        # mjviser puts moving bodies under /bodies and fixed ones under /fixed_bodies; owning the
        # /bodies frame gives the robot layer one visibility switch.
        self._robot = server.scene.add_frame("/bodies", show_axes=False)
        self._mj = ViserMujocoScene(server, self.model, num_envs=1)
        self._floor = self._replace_floor()
        self.tracked = next((b for b in range(self.model.nbody)
                              if not is_fixed_body(self.model, b)), 0)
        self._overlay = server.scene.add_frame("/overlays", show_axes=False)
        # Parents first: a layer's frame switches its axes and markers together.
        self._operator_frame = server.scene.add_frame("/overlays/operator", show_axes=False)
        self._target_frame = server.scene.add_frame("/overlays/targets", show_axes=False)
        self._operator_axes = server.scene.add_batched_axes(
            "/overlays/operator/axes", np.tile([1.0, 0, 0, 0], (6, 1)), np.zeros((6, 3)),
            axes_length=0.12, axes_radius=0.007, visible=False)
        self._operator_dots = _spheres(server, "/overlays/operator/dots", OPERATOR_RGB, 0.025, 1)
        self._operator_bones = server.scene.add_line_segments(
            "/overlays/operator/bones", np.zeros((len(BONES), 2, 3)), colors=OPERATOR_RGB,
            thickness=3.0, thickness_units="screen", visible=False)
        self._target_axes = server.scene.add_batched_axes(
            "/overlays/targets/axes", np.tile([1.0, 0, 0, 0], (6, 1)), np.zeros((6, 3)),
            axes_length=0.08, axes_radius=0.004, visible=False)
        self._target_ghosts = _spheres(server, "/overlays/targets/ghosts", TARGET_RGB, 0.05,
                                       0.5)
        self._operator_label = server.scene.add_label(
            "/overlays/operator/label", "operator", anchor="bottom-center", visible=False)
        # The robot's labels and the hold disc live under /overlays too: they move with the
        # follow camera's shift like the other overlays.
        self._robot_label = server.scene.add_label(
            "/overlays/robot_label", "", anchor="bottom-center", visible=False)
        disc = trimesh.creation.cylinder(radius=0.55, height=0.01, sections=48)
        self._hold_disc = server.scene.add_mesh_simple(
            "/overlays/hold_disc", disc.vertices, disc.faces, color=HOLD_RGB, opacity=0.45,
            cast_shadow=False, receive_shadow=False, visible=False)
        self._operator_rgb: tuple[int, int, int] | None = OPERATOR_RGB
        self.marks = SceneMarks()
        self.apply_view()
        self.frames = 0

    def _replace_floor(self):
        """Swap mjviser's infinite grid for a finite one that casts no shadow pass.

        An infinite grid is a full-screen shader; under software WebGL it, and shadows, cost
        most of each frame. The finite grid moves with the fixed bodies (the follow camera).
        """
        for geom in range(self.model.ngeom):
            if self.model.geom_type[geom] != mujoco.mjtGeom.mjGEOM_PLANE:
                continue
            body = get_body_name(self.model, int(self.model.geom_bodyid[geom]))
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, geom)
            theirs = self.server.scene.get_handle_by_name(f"/fixed_bodies/{body}/{name}")
            if theirs is not None:
                theirs.remove()
            return self.server.scene.add_grid(
                "/fixed_bodies/console_floor", width=FLOOR_M, height=FLOOR_M, cell_size=0.25,
                section_size=1.0, cell_color=(110, 110, 110), section_color=(150, 150, 150),
                shadow_opacity=0.0, plane_color=(60, 60, 60), plane_opacity=0.35,
                position=self.model.geom_pos[geom], wxyz=self.model.geom_quat[geom])
        return None

    def apply_view(self) -> None:
        """Push the layer switches and the follow mode to the scene."""
        view = self.view
        self._robot.visible = view.robot
        if self._floor is not None:
            self._floor.visible = view.floor
        self._operator_frame.visible = view.operator
        self._target_frame.visible = view.targets
        self._mj.camera_tracking_enabled = view.follow
        self.server.scene.configure_default_lights(True, cast_shadow=view.shadows)

    def offset(self) -> np.ndarray:
        """The world shift of the follow camera (zero when not following) [m]."""
        if not self.view.follow:
            return np.zeros(3)
        return -self.data.xpos[self.tracked].copy()

    def can_draw(self, model: mujoco.MjModel) -> bool:
        """Whether this scene draws `model`'s states: the same joints (qpos layout) and the same
        geometry on the same bodies (a harness's mocap target without geometry may differ).
        Shapes, sizes, meshes and colours count: two task scenes can each add one ball (the
        `kick` and `catch` scenes), alike in every count but not in look."""
        if model.nq != self.model.nq or model.ngeom != self.model.ngeom:
            return False
        shared = min(model.nbody, self.model.nbody)
        geoms_on = model.geom_bodyid
        return (bool(np.all(geoms_on == self.model.geom_bodyid)) and int(geoms_on.max()) < shared
                and bool(np.array_equal(model.jnt_qposadr, self.model.jnt_qposadr))
                and all(np.array_equal(getattr(model, name), getattr(self.model, name))
                        for name in ("geom_type", "geom_size", "geom_dataid", "geom_rgba",
                                     "geom_pos", "geom_quat")))

    def update(self, snapshot: Snapshot) -> bool:
        """Draw `snapshot`; False (nothing drawn) if its qpos does not fit this model."""
        if snapshot.qpos.shape != (self.model.nq,):
            return False
        self.data.qpos[:] = snapshot.qpos
        mujoco.mj_kinematics(self.model, self.data)
        with self.server.atomic():
            self._mj.update_from_mjdata(self.data)
            self._overlay.position = self.offset()
            operator = snapshot.operator_positions
            if operator is not None and self.view.operator_beside:
                operator = operator + BESIDE_M
            self._place(operator, snapshot.operator_quats, self._operator_axes,
                        self._operator_dots)
            if operator is not None:
                self._operator_bones.points = np.asarray(operator, np.float32)[BONES]
            self._operator_bones.visible = operator is not None
            self._place(snapshot.target_positions, snapshot.target_quats,
                        self._target_axes, self._target_ghosts)
            self._mark(snapshot, operator)
        self.frames += 1
        return True

    def _mark(self, snapshot: Snapshot, operator) -> None:
        """Label the operator's figure (grey when stale) and mark a hold and a recording."""
        marks = self.marks
        rgb = STALE_RGB if marks.stale else OPERATOR_RGB
        if rgb != self._operator_rgb:
            self._operator_dots.batched_colors = np.tile(np.array(rgb, np.uint8), (6, 1))
            # An array: this viser's colour setter takes no tuple (only its constructor does).
            self._operator_bones.colors = np.array(rgb, np.uint8)
            self._operator_rgb = rgb
        if operator is not None and self.view.operator:
            self._operator_label.position = np.asarray(operator[1]) + LABEL_LIFT_M
            self._operator_label.text = ("operator: stream stale, last pose" if marks.stale
                                         else "operator")
        self._operator_label.visible = operator is not None
        hold = snapshot.safety in ("hold", "damped")
        robot = self.data.xpos[self.tracked]
        words = []
        if hold:
            words.append(f"⚠ {snapshot.safety.upper()}: press Resume")
        if marks.recording:
            words.append("● REC")
        # Moved only while shown: each move is a message to every browser, 30 times a second.
        if words:
            self._robot_label.text = " · ".join(words)
            self._robot_label.position = robot + np.array([0.0, 0.0, 0.75])
        self._robot_label.visible = bool(words)
        if hold:
            self._hold_disc.position = (robot[0], robot[1], 0.005)
        self._hold_disc.visible = hold

    @staticmethod
    def _place(positions, quats, axes, dots) -> None:
        if positions is None or quats is None:
            axes.visible = dots.visible = False
            return
        positions = np.asarray(positions, np.float32)
        quats = np.asarray(quats, np.float32)
        axes.batched_positions, axes.batched_wxyzs = positions, quats
        dots.batched_positions = positions
        axes.visible = dots.visible = True

    def remove(self) -> None:
        for name in ("/bodies", "/fixed_bodies", "/overlays", "/hull", "/decor"):
            if self.server.scene.get_handle_by_name(name) is not None:
                self.server.scene.remove_by_name(name)
