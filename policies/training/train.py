"""`train_student`: the whole run, expert -> DAgger -> ONNX -> stays-up check.

Each iteration plays every synthetic training motion once and each clip `clip_variants` times
(varied) in the real loop (policies/training/rollout.py) with the student of the previous iteration,
exported to ONNX and run through the deployed runtime (`StudentPolicy`), acting in a share 1 - beta
of the ticks; the expert labels every visited state; the new samples join the aggregated data set
and the MLP trains on all of it for a few epochs. The final student is written to `cfg.out` with its
metadata, checked by name in the loop (`student:PATH`), and the log and the curve go beside it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from policies.checkpoint import load_checkpoint
from policies.training.config import TrainCfg
from policies.training.dagger import Dataset, beta_of
from policies.training.evaluate import stays_up
from policies.training.export import export_student, student_layout_named, student_metadata
from policies.training.motions import MotionSource, split_clips
from policies.training.report import log_paths, plot_curve, write_log
from policies.training.rollout import (
    Episodes,
    TrainingSetup,
    expert_command_settings,
    training_setup,
)
from policies.training.student_policy import SHIPPED_STUDENT, StudentPolicy

__all__ = ["train_student"]

ROOT = Path(__file__).resolve().parents[2]
TRAINING_FORMAT = 1


def _commit() -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _init_path(init: str | None) -> Path | None:
    """The student file `init` names (TrainCfg.init), None to start from scratch."""
    if init is None:
        return None
    if init == "shipped":
        return SHIPPED_STUDENT if SHIPPED_STUDENT.exists() else None
    path = Path(init)
    if not path.exists():
        raise FileNotFoundError(f"no student to start from at {path}")
    return path


def _training_entry(cfg: TrainCfg, setup: TrainingSetup, split, iterations: int,
                    samples: int, hidden: list[int], init: Path | None) -> dict:
    """The `extremcontrol-training` metadata of the student after `iterations`."""
    return {
        "format_version": TRAINING_FORMAT,
        "expert": "loco-ik: holosoma PPO locomotion net on legs and waist, arm IK with gravity "
                  "and coupling compensation, driven by the mapped targets h ahead",
        "horizon_s": cfg.horizon_s, "expert_feedback": cfg.expert_feedback, "eta": cfg.eta,
        "omega_n": cfg.omega_n,
        "timestep_s": cfg.timestep, "policy_rate_hz": setup.policy_rate_hz,
        "feedforward_joints": list(setup.feedforward_joints),
        "gravity_compensation_joints": list(setup.gravity_joints),
        "coupling_compensation": True, "base_mode": "free",
        "data": {"synthetic_motions": list(cfg.motions), "clips": [c.name for c in split.train],
                 "clip_variants": cfg.clip_variants},
        "held_out": {"clips": [c.name for c in split.held_out],
                     "clips_missing": list(split.missing)},
        "iterations": iterations, "samples": samples, "beta_decay": cfg.beta_decay,
        "hidden": hidden, "input_clip": cfg.input_clip, "init": None if init is None else str(init),
        "observation": cfg.observation,
        "gait_command": expert_command_settings(cfg),
        "randomisation": dataclasses.asdict(cfg.randomisation),
        "fall_height_m": cfg.fall_height_m, "seed": cfg.seed, "quick": cfg.quick,
        "commit": _commit(),
    }


def train_student(cfg: TrainCfg, progress: bool = True) -> dict:
    """Run `cfg`; returns the log (also written beside `cfg.out` as JSON, with the PNG).

    The log's "checks": "loss_fell" (the last epoch's training loss below the untrained net's
    error on iteration 0's data) and "stayed_up" (every stays-up check on `eval_motions`
    passed). The held-out clips are played once too ("stays_up", "held_out_stayed_up"), as a
    measurement: they do not enter "checks".

    Raises:
        ValueError: A clip that does not read (before anything trains).
    """
    import torch

    from policies.training.fit import action_error, fit
    from policies.training.student_net import StudentMLP

    init = _init_path(cfg.init)  # a missing file fails before anything runs
    started = time.monotonic()
    deadline = started + 60.0 * cfg.minutes
    torch.set_num_threads(1)  # two shared cores: the loop is single-threaded anyway
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    split = split_clips(cfg.clip_dir, cfg.clips, cfg.held_out_clips)
    for clip in (*split.train, *split.held_out):  # a clip that does not read fails now,
        try:                                       # not after the run
            clip.operator(None)
        except ValueError as exc:
            raise ValueError(f"clip {clip.name}: {exc}") from None
    sources = [MotionSource(m, "synthetic") for m in cfg.motions] + [
        clip for clip in split.train for _ in range(cfg.clip_variants)]
    if not sources:
        raise ValueError("nothing to train on: no synthetic motions and no clips")
    setup = training_setup(cfg)
    meta = student_metadata(setup.joint_names, setup.default_pose, setup.action_scale,
                            setup.kp, setup.kd, setup.policy_rate_hz, cfg.observation)
    fresh_inputs = None  # inputs the init lacks: normalised on iteration 0's data
    if init is not None:
        net = StudentMLP.from_onnx(init)
        layout = student_layout_named(cfg.observation)
        init_layout = load_checkpoint(init, setup.joint_names).layout
        if init_layout.name != layout.name:
            net, fresh_inputs = net.on_layout(init_layout, layout)
        net.input_clip = cfg.input_clip
    else:
        net = StudentMLP(meta.observation["size"], len(setup.joint_names), cfg.hidden,
                         cfg.input_clip)
    hidden = [m.out_features for m in net.net if isinstance(m, torch.nn.Linear)][:-1]
    optimiser = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    episodes = Episodes(cfg, setup)
    data = Dataset(int(meta.observation["size"]))
    iterations: list[dict] = []
    initial_error = float("nan")
    wall_per_sim = 1.5  # wall s per simulated s, refined by every episode
    eval_sim_s = cfg.eval_s * len(cfg.eval_motions) + (
        0.0 if cfg.quick else 25.0 * len(split.held_out))  # a clip runs 6-23 s
    with contextlib.ExitStack() as stack:
        if cfg.keep_iterations:
            work = str(Path(cfg.out).with_suffix("")) + ".iterations"
            Path(work).mkdir(parents=True, exist_ok=True)
        else:
            work = stack.enter_context(tempfile.TemporaryDirectory(prefix="student-"))
        bar = tqdm(range(cfg.iterations), desc="DAgger", disable=not progress, file=sys.stderr)
        for i in bar:
            last_wall = iterations[-1]["wall_s"] if iterations else 0.0
            if i > 0 and time.monotonic() + last_wall + wall_per_sim * eval_sim_s > deadline:
                break  # the budget: the check must still fit
            it_start = time.monotonic()
            beta = beta_of(i, cfg.beta_decay)
            entry = _training_entry(cfg, setup, split, i, len(data), hidden, init)
            student = StudentPolicy(export_student(net, Path(work) / f"iter{i}.onnx", meta,
                                                   entry), setup.joint_names)
            results = []
            for source in sources:
                result, _, _ = episodes.run(source, student, beta, rng, progress=progress)
                results.append(result)
                wall_per_sim = max(result.wall_s / max(result.simulated_s, 1e-3), 0.5)
            obs = np.concatenate([r.observations for r in results])
            labels = np.concatenate([r.labels for r in results])
            if i == 0:
                if init is None:
                    net.set_normalisation(obs)
                elif fresh_inputs is not None:
                    net.set_normalisation(obs, fresh_inputs)
                else:  # the init's statistics may predate the data (clips) it now trains on
                    net.renormalise(obs)
                initial_error = action_error(net, obs, labels)
            on_policy = action_error(net, obs, labels)
            data.add(obs, labels, i)
            losses = fit(net, optimiser, *data.arrays(), cfg.epochs, cfg.batch_size, rng,
                         progress=progress)
            iterations.append({
                "iteration": i, "beta": beta, "samples_new": len(labels),
                "samples_total": len(data), "on_policy_error": on_policy,
                "epoch_losses": losses, "episodes": [r.summary() for r in results],
                "wall_s": round(time.monotonic() - it_start, 2)})
            bar.set_postfix(loss=f"{losses[-1]:.4f}", fell=sum(r.fell for r in results))
        entry = _training_entry(cfg, setup, split, len(iterations), len(data), hidden,
                                init)
        entry.update(initial_error=initial_error, final_loss=iterations[-1]["epoch_losses"][-1])
        out = export_student(net, cfg.out, meta, entry)
    checks = [stays_up(out, MotionSource(m, "synthetic"), cfg.eval_s, cfg, progress)
              for m in cfg.eval_motions]
    held_out = [] if cfg.quick else [stays_up(out, clip, cfg.eval_s, cfg, progress)
                                     for clip in split.held_out]
    final = iterations[-1]["epoch_losses"][-1]
    log = {
        "out": str(out), "size_bytes": out.stat().st_size, "training": entry,
        "config": dataclasses.asdict(cfg), "iterations": iterations,
        "stays_up": checks + held_out,
        # Measurements, not gates: the held-out clips include moves no student stands yet.
        "held_out_stayed_up": {c["motion"]: c["stayed_up"] for c in held_out},
        "loss": {"initial_error": initial_error, "first_epoch": iterations[0]["epoch_losses"][0],
                 "final": final},
        "checks": {"loss_fell": bool(final < initial_error),
                   "stayed_up": all(c["stayed_up"] for c in checks)},
        "wall_s": round(time.monotonic() - started, 1),
    }
    json_path, png_path = log_paths(out)
    log["log"], log["plot"] = str(json_path), str(png_path)
    plot_curve(log, png_path)
    write_log(log, json_path)
    return log
