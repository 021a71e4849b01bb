"""The G1's head camera as the console shows it: pictures rendered in the console process from the
loop's snapshots.

The loop's MjData is never read: `HeadView` poses a private MjData of the loop's model (only
read) from `snapshot.qpos` (which holds the scene's objects' free joints too) with
`sim.head_camera`'s `CameraRenderer`, which renders without shadows and reflections: under
software OpenGL (llvmpipe, 2 cores) the shadow pass alone cost ~550 ms of a ~710 ms 256 × 144
picture, the floor's reflection ~75 ms more; without them a picture costs ~0.1 s (median
93-131 ms, with the machine shared), and the operator's view of the hands and objects loses
nothing it needs.

An OpenGL context belongs to the thread that made it: make and use a HeadView on one thread (the
console's head-camera thread; a test's own thread).
"""

from __future__ import annotations

import logging
import time

import mujoco
import numpy as np

from server.loop.snapshot import Snapshot
from sim.errors import SimError
from sim.head_camera import HEAD_CAMERA, HEAD_IMAGE_SIZE, CameraRenderer

log = logging.getLogger(__name__)


def blank_picture(size: tuple[int, int] = HEAD_IMAGE_SIZE) -> np.ndarray:
    """A dark (height, width, 3) uint8 picture for the panel before the first one arrives."""
    width, height = size
    return np.full((height, width, 3), 24, np.uint8)


class HeadView:
    """Pictures from one of the model's cameras, posed from snapshots (one thread, see module).

    Args:
        camera: The camera's name ("head": the D435i in the G1's head, sim/head_camera.py).
        size: (width, height) of the pictures [px].

    Attributes:
        source_model: The loop's model the renderer was made for (compared by identity: a new
            simulation with another model, a scene or base-mode switch, gets a new renderer).
        note: Why there is no picture ("" while pictures come).
        frames: Pictures rendered.
        render_ms: The latest pictures' render times [ms] (at most 1000).
    """

    def __init__(self, camera: str = HEAD_CAMERA, size: tuple[int, int] = HEAD_IMAGE_SIZE):
        self.camera = camera
        self.size = size
        self.source_model: mujoco.MjModel | None = None
        self._renderer: CameraRenderer | None = None
        self.note = ""
        self.frames = 0
        self.render_ms: list[float] = []

    def render(self, model: mujoco.MjModel, snapshot: Snapshot) -> np.ndarray | None:
        """(height, width, 3) uint8 picture of `snapshot` as `model`'s camera sees it, or None:
        rendering is unavailable (see `note`) or the snapshot is of another model (a switch in
        progress: the next snapshot fits)."""
        if model is not self.source_model:
            self._rebuild(model)
        renderer = self._renderer
        if renderer is None or snapshot.qpos.shape != (renderer.model.nq,):
            return None
        start = time.perf_counter()
        try:
            image = renderer.render(snapshot.qpos)
        except Exception as exc:  # noqa: BLE001 - a failing GL must not end the console
            log.warning("head camera failed: %s", exc)
            self.note = f"the head camera stopped: {type(exc).__name__}: {exc}"
            self.close()
            return None
        self.render_ms.append(1e3 * (time.perf_counter() - start))
        del self.render_ms[:-1000]
        self.frames += 1
        return image

    def _rebuild(self, model: mujoco.MjModel) -> None:
        self.close()
        self.source_model = model
        try:
            self._renderer = CameraRenderer(model, camera=self.camera, size=self.size)
        except SimError as exc:
            self.note = f"no head camera picture: {exc}"
            log.info("head camera unavailable: %s", exc)
            return
        self.note = ""

    def close(self) -> None:
        """Free the renderer (on the thread that made it)."""
        renderer, self._renderer = self._renderer, None
        if renderer is not None:
            try:
                renderer.close()
            except Exception:  # noqa: BLE001 - freeing a context that already failed
                log.debug("closing the head camera's renderer failed", exc_info=True)
