"""Offscreen pictures of the model in a keyframe (MuJoCo's renderer; MUJOCO_GL picks EGL/OSMesa)."""

from __future__ import annotations

import mujoco
import numpy as np

from sim.errors import SimError


def render_keyframe(model: mujoco.MjModel, keyframe: str = "calibration", *, width: int = 360,
                    height: int = 440, lookat: tuple[float, float, float] = (0.1, 0.0, 0.7),
                    distance: float = 2.3, azimuth: float = 140.0, elevation: float = -10.0
                    ) -> np.ndarray:
    """An RGB picture (height, width, 3) uint8 of `model` in `keyframe`.

    The model is only read; the pose lives in a private MjData. Width and height must fit the
    model's offscreen buffer (`visual.global_.offwidth/offheight`).

    Raises:
        SimError: if the keyframe does not exist or no OpenGL context can be made.
    """
    try:
        key = model.key(keyframe).id
    except KeyError:
        raise SimError(f"the model has no keyframe {keyframe!r}") from None
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_forward(model, data)
    camera = mujoco.MjvCamera()
    camera.lookat[:] = lookat
    camera.distance, camera.azimuth, camera.elevation = distance, azimuth, elevation
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # noqa: BLE001 - every GL back-end fails in its own way
        raise SimError(f"offscreen rendering is unavailable ({type(exc).__name__}: {exc}); "
                       "set MUJOCO_GL=egl or MUJOCO_GL=osmesa") from None
    try:
        renderer.update_scene(data, camera)
        return renderer.render().copy()
    finally:
        renderer.close()
