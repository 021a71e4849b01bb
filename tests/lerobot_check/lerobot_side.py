"""The LeRobot side of `make lerobot-check`: runs in .venv-lerobot (Python >= 3.12, LeRobot
0.6.1 and its own torch) and imports nothing of the project.

Reads the plan run_check.py wrote (dataset folders, reference .npz files from the project's
episode reader) and checks, with LeRobot's own code:

* load: `LeRobotDataset(repo_id, root=DIR)`, frame and episode counts, every feature's shape
  as declared (LeRobot's [1]-shaped index columns come out as scalars, by its convention);
* values: every frame's features equal the reference exactly (float32), timestamps included;
* G1 naming: the names are LeRobot's own G1 motors (`G1_29_JointIndex`) and the values are
  the model's joints taken to that order by name;
* delta_timestamps: windows inside an episode equal the reference shifted, at the ends they are
  padded (`<key>_is_pad`) with the end frame repeated;
* DataLoader with 2 workers: every frame exactly once over an epoch, values intact;
* video: each frame of both videos (third person, head camera) decoded at its row's (true)
  timestamp, with LeRobot's default backend and with pyav, equal to the frames PyAV decodes in
  the project's venv;
* ACT: `make_policy(ACTConfig(...), ds_meta=...)` from the metadata with no renaming (the
  operator's command is the environment state), and `train_steps` CPU training steps with
  LeRobot's pre-processor: finite loss that falls.

Prints one JSON object; exit status 1 when a check failed.
"""

from __future__ import annotations

import json
import logging
import sys
import time
import traceback
from pathlib import Path

import numpy as np
import torch

VECTOR_KEYS = ("observation.state", "observation.environment_state", "action",
               "complementary_info.target_velocity", "complementary_info.latency_ms",
               "complementary_info.flags", "observation.objects_state",
               "complementary_info.scene")
INDEX_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


class CheckFailed(AssertionError):
    pass


def require(condition: bool, message: str) -> None:
    if not condition:
        raise CheckFailed(message)


def column(ds, key: str) -> np.ndarray:
    """A whole column of the loaded dataset, as LeRobot's HF dataset serves it."""
    return torch.stack(list(ds.hf_dataset[key])).numpy()


def expected_arrays(ds, ref, plan) -> dict[str, np.ndarray]:
    """The reference in the dataset's own naming (G1: reordered by name, state = q)."""
    if plan["options"].get("joint_naming") != "lerobot_g1":
        return {k: ref[k] for k in (*VECTOR_KEYS, "timestamp")}
    from lerobot.robots.unitree_g1.g1_utils import G1_29_JointIndex

    motors = [m.name for m in G1_29_JointIndex]
    model = plan["model_joint_names"]

    def camel(name: str) -> str:
        return "k" + "".join(p.capitalize() for p in name.removesuffix("_joint").split("_"))

    by_motor = {camel(n): i for i, n in enumerate(model)}
    require(set(by_motor) == set(motors), f"model joints do not map onto LeRobot's G1 motors: "
                                          f"{sorted(set(motors) ^ set(by_motor))}")
    order = [by_motor[m] for m in motors]
    names = ds.meta.features["observation.state"]["names"]
    require(names == [f"{m}.q" for m in motors], f"state names {names[:3]}... are not "
                                                  "LeRobot's G1 `<motor>.q`")
    require(ds.meta.features["action"]["names"] == [f"{m}.q" for m in motors],
            "action names are not LeRobot's G1 `<motor>.q`")
    out = {k: ref[k] for k in ("observation.environment_state", "complementary_info.latency_ms",
                               "complementary_info.flags", "observation.objects_state",
                               "complementary_info.scene", "timestamp")}
    out["observation.state"] = ref["model.q"][:, order]
    out["action"] = ref["action"][:, order]
    out["complementary_info.target_velocity"] = ref["complementary_info.target_velocity"][:, order]
    out["complementary_info.joint_velocity"] = ref["model.qd"][:, order]
    return out


def check_load_and_values(ds, ref, plan) -> dict:
    bounds = plan["episodes"]
    frames = bounds[-1][1]
    require(len(ds) == frames, f"{len(ds)} frames loaded, {frames} recorded")
    require(ds.meta.total_episodes == len(bounds), "episode count differs")
    declared = {k: tuple(ft["shape"]) for k, ft in ds.meta.features.items()
                if ft["dtype"] != "video"}
    for i in (0, frames // 2, frames - 1):
        item = ds[i]
        for key, shape in declared.items():
            want = () if key in INDEX_KEYS else shape
            require(tuple(item[key].shape) == want,
                    f"{key}: shape {tuple(item[key].shape)}, declared {shape}")
    want = expected_arrays(ds, ref, plan)
    for key, value in want.items():
        got = column(ds, key)
        if key == "timestamp":
            require(np.array_equal(got, value.astype(np.float32)), "timestamps differ")
            continue
        require(got.shape == value.shape, f"{key}: {got.shape} loaded, {value.shape} recorded")
        if key == "observation.environment_state":
            # The 36 velocities are derived by two implementations (the export's and this
            # check's, written apart on purpose) whose float64 rounding differs; a near-identity
            # relative rotation can then round to a neighbouring float32. Equal to 1e-5 m/s or
            # rad/s is equal; the 42 pose values, copied, must match exactly.
            pose, velocity = slice(0, 42), slice(42, None)
            close = np.isclose(got[:, velocity], value[:, velocity], rtol=1e-6, atol=1e-5)
            bad = np.flatnonzero(~((got[:, pose] == value[:, pose]).all(axis=1)
                                   & close.all(axis=1)))
            require(len(bad) == 0, f"{key}: {len(bad)} frames differ from the episode reader "
                                   f"(first {bad[:3].tolist()}, largest velocity difference "
                                   f"{np.abs(got[:, velocity] - value[:, velocity]).max():.3g})")
            continue
        bad = np.flatnonzero(~(got == value).all(axis=1))
        require(len(bad) == 0, f"{key}: {len(bad)} frames differ from the episode reader "
                               f"(first {bad[:3].tolist()})")
    for e, (start, stop) in enumerate(bounds):
        episode = ds.meta.episodes[e]
        require((episode["dataset_from_index"], episode["dataset_to_index"]) == (start, stop),
                f"episode {e} range differs")
        require(episode["recording/episode_id"] == plan["episode_ids"][e], "episode ids differ")
    return {"frames": frames, "episodes": len(bounds), "keys": sorted(want)}


def check_delta_timestamps(plan, ref, fps: int) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    offsets = [-2, -1, 0, 1, 2]
    delta = {"action": [o / fps for o in offsets],
             "observation.environment_state": [o / fps for o in offsets]}
    ds = LeRobotDataset(plan["repo_id"], root=plan["root"], delta_timestamps=delta)
    checked = 0
    for start, stop in plan["episodes"]:
        for i in (start, start + 1, (start + stop) // 2, stop - 2, stop - 1):
            item = ds[i]
            for key in delta:
                pad = item[f"{key}_is_pad"].numpy()
                want_pad = np.array([not start <= i + o < stop for o in offsets])
                require(np.array_equal(pad, want_pad), f"{key}_is_pad at frame {i}: {pad}")
                rows = [min(max(i + o, start), stop - 1) for o in offsets]  # ends repeated
                got, want = item[key].numpy(), ref[key][rows]
                if key == "observation.environment_state":
                    # The velocities come from two implementations, as in the values check
                    # above: equal to 1e-5; the pose values exactly.
                    same = (np.array_equal(got[:, :42], want[:, :42])
                            and np.allclose(got[:, 42:], want[:, 42:], rtol=1e-6, atol=1e-5))
                else:
                    same = np.array_equal(got, want)
                require(same, f"{key} window at frame {i} differs")
                checked += 1
    return {"windows": checked, "offsets": offsets}


def check_dataloader(ds, ref) -> dict:
    loader = torch.utils.data.DataLoader(ds, batch_size=16, shuffle=True, num_workers=2)
    seen = []
    for batch in loader:
        index = batch["index"].numpy()
        seen.extend(index.tolist())
        require(np.array_equal(batch["action"].numpy(), ref["action"][index]),
                "a DataLoader batch holds other actions than its indices")
    require(sorted(seen) == list(range(len(ds))), "the DataLoader epoch missed or repeated frames")
    return {"workers": 2, "frames": len(seen)}


def check_video(plan, ref) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.import_utils import get_safe_default_video_backend

    videos = {"observation.images.render": "video", "observation.images.head": "head_video"}
    result = {"default_backend": get_safe_default_video_backend()}
    for backend in dict.fromkeys([result["default_backend"], "pyav"]):
        ds = LeRobotDataset(plan["repo_id"], root=plan["root"], video_backend=backend)
        result[backend] = {}
        for key, name in videos.items():
            times = ref[f"{name}_times"]
            frames = ref[name].astype(np.float32) / 255.0  # (n, H, W, 3) in [0, 1]
            require(len(ds) == len(times), f"{len(ds)} rows, {len(times)} {key} frames")
            worst = 0.0
            for i in range(len(ds)):
                item = ds[i]
                require(abs(float(item["timestamp"]) - times[i]) < 1e-4,
                        f"row {i} at {float(item['timestamp'])} s, its {key} frame at "
                        f"{times[i]} s")
                image = item[key].numpy()  # (3, H, W)
                require(image.shape == (3, *frames.shape[1:3]), f"{key} shape {image.shape}")
                worst = max(worst, float(np.abs(image.transpose(1, 2, 0) - frames[i]).max()))
            require(worst <= 1.0 / 255 + 1e-6, f"{backend}: decoded {key} differs by {worst}")
            result[backend][key] = {"frames": len(ds), "max_abs_diff": worst}
    return result


def check_act(plan, steps: int) -> dict:
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    torch.manual_seed(0)
    meta = LeRobotDatasetMetadata(plan["repo_id"], root=plan["root"])
    cfg = ACTConfig(device="cpu", chunk_size=10, n_action_steps=10, dim_model=64, n_heads=4,
                    dim_feedforward=256, n_encoder_layers=2, n_vae_encoder_layers=2,
                    optimizer_lr=1e-3)
    policy = make_policy(cfg, ds_meta=meta)  # no rename_map: the export's keys as they are
    inputs = {k: ft.type.name for k, ft in cfg.input_features.items()}
    require(cfg.env_state_feature is not None
            and inputs.get("observation.environment_state") == FeatureType.ENV.name,
            f"ACT does not take the command as its environment state: {inputs}")
    require(not any(k.startswith("complementary_info") for k in inputs),
            "complementary_info reaches the policy")
    ds = LeRobotDataset(plan["repo_id"], root=plan["root"],
                        delta_timestamps=resolve_delta_timestamps(cfg, meta))
    preprocessor, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    loader = torch.utils.data.DataLoader(ds, batch_size=16, shuffle=True, num_workers=0,
                                         drop_last=True)
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=cfg.optimizer_lr)
    policy.train()
    losses: list[float] = []
    while len(losses) < steps:
        for batch in loader:
            loss, _ = policy.forward(preprocessor(batch))
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(float(loss))
            if len(losses) == steps:
                break
    require(all(np.isfinite(losses)), f"non-finite loss: {losses}")
    first, last = float(np.mean(losses[:5])), float(np.mean(losses[-5:]))
    require(last < first, f"loss did not fall: first 5 steps {first:.3f}, last 5 {last:.3f}")
    return {"inputs": inputs, "outputs": sorted(cfg.output_features), "steps": steps,
            "loss_first5": first, "loss_last5": last, "losses": [round(v, 4) for v in losses]}


def main(argv=None) -> int:
    logging.disable(logging.WARNING)  # LeRobot's warnings (pyav fallback) stay off the JSON
    plan = json.loads(Path((argv or sys.argv[1:])[0]).read_text())
    torch.set_num_threads(2)
    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    results: dict = {"lerobot": lerobot.__version__, "torch": torch.__version__,
                     "python": sys.version.split()[0], "checks": {}}

    def run(name: str, fn, *args) -> None:
        t = time.perf_counter()
        try:
            results["checks"][name] = {"ok": True, **fn(*args)}
        except Exception as exc:  # noqa: BLE001 - every check runs and reports
            results["checks"][name] = {"ok": False, "error": f"{type(exc).__name__}: {exc}",
                                       "where": traceback.format_exc(limit=-2)}
        results["checks"][name]["seconds"] = round(time.perf_counter() - t, 2)

    for name in ("state", "g1", "video"):
        dataset = plan["datasets"][name]
        ref = dict(np.load(dataset["reference"]))
        ds = None
        try:
            ds = LeRobotDataset(dataset["repo_id"], root=dataset["root"])
        except Exception as exc:  # noqa: BLE001
            results["checks"][f"{name}.load"] = {"ok": False,
                                                 "error": f"{type(exc).__name__}: {exc}"}
            continue
        run(f"{name}.load_and_values", check_load_and_values, ds, ref, dataset)
        if name == "state":
            run("state.delta_timestamps", check_delta_timestamps, dataset, ref, plan["fps"])
            run("state.dataloader_2_workers", check_dataloader, ds, ref)
            run("state.act_training", check_act, dataset, plan["train_steps"])
        if name == "video":
            run("video.decode", check_video, dataset, ref)
    results["ok"] = all(c["ok"] for c in results["checks"].values())
    print(json.dumps(results))
    return 0 if results["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
