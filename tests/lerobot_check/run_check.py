"""`make lerobot-check`: the project's exports checked by LeRobot 0.6.1 itself.

Runs in the project's venv (Python 3.11): records episodes with the project's own recorder (two
from the real lock-step loop through `recordings.attach` in the `box` task scene, the synthetic
operator driving it, with a tuning change in the second; one from synthetic ticks with ticks
missing, as the recorder leaves when the disk falls behind, with a synthetic box state), exports
three datasets with the project's exporter
(state only with the model's joint names; the same with LeRobot's G1 names; the gappy episode
with video), and writes reference arrays computed from the project's episode reader (raw tick
columns, combined here with plain numpy, not with the exporter's code) to .npz files. Then it
runs `lerobot_side.py` with the LeRobot venv's Python (3.12, its own torch), which loads the
datasets with LeRobot's code and compares. The two environments talk only through files.

Prints one JSON summary on stdout; exits 1 when any check fails (or a step raises).

    .venv/bin/python tests/lerobot_check/run_check.py --lerobot-python .venv-lerobot/bin/python
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from recordings import EpisodeReader, ExportCfg, Recorder, attach, export_lerobot  # noqa: E402
from recordings.synthetic_ticks import synthetic_tick  # noqa: E402

FPS = 50
STAGES = ("ingest_wait", "mapping", "observation", "policy", "pd_apply")
COLUMNS = ["tick", "frame_seq", "q", "qd", "link_positions", "link_quats",
           "pelvis_linear_velocity", "pelvis_angular_velocity", "action", "target_velocity",
           "target_positions", "target_quats", *(f"stage_ms.{s}" for s in STAGES), "objects",
           "scene_success", "scene_count"]
SCENE = "box"  # every episode in it: a dataset holds one scene


def record_loop_episodes(root: Path) -> list[str]:
    """Two episodes of the real lock-step loop (synthetic operator, IK policy), the second with
    η changed halfway through."""
    from server.io.ingest import FrameStore
    from server.loop import commands as cmd
    from server.loop.teleop_loop import LoopCfg, TeleopLoop
    from server.operators.streams import SyntheticStream
    from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

    cfg = LoopCfg(realtime=False, source="synthetic", scene=SCENE)
    stream = SyntheticStream(SyntheticOperator(HumanBody(), MotionCfg(motion="reciprocate")),
                             source="synthetic", rate_hz=120.0)
    loop = TeleopLoop(cfg, FrameStore(stale_after_s=cfg.safety.stale_after_s), stream=stream)
    ids = []
    with Recorder(root) as recorder:
        attach(loop, recorder)
        loop.run_lockstep(2.0)  # the loop calibrates 1 s after the first frame
        for task, seconds, retune in (("reciprocate the right hand", 4.0, False),
                                      ("reciprocate, then lower eta", 3.0, True)):
            started = loop.submit(cmd.Recording("start", task=task))
            if retune:
                loop.run_lockstep(seconds / 2)
                loop.submit(cmd.SetTuning(eta=0.6))
                loop.run_lockstep(seconds / 2)
            else:
                loop.run_lockstep(seconds)
            loop.submit(cmd.Recording("stop"))
            loop.run_lockstep(0.04)
            ids.append(started.result(0)["episode"])
    return ids


def record_gappy_episode(root: Path, joint_names: list[str]) -> str:
    """Synthetic ticks with two gaps (ticks 10-14 and 21 missing), the pelvis walking sideways
    so the video changes from frame to frame, the box sliding across the table (succeeded from
    tick 20). Short: rendering costs ~0.5-1 s a frame on 2 CPU
    cores."""
    from sim.scenes import BOX_REST, SceneStatus

    meta = {"joint_names": joint_names, "policy_hz": float(FPS), "policy": "synthetic",
            "base_mode": "free", "timestep": 0.001, "source": "synthetic", "scene": SCENE,
            "scene_objects": ["box"]}
    with Recorder(root) as recorder:
        episode = recorder.start("synthetic, with ticks missing", None, meta)
        for k in range(30):
            if 10 <= k < 15 or k == 21:
                continue
            tick = synthetic_tick(k, calibrated_after=5)
            links, quats = tick.link_positions.copy(), tick.link_quats.copy()
            links[0] = [0.0, 0.04 * k, 0.78]
            quats[0] = [1.0, 0.0, 0.0, 0.0]
            box = np.array([[BOX_REST[0], 0.01 * k, BOX_REST[2], 1, 0, 0, 0, 0, 0.5, 0, 0, 0,
                             0]])  # sliding across the table at 0.5 m/s
            recorder.on_tick(dataclasses.replace(
                tick, q=0.3 * np.sin(0.1 * k + np.arange(29)), link_positions=links,
                link_quats=quats, objects=box,
                scene=SceneStatus(SCENE, success=k >= 20, count=int(k >= 20))))
        recorder.stop()
    return episode


def _rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors of unit quaternions (w, x, y, z), written out here on purpose."""
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    return np.where(s > 1e-12, q[..., 1:] / np.maximum(s, 1e-300) * angle, 0.0)


def _quat_mul_conj(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ⊗ conj(b) for (..., 4) arrays."""
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b * [1, -1, -1, -1], -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def reference(episodes: list[EpisodeReader]) -> dict[str, np.ndarray]:
    """What every exported frame must hold, from the reader's raw columns (model naming)."""
    parts: dict[str, list] = {}
    for reader in episodes:
        a = reader.arrays(COLUMNS)
        n = len(a["tick"])
        valid = ~np.isnan(a["target_positions"]).any(axis=(1, 2))
        pose = np.where(valid[:, None, None],
                        np.concatenate([a["target_positions"], a["target_quats"]], axis=2),
                        np.concatenate([a["link_positions"], a["link_quats"]], axis=2))
        velocity = np.zeros((n, 6, 6))
        for k in range(1, n):
            if valid[k] != valid[k - 1]:
                continue
            dt = (a["tick"][k] - a["tick"][k - 1]) / FPS
            velocity[k, :, :3] = (pose[k, :, :3] - pose[k - 1, :, :3]) / dt
            velocity[k, :, 3:] = _rotvec(_quat_mul_conj(pose[k, :, 3:], pose[k - 1, :, 3:])) / dt
        missing = np.diff(a["tick"], prepend=a["tick"][0] - 1) - 1
        frame = {
            "observation.state": np.concatenate(
                [a["q"], a["qd"], a["link_positions"][:, 0], a["link_quats"][:, 0],
                 a["pelvis_linear_velocity"], a["pelvis_angular_velocity"]], axis=1),
            "observation.environment_state": np.concatenate(
                [pose.reshape(n, -1), velocity.reshape(n, -1)], axis=1),
            "action": a["action"],
            "complementary_info.target_velocity": a["target_velocity"],
            "complementary_info.latency_ms": np.nan_to_num(
                np.stack([a[f"stage_ms.{s}"] for s in STAGES], axis=1)),
            "complementary_info.flags": np.stack([valid, a["frame_seq"] >= 0, missing], axis=1),
            "observation.objects_state": a["objects"].reshape(n, -1),
            "complementary_info.scene": np.stack([a["scene_success"], a["scene_count"]], axis=1),
            "timestamp": (a["tick"] - a["tick"][0]) / FPS,
            "model.q": a["q"], "model.qd": a["qd"],
        }
        for key, value in frame.items():
            parts.setdefault(key, []).append(value)
    return {k: np.concatenate(v).astype(np.float32) for k, v in parts.items()}


VIDEOS = {"observation.images.render": "video", "observation.images.head": "head_video"}


def video_reference(dataset: Path) -> dict[str, np.ndarray]:
    """The dataset's videos (third person, head camera) decoded with PyAV in this venv: frames
    (uint8) and their times, as "video"/"video_times" and "head_video"/"head_video_times"."""
    import av

    out = {}
    for key, name in VIDEOS.items():
        (path,) = sorted((dataset / "videos" / key).rglob("*.mp4"))
        with av.open(str(path)) as container:
            decoded = list(container.decode(container.streams.video[0]))
        out[name] = np.stack([f.to_ndarray(format="rgb24") for f in decoded])
        out[f"{name}_times"] = np.array([float(f.time) for f in decoded])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--lerobot-python", required=True, help="the LeRobot venv's python")
    p.add_argument("--work", type=Path, help="working folder (default: a temporary one, removed)")
    p.add_argument("--train-steps", type=int, default=20)
    args = p.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="lerobot-check-"))
    work.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    try:
        root = work / "data"
        shutil.rmtree(root, ignore_errors=True)
        loop_ids = record_loop_episodes(root)
        first = EpisodeReader(root / "episodes" / loop_ids[0])
        gappy = record_gappy_episode(root, first.joint_names)
        seconds["record"] = time.perf_counter() - t0
        ids = [*loop_ids, gappy]
        readers = [EpisodeReader(root / "episodes" / e) for e in ids]
        plans = {
            "state": (ids, {}),
            "g1": (loop_ids[:1], {"joint_naming": "lerobot_g1"}),
            "video": ([gappy], {"video": True, "video_size": (96, 72)}),
        }
        datasets = {}
        for name, (episodes, options) in plans.items():
            t = time.perf_counter()
            out = work / f"dataset-{name}"
            export_lerobot(ExportCfg(out=out, root=root, episodes=episodes, overwrite=True,
                                     **options), progress=False)
            seconds[f"export_{name}"] = time.perf_counter() - t
            chosen = [r for r in readers if r.id in episodes]
            arrays = reference(chosen)
            if options.get("video"):
                arrays |= video_reference(out)
            np.savez(work / f"reference-{name}.npz", **arrays)
            bounds = np.cumsum([0] + [r.num_ticks for r in chosen]).tolist()
            datasets[name] = {
                "root": str(out), "repo_id": f"local/extremcontrol-{name}",
                "reference": str(work / f"reference-{name}.npz"),
                "episodes": [[bounds[i], bounds[i + 1]] for i in range(len(chosen))],
                "episode_ids": [r.id for r in chosen],
                "model_joint_names": first.joint_names, "options": {
                    k: v for k, v in options.items() if k != "video_size"}}
        plan = work / "plan.json"
        plan.write_text(json.dumps({"fps": FPS, "datasets": datasets,
                                    "train_steps": args.train_steps}, indent=1))
        t = time.perf_counter()
        run = subprocess.run([args.lerobot_python, str(Path(__file__).with_name(
            "lerobot_side.py")), str(plan)], stdout=subprocess.PIPE, text=True)
        seconds["lerobot_side"] = time.perf_counter() - t
        try:
            result = json.loads(run.stdout)
        except ValueError:
            result = {"ok": False, "error": f"lerobot_side.py exited {run.returncode} without "
                                            f"a summary: {run.stdout[-2000:]}"}
        ok = run.returncode == 0 and result.get("ok", False)
    except Exception as exc:  # noqa: BLE001 - one summary, whatever failed
        result, ok = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}, False
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    seconds["total"] = time.perf_counter() - t0
    print(json.dumps({**result, "ok": ok, "seconds": seconds}, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
