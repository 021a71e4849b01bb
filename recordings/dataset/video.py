"""Render an episode after the fact: the G1 posed from each recorded tick (pelvis pose and joint
angles) with the task scene's objects where they were (their recorded state), drawn by MuJoCo's
offscreen renderer, encoded to MP4 with PyAV; one video per view: `observation.images.render`
(a third-person camera following the pelvis) and `observation.images.head` (the head camera,
`sim.head_camera`: the D435i's mount on the torso, 42° vertical field of view, 256 × 144).

Rendering runs in a child process (`python -m recordings.dataset.video ...`), because MuJoCo
picks its GL backend once per process from MUJOCO_GL: the parent tries EGL, then OSMesa (or only
the backend MUJOCO_GL names). The child poses the model once per tick and renders every view
from that pose. Each video has one frame per recorded tick at the policy rate, each shown at its
tick's true time (pts = ticks since the episode's first tick, time base 1/fps), the same
timestamps the data frames carry: where the recording lacks ticks the video has a gap too, so
LeRobot's decoder still finds every frame at its row's timestamp. PyAV is needed only here
(`pip install av`), never for recording, and nothing here runs in the loop.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np

from recordings.dataset.lerobot_layout import HEAD_VIDEO_KEY, VIDEO_KEY
from recordings.errors import RecordingError

__all__ = ["render_episode_videos"]

_VIEWS = {VIDEO_KEY: "--render", HEAD_VIDEO_KEY: "--head"}


def render_episode_videos(episode: Path, outs: dict[str, Path], *, size: tuple[int, int],
                          fps: int, vcodec: str = "libsvtav1", progress: bool = True
                          ) -> dict[str, dict]:
    """Render `episode` to one MP4 per view.

    Args:
        episode: The episode's folder.
        outs: {video key: MP4 path}, keys `VIDEO_KEY` (third person, `size`) and/or
            `HEAD_VIDEO_KEY` (head camera, `sim.head_camera.HEAD_IMAGE_SIZE`).
        size: (width, height) of the third-person video [px].
        fps: The policy rate [Hz].
        vcodec: The encoder.
        progress: A bar on stderr.

    Returns:
        Per key: {"frames", "duration_s" (last frame's time + one period [s]), "info"
        (LeRobot's video.* keys), "stats" (per channel, (3, 1, 1), in [0, 1])}.

    Raises:
        RecordingError: No GL backend could render, or PyAV is missing.
    """
    unknown = set(outs) - set(_VIEWS)
    if unknown:
        raise RecordingError(f"no such video view {sorted(unknown)} (known: {list(_VIEWS)})")
    backends = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else ["egl", "osmesa"]
    for out in outs.values():
        out.parent.mkdir(parents=True, exist_ok=True)
    width, height = size
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        result_path = Path(tmp) / "result.json"
        for backend in backends:
            env = {**os.environ, "MUJOCO_GL": backend, "SVT_LOG": "1",
                   "PYTHONPATH": os.pathsep.join(filter(None, [
                       str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH")]))}
            if backend == "osmesa":
                env.setdefault("PYOPENGL_PLATFORM", "osmesa")
            command = [sys.executable, "-m", "recordings.dataset.video", str(episode),
                       "--width", str(width), "--height", str(height), "--fps", str(fps),
                       "--vcodec", vcodec, "--result", str(result_path)]
            for key, out in outs.items():
                command += [_VIEWS[key], str(out)]
            if not progress:
                command.append("--quiet")
            run = subprocess.run(command, env=env, stderr=subprocess.PIPE, text=True)
            if run.returncode == 0:
                return json.loads(result_path.read_text())
            failures.append(f"{backend}: {run.stderr.strip().splitlines()[-1:]}")
    raise RecordingError("video rendering failed with every GL backend (" + "; ".join(failures)
                         + "); set MUJOCO_GL, and install PyAV (`pip install av`)")


def _channel_stats(hist: np.ndarray, frames: int) -> dict:
    """LeRobot's image stats from per-channel 256-bin histograms: (3, 1, 1) in [0, 1]."""
    values = np.arange(256) / 255.0
    count = hist.sum(axis=1)
    mean = (hist * values).sum(axis=1) / count
    std = np.sqrt(np.maximum((hist * values**2).sum(axis=1) / count - mean**2, 0.0))
    present = hist > 0
    stats = {"min": values[present.argmax(axis=1)],
             "max": values[255 - present[:, ::-1].argmax(axis=1)], "mean": mean, "std": std}
    cumulative = np.cumsum(hist, axis=1)
    for q in (0.01, 0.10, 0.50, 0.90, 0.99):
        index = np.array([np.searchsorted(c, q * c[-1]) for c in cumulative])
        stats[f"q{round(q * 100):02d}"] = values[np.minimum(index, 255)]
    out = {k: v.reshape(3, 1, 1).tolist() for k, v in stats.items()}
    out["count"] = [frames]
    return out


class _Encoder:
    """One view's MP4: frames in at their ticks, LeRobot's info and image stats out."""

    def __init__(self, path: Path, width: int, height: int, fps: int, vcodec: str):
        import av

        self.path, self.fps = path, fps
        self.tmp = path.with_name(path.name + ".tmp.mp4")
        self.container = av.open(str(self.tmp), "w", format="mp4")
        # Any: PyAV types add_stream's result as any stream kind; this one is video.
        self.stream = cast(Any, self.container.add_stream(vcodec, rate=fps,
                                                          options={"g": "2", "crf": "30"}))
        self.stream.width, self.stream.height, self.stream.pix_fmt = width, height, "yuv420p"
        self.hist = np.zeros((3, 256), np.int64)
        self.frames = 0
        self.open = True

    def add(self, image: np.ndarray, pts: int) -> None:
        """Encode `image` (H, W, 3) uint8 at `pts` ticks after the first."""
        from fractions import Fraction

        import av

        for c in range(3):
            self.hist[c] += np.bincount(image[::4, ::4, c].reshape(-1), minlength=256)
        frame = av.VideoFrame.from_ndarray(image, format="rgb24")
        frame.pts, frame.time_base = pts, Fraction(1, self.fps)
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.frames += 1

    def finish(self, duration_s: float) -> dict:
        """Flush, close and move the MP4 into place; the view's result (see
        `render_episode_videos`)."""
        import av

        for packet in self.stream.encode():
            self.container.mux(packet)
        self.close()
        with av.open(str(self.tmp)) as probe:
            video = probe.streams.video[0]
            info = {"video.height": video.height, "video.width": video.width,
                    "video.codec": video.codec.canonical_name, "video.pix_fmt": video.pix_fmt,
                    "video.is_depth_map": False, "video.fps": int(video.base_rate),
                    "video.channels": 3, "has_audio": False}
        os.replace(self.tmp, self.path)
        return {"frames": self.frames, "duration_s": duration_s, "info": info,
                "stats": _channel_stats(self.hist, self.frames)}

    def close(self) -> None:
        if self.open:
            self.open = False
            self.container.close()


def _render(args: argparse.Namespace) -> None:
    import mujoco
    from tqdm import tqdm

    from recordings.reader import EpisodeReader
    from sim.head_camera import HEAD_CAMERA, HEAD_IMAGE_SIZE, CameraRenderer
    from sim.model import FREE_JOINT, G1ModelCfg
    from sim.simulation import G1Sim

    reader = EpisodeReader(args.episode)
    # The episode's scene: its objects are drawn, posed from their recorded state.
    sim = G1Sim(G1ModelCfg(base_mode="free", scene=reader.scene))
    model, data = sim.model, sim.data
    free = model.joint(FREE_JOINT).qposadr[0]
    objects = bool(sim.scene.objects)
    views: list[tuple[str, _Encoder, Callable[[], np.ndarray]]] = []
    closers = []
    try:
        if args.render is not None:
            renderer = mujoco.Renderer(model, args.height, args.width)
            closers.append(renderer.close)
            # No shadows or reflections: under software OpenGL the shadow pass is ~80 % of a
            # picture's time (sim/head_camera.py), and a dataset's video does not need it.
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            camera = mujoco.MjvCamera()
            camera.distance, camera.azimuth, camera.elevation = 2.8, 150.0, -15.0

            def third_person() -> np.ndarray:
                camera.lookat[:] = data.qpos[free:free + 3]
                renderer.update_scene(data, camera)
                return renderer.render()

            views.append((VIDEO_KEY, _Encoder(args.render, args.width, args.height, args.fps,
                                              args.vcodec), third_person))
        if args.head is not None:
            head = CameraRenderer(model, HEAD_CAMERA, HEAD_IMAGE_SIZE)
            closers.append(head.close)
            views.append((HEAD_VIDEO_KEY, _Encoder(args.head, *HEAD_IMAGE_SIZE, args.fps,
                                                   args.vcodec), lambda: head.render(data.qpos)))
        columns = ["tick", "q", "link_positions", "link_quats", *(["objects"] if objects else [])]
        first_tick = last_tick = None
        with tqdm(total=reader.num_ticks, unit="frame", desc=f"render {reader.id}",
                  disable=args.quiet, file=sys.stderr) as bar:
            for a in reader.iter_arrays(columns):
                for k in range(len(a["q"])):
                    first_tick = int(a["tick"][k]) if first_tick is None else first_tick
                    last_tick = int(a["tick"][k])
                    # The pelvis is the free joint's body: its pose is the free joint's qpos.
                    data.qpos[free:free + 3] = a["link_positions"][k, 0]
                    data.qpos[free + 3:free + 7] = a["link_quats"][k, 0]
                    data.qpos[sim.qpos_address] = a["q"][k]
                    if objects:
                        sim.scene.set_object_state(data, a["objects"][k])
                    mujoco.mj_forward(model, data)
                    for _, encoder, render in views:
                        encoder.add(render(), last_tick - first_tick)
                    bar.update(1)
        duration = 0.0 if first_tick is None else (last_tick - first_tick + 1) / args.fps
        result = {key: encoder.finish(duration) for key, encoder, _ in views}
    finally:
        for _, encoder, _ in views:
            encoder.close()  # an error mid-way: the temporary MP4 is left, never moved in
        for close in closers:
            close()
    args.result.write_text(json.dumps(result))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m recordings.dataset.video",
                                description="render one episode to MP4s (used by the exporter)")
    p.add_argument("episode", type=Path)
    p.add_argument("--render", type=Path, help="the third-person video's MP4")
    p.add_argument("--head", type=Path, help="the head camera video's MP4")
    p.add_argument("--width", type=int, default=320, help="third-person width [px]")
    p.add_argument("--height", type=int, default=240, help="third-person height [px]")
    p.add_argument("--fps", type=int, default=50)
    p.add_argument("--vcodec", default="libsvtav1")
    p.add_argument("--result", type=Path, required=True)
    p.add_argument("--quiet", action="store_true")
    _render(p.parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
