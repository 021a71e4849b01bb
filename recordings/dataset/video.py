"""Render an episode after the fact: the G1 posed from each recorded tick (pelvis pose and joint
angles), drawn by MuJoCo's offscreen renderer, encoded to MP4 with PyAV.

Rendering runs in a child process (`python -m recordings.dataset.video ...`), because MuJoCo
picks its GL backend once per process from MUJOCO_GL: the parent tries EGL, then OSMesa (or only
the backend MUJOCO_GL names). The video has one frame per recorded tick at the policy rate, each
shown at its tick's true time (pts = ticks since the episode's first tick, time base 1/fps), the
same timestamps the data frames carry: where the recording lacks ticks the video has a gap too,
so LeRobot's decoder still finds every frame at its row's timestamp. PyAV is needed only here
(`pip install av`), never for recording.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from recordings.errors import RecordingError

__all__ = ["render_episode_video"]


def render_episode_video(episode: Path, out: Path, *, width: int, height: int, fps: int,
                         vcodec: str = "libsvtav1", progress: bool = True) -> dict:
    """Render `episode` to the MP4 `out`.

    Returns:
        {"frames", "duration_s" (last frame's time + one period [s]), "info" (LeRobot's video.*
        keys), "stats" (per channel, (3, 1, 1), in [0, 1])}.

    Raises:
        RecordingError: No GL backend could render, or PyAV is missing.
    """
    backends = [os.environ["MUJOCO_GL"]] if os.environ.get("MUJOCO_GL") else ["egl", "osmesa"]
    out.parent.mkdir(parents=True, exist_ok=True)
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        result_path = Path(tmp) / "result.json"
        for backend in backends:
            env = {**os.environ, "MUJOCO_GL": backend, "SVT_LOG": "1",
                   "PYTHONPATH": os.pathsep.join(filter(None, [
                       str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH")]))}
            if backend == "osmesa":
                env.setdefault("PYOPENGL_PLATFORM", "osmesa")
            command = [sys.executable, "-m", "recordings.dataset.video", str(episode), str(out),
                       "--width", str(width), "--height", str(height), "--fps", str(fps),
                       "--vcodec", vcodec, "--result", str(result_path)]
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


def _render(args: argparse.Namespace) -> None:
    from fractions import Fraction

    import av
    import mujoco
    from tqdm import tqdm

    from recordings.reader import EpisodeReader
    from sim.model import FREE_JOINT, G1ModelCfg
    from sim.simulation import G1Sim

    reader = EpisodeReader(args.episode)
    sim = G1Sim(G1ModelCfg(base_mode="free"))
    model, data = sim.model, sim.data
    free = model.joint(FREE_JOINT).qposadr[0]
    renderer = mujoco.Renderer(model, args.height, args.width)
    camera = mujoco.MjvCamera()
    camera.distance, camera.azimuth, camera.elevation = 2.8, 150.0, -15.0
    tmp = args.out.with_name(args.out.name + ".tmp.mp4")
    container = av.open(str(tmp), "w", format="mp4")
    stream = container.add_stream(args.vcodec, rate=args.fps, options={"g": "2", "crf": "30"})
    stream.width, stream.height, stream.pix_fmt = args.width, args.height, "yuv420p"
    hist = np.zeros((3, 256), np.int64)
    frames = 0
    first_tick = last_tick = None
    bar = tqdm(total=reader.num_ticks, unit="frame", desc=f"render {reader.id}",
               disable=args.quiet, file=sys.stderr)
    try:
        for a in reader.iter_arrays(["tick", "q", "link_positions", "link_quats"]):
            for k in range(len(a["q"])):
                first_tick = int(a["tick"][k]) if first_tick is None else first_tick
                last_tick = int(a["tick"][k])
                # The pelvis is the free joint's body: its pose is the free joint's qpos.
                data.qpos[free:free + 3] = a["link_positions"][k, 0]
                data.qpos[free + 3:free + 7] = a["link_quats"][k, 0]
                data.qpos[sim.qpos_address] = a["q"][k]
                mujoco.mj_forward(model, data)
                camera.lookat[:] = data.qpos[free:free + 3]
                renderer.update_scene(data, camera)
                image = renderer.render()
                for c in range(3):
                    hist[c] += np.bincount(image[::4, ::4, c].reshape(-1), minlength=256)
                frame = av.VideoFrame.from_ndarray(image, format="rgb24")
                frame.pts, frame.time_base = last_tick - first_tick, Fraction(1, args.fps)
                for packet in stream.encode(frame):
                    container.mux(packet)
                frames += 1
                bar.update(1)
        for packet in stream.encode():
            container.mux(packet)
    finally:
        container.close()
        renderer.close()
        bar.close()
    with av.open(str(tmp)) as probe:
        video = probe.streams.video[0]
        info = {"video.height": video.height, "video.width": video.width,
                "video.codec": video.codec.canonical_name, "video.pix_fmt": video.pix_fmt,
                "video.is_depth_map": False, "video.fps": int(video.base_rate),
                "video.channels": 3, "has_audio": False}
    os.replace(tmp, args.out)
    duration = 0.0 if first_tick is None else (last_tick - first_tick + 1) / args.fps
    result = {"frames": frames, "duration_s": duration, "info": info,
              "stats": _channel_stats(hist, frames)}
    args.result.write_text(json.dumps(result))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m recordings.dataset.video",
                                description="render one episode to MP4 (used by the exporter)")
    p.add_argument("episode", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--fps", type=int, default=50)
    p.add_argument("--vcodec", default="libsvtav1")
    p.add_argument("--result", type=Path, required=True)
    p.add_argument("--quiet", action="store_true")
    _render(p.parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
