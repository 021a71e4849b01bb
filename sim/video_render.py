"""Offscreen videos for the optical-flow latency experiment: the robot from its joint states and
the operator as a stick figure from its six tracked link positions (MuJoCo's renderer;
MUJOCO_GL=egl or osmesa).

Rendering is the experiment's cost on a machine without a GPU (llvmpipe: ~0.4 s a frame for the
whole G1, 393k mesh faces, on 2 busy cores), so the robot renderer draws only the visual meshes of
one subtree (by default the right arm from the shoulder on, ~78k faces, ~0.09 s a frame at
160x120) with shadows and reflections off: the camera looks at that arm, and the rest of the
robot would be static background there.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from controller.links import LEFT_FOOT, LEFT_HAND, PELVIS, RIGHT_FOOT, RIGHT_HAND, TORSO
from sim.errors import SimError

__all__ = ["CameraCfg", "FigureRenderer", "RobotRenderer", "interpolate_qpos"]

_HIDDEN_GROUP = 5  # geom group the hidden geoms are moved to; off in the renderer's options
_VISUAL_GROUP = 2  # the G1's visual meshes (group 3: collision primitives)
_BONES = ((PELVIS, TORSO), (TORSO, LEFT_HAND), (TORSO, RIGHT_HAND), (PELVIS, LEFT_FOOT),
          (PELVIS, RIGHT_FOOT))


@dataclass(kw_only=True)
class CameraCfg:
    """A free camera aimed at `lookat` (MuJoCo's `mjvCamera`).

    Attributes:
        lookat: Point looked at, world frame [m].
        distance: From the camera to `lookat` [m].
        azimuth: Heading of the view direction [deg]; 90 looks along +y (from the robot's right
            side, the robot facing +x, which then points to the right of the image).
        elevation: Pitch of the view direction [deg]; negative looks down.
    """

    lookat: tuple[float, float, float] = (0.0, 0.0, 1.0)
    distance: float = 0.8
    azimuth: float = 90.0
    elevation: float = -10.0

    def camera(self) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.lookat[:] = self.lookat
        cam.distance, cam.azimuth, cam.elevation = self.distance, self.azimuth, self.elevation
        return cam


def _renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
        raise SimError(f"{width}x{height} exceeds the model's offscreen buffer "
                       f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}")
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # noqa: BLE001 - every GL back-end fails in its own way
        raise SimError(f"offscreen rendering is unavailable ({type(exc).__name__}: {exc}); "
                       "set MUJOCO_GL=egl or MUJOCO_GL=osmesa") from None


def _plain(scene: mujoco.MjvScene) -> None:
    scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0


class RobotRenderer:
    """Pictures of the G1 (H, W, 3) uint8 at given joint states, one private model copy.

    Args:
        model: The simulated model (only read; a copy is changed to hide geoms).
        width, height: Picture size [px], within the model's offscreen buffer.
        camera: Where the camera looks from.
        subtree: Body whose subtree's visual meshes are drawn; None draws the whole robot.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int, camera: CameraCfg,
                 subtree: str | None = "right_shoulder_pitch_link"):
        self.model = copy.deepcopy(model)  # the shared model is never written
        self.option = mujoco.MjvOption()
        if subtree is not None:
            try:
                root = self.model.body(subtree).id
            except KeyError:
                raise SimError(f"the model has no body {subtree!r}") from None
            keep = np.array([self._below(int(b), root) for b in self.model.geom_bodyid])
            self.model.geom_group[~keep] = _HIDDEN_GROUP
            self.option.geomgroup[:] = 0
            self.option.geomgroup[_VISUAL_GROUP] = 1
        self.data = mujoco.MjData(self.model)
        self.camera = camera.camera()
        self._renderer = _renderer(self.model, width, height)

    def _below(self, body: int, root: int) -> bool:
        while body > 0:
            if body == root:
                return True
            body = int(self.model.body_parentid[body])
        return False

    def render(self, qpos: np.ndarray) -> np.ndarray:
        """The picture at joint state `qpos` (nq,)."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        self._renderer.update_scene(self.data, self.camera, self.option)
        _plain(self._renderer.scene)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> RobotRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_FIGURE_XML = """
<mujoco model="operator_figure">
  <visual>
    <global offwidth="{w}" offheight="{h}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="skin" type="2d" builtin="checker" rgb1="0.95 0.55 0.2" rgb2="0.55 0.25 0.1"
             width="64" height="64"/>
    <material name="skin" texture="skin" texrepeat="3 3"/>
    <texture name="bone" type="2d" builtin="checker" rgb1="0.9 0.45 0.1" rgb2="0.45 0.2 0.05"
             width="64" height="64"/>
    <material name="bone" texture="bone" texrepeat="4 4"/>
  </asset>
  <worldbody>
    <light pos="0 -2 3" dir="0 0.6 -0.8"/>
    {bodies}
  </worldbody>
</mujoco>
"""
_FIGURE_SIZES = (0.09, 0.10, 0.045, 0.045, 0.06, 0.06)  # sphere radius per link [m]


class FigureRenderer:
    """Pictures (H, W, 3) uint8 of the operator as a stick figure: a checkered sphere at each
    drawn link and orange limbs between drawn links (`controller.links` order).

    Args:
        width, height: Picture size [px].
        camera: Where the camera looks from.
        links: The links drawn, by index; default all six. Draw only what the camera should
            see move: a static hand that the moving one passes in front of confuses the flow
            as much as it would on a real video.
    """

    def __init__(self, width: int, height: int, camera: CameraCfg,
                 links: Sequence[int] = tuple(range(6))):
        self.links = tuple(int(i) for i in links)
        if not self.links or any(not 0 <= i < 6 for i in self.links):
            raise SimError(f"links are indices 0..5 (controller.links), got {links}")
        bodies = "\n    ".join(
            f'<body name="link{i}" mocap="true"><geom type="sphere" size="{_FIGURE_SIZES[i]}" '
            f'material="skin" contype="0" conaffinity="0"/></body>' for i in self.links)
        self.bones = [(a, b) for a, b in _BONES if a in self.links and b in self.links]
        self.model = mujoco.MjModel.from_xml_string(_FIGURE_XML.format(
            w=max(width, 640), h=max(height, 480), bodies=bodies))
        self.data = mujoco.MjData(self.model)
        self._bone_material = self.model.material("bone").id
        self.camera = camera.camera()
        self._renderer = _renderer(self.model, width, height)

    def render(self, positions: np.ndarray) -> np.ndarray:
        """The picture with the links at `positions` (6, 3) [m]."""
        positions = np.asarray(positions, dtype=float)
        if positions.shape != (6, 3):
            raise SimError(f"link positions have shape (6, 3), got {positions.shape}")
        self.data.mocap_pos[:] = positions[list(self.links)]
        mujoco.mj_kinematics(self.model, self.data)
        self._renderer.update_scene(self.data, self.camera)
        scene = self._renderer.scene
        _plain(scene)
        for a, b in self.bones:
            if scene.ngeom >= scene.maxgeom:
                break
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3),
                                np.eye(3).ravel(), np.array([0.9, 0.45, 0.1, 1.0], np.float32))
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.025, positions[a],
                                 positions[b])
            geom.matid = self._bone_material
            scene.ngeom += 1
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> FigureRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def interpolate_qpos(model: mujoco.MjModel, times: np.ndarray, qpos: np.ndarray,
                     at: Sequence[float] | np.ndarray) -> np.ndarray:
    """Joint states (M, nq) at times `at` [s], linear between samples `qpos` (N, nq) at `times`
    (N,) [s, increasing]; the quaternions of free and ball joints renormalised.

    Linear interpolation is symmetric in time, so it shifts no motion; between 50 Hz samples it
    is within 0.1 mm of a 0.5 Hz, 0.1 m hand motion.

    Raises:
        SimError: For times outside the samples.
    """
    times = np.asarray(times, dtype=float)
    at = np.asarray(at, dtype=float)
    if at.size and (at.min() < times[0] - 1e-9 or at.max() > times[-1] + 1e-9):
        raise SimError(f"states are known over [{times[0]:.3f}, {times[-1]:.3f}] s, asked for "
                       f"[{at.min():.3f}, {at.max():.3f}] s")
    out = np.stack([np.interp(at, times, qpos[:, j]) for j in range(qpos.shape[1])], axis=1)
    for j in range(model.njnt):
        kind = model.jnt_type[j]
        if kind in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_BALL):
            a = model.jnt_qposadr[j] + (3 if kind == mujoco.mjtJoint.mjJNT_FREE else 0)
            out[:, a:a + 4] /= np.linalg.norm(out[:, a:a + 4], axis=1, keepdims=True)
    return out
