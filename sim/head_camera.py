"""The G1's head camera: where Unitree mounts it, and offscreen pictures from it.

The G1 carries an Intel RealSense D435i in its head. Unitree's URDF
(`g1_29dof_with_hand.urdf`, joint `d435_joint`) fixes it on `torso_link` at
xyz (0.0576235, 0.01753, 0.41987) m, rpy (0, 0.8307767, 0) rad: 47.6° pitched down. The
D435i's colour sensor sees 69° × 42° (1280 × 720, 16:9; Intel's datasheet), so the camera's
vertical field of view is 42° and pictures keep the 16:9 aspect. The menagerie's model has no
camera; `add_head_camera` adds it as MuJoCo camera "head" (it looks along its −z with +y up,
so its x axis is the torso's −y and its y axis the pitched torso z).
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim.errors import SimError

HEAD_CAMERA = "head"
HEAD_CAMERA_BODY = "torso_link"
HEAD_CAMERA_POS_M = (0.0576235, 0.01753, 0.41987)
HEAD_CAMERA_PITCH_RAD = 0.8307767
HEAD_CAMERA_FOVY_DEG = 42.0
HEAD_IMAGE_SIZE = (256, 144)
"""(width, height) of the exported head pictures [px]: the D435i's 16:9."""


def add_head_camera(spec: mujoco.MjSpec) -> None:
    """Add camera "head" to the G1's spec at the D435i's mount."""
    pitch = HEAD_CAMERA_PITCH_RAD
    spec.body(HEAD_CAMERA_BODY).add_camera(
        name=HEAD_CAMERA, pos=list(HEAD_CAMERA_POS_M), fovy=HEAD_CAMERA_FOVY_DEG,
        quat=_camera_quat(pitch).tolist())


def _camera_quat(pitch: float) -> np.ndarray:
    """(w, x, y, z) of the camera frame in the torso frame: x = −y_torso, y = the torso's z
    pitched by `pitch` about y, z = −(viewing direction)."""
    x_axis = np.array([0.0, -1.0, 0.0])
    y_axis = np.array([np.sin(pitch), 0.0, np.cos(pitch)])
    z_axis = np.cross(x_axis, y_axis)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x_axis, y_axis, z_axis]).reshape(-1))
    return quat


class CameraRenderer:
    """Offscreen pictures of a model from one of its cameras, posed from a qpos.

    Args:
        model: A compiled G1 model with the camera (it is only read).
        camera: The camera's name.
        size: (width, height) [px]; within the model's offscreen buffer.
        shadows: Draw shadows and reflections. Off by default: under software OpenGL (2 cores)
            the shadow pass costs ~0.55 s of a ~0.7 s 256 x 144 picture, the floor's reflection
            ~0.08 s more, and a head camera's picture looks the same without them.

    Raises:
        SimError: no such camera, or no OpenGL context (set MUJOCO_GL=egl or osmesa).
    """

    def __init__(self, model: mujoco.MjModel, camera: str = HEAD_CAMERA,
                 size: tuple[int, int] = HEAD_IMAGE_SIZE, shadows: bool = False):
        try:
            self.camera_id = model.camera(camera).id
        except KeyError:
            raise SimError(f"the model has no camera {camera!r}") from None
        self.model = model
        self.data = mujoco.MjData(model)
        width, height = size
        try:
            self._renderer = mujoco.Renderer(model, height=height, width=width)
        except Exception as exc:  # noqa: BLE001 - every GL back-end fails in its own way
            raise SimError(f"offscreen rendering is unavailable ({type(exc).__name__}: {exc}); "
                           "set MUJOCO_GL=egl or MUJOCO_GL=osmesa") from None
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = shadows

    def render(self, qpos: np.ndarray) -> np.ndarray:
        """(height, width, 3) uint8 picture with the model posed at `qpos` (nq,)."""
        qpos = np.asarray(qpos, float)
        if qpos.shape != (self.model.nq,):
            raise SimError(f"qpos has shape {qpos.shape}, the model needs ({self.model.nq},)")
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, self.camera_id)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()
