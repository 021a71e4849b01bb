"""The picture of the calibration pose the calibration panel shows.

The G1 rendered once in its "calibration" keyframe by MuJoCo's offscreen renderer. MUJOCO_GL is
read when mujoco is imported, so when the process's back-end cannot render (no EGL, a display
back-end without a display), the other headless back-ends are tried in a child process; when none
works, a stick figure is drawn from the keyframe's kinematics with matplotlib.

`python -m console.picture OUT.png` is that child: it renders with its own MUJOCO_GL.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from server.app.scheduling import normal_priority
from sim.errors import SimError
from sim.render import render_keyframe

SIZE = (360, 440)  # width, height [px]
BACKENDS = ("egl", "osmesa")


def calibration_pose_image(model: mujoco.MjModel, child_timeout_s: float = 60.0
                           ) -> tuple[np.ndarray, str]:
    """(RGB image, how it was made: "egl", "osmesa", ..., or "drawn")."""
    own = os.environ.get("MUJOCO_GL", "glfw").lower()
    try:
        return _render(model), own
    except SimError:
        pass
    for backend in BACKENDS:
        if backend == own:
            continue
        image = _render_in_child(backend, child_timeout_s)
        if image is not None:
            return image, backend
    return drawn_figure(model), "drawn"


def _render(model: mujoco.MjModel) -> np.ndarray:
    width, height = SIZE
    width = min(width, model.vis.global_.offwidth)
    height = min(height, model.vis.global_.offheight)
    return render_keyframe(model, "calibration", width=width, height=height)


def _render_in_child(backend: str, timeout_s: float) -> np.ndarray | None:
    from PIL import Image

    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "pose.png"
        env = {**os.environ, "MUJOCO_GL": backend}
        if backend == "osmesa":
            env.setdefault("PYOPENGL_PLATFORM", "osmesa")
        try:
            with normal_priority():  # the render child must not run at real-time priority
                subprocess.run([sys.executable, "-m", "console.picture", str(out)], env=env,
                               timeout=timeout_s, check=True, capture_output=True)
            return np.asarray(Image.open(out).convert("RGB"))
        except (subprocess.SubprocessError, OSError):
            return None


def drawn_figure(model: mujoco.MjModel) -> np.ndarray:
    """A stick figure of the bodies in the calibration keyframe (side and front views)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("calibration").id)
    mujoco.mj_kinematics(model, data)
    width, height = SIZE
    figure = Figure(figsize=(width / 100, height / 100), dpi=100, facecolor="white")
    for i, (axis_index, title) in enumerate(((0, "side"), (1, "front"))):
        ax = figure.add_subplot(1, 2, i + 1)
        for body in range(1, model.nbody):
            parent = model.body_parentid[body]
            if parent == 0 or model.body_mocapid[body] >= 0:
                continue
            a, b = data.xpos[parent], data.xpos[body]
            ax.plot([a[axis_index], b[axis_index]], [a[2], b[2]], "-o", color="#336",
                    markersize=2, linewidth=2)
        ax.axhline(0.0, color="#999", linewidth=1)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    figure.tight_layout()
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def _main(argv: list[str]) -> int:
    from PIL import Image

    from sim.model import G1ModelCfg, build_g1_model

    image = _render(build_g1_model(G1ModelCfg(base_mode="free")))
    Image.fromarray(image).save(argv[0])
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
