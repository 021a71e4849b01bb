"""`extremcontrol bench policy`: inference latency of the networks the loop runs.

The paper's policy MLP [1024, 512, 256] (ReLU) on the student observation, exported by
`policies.export_checkpoint` to TorchScript and ONNX and timed through `load_checkpoint`'s
runners, single-threaded and with each runtime's default thread count; and the holosoma
locomotion nets (ONNX) as `policies.locomotion` runs them; and the shipped student's
observation builder and network on inputs its loop produced (`student_cases`). Each case:
warm-up calls, then `calls` timed calls of one observation each; p50 / p99 / max in
microseconds.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

HIDDEN = (1024, 512, 256)
TARGET_P99_US = 1000.0
STUDENT_TARGET_P99_US = 300.0  # issue 17: the shipped student's network
_STUDENT_TICKS = 400  # 8 s: calibration at 1 s, engaged from 3 s
_WARMUP = 50


def paper_mlp(inputs: int, outputs: int, hidden=HIDDEN, seed: int = 0):
    """The paper's actor: an MLP with ReLU, random weights (timing does not depend on them)."""
    import torch

    torch.manual_seed(seed)
    layers, width = [], inputs
    for size in hidden:
        layers += [torch.nn.Linear(width, size), torch.nn.ReLU()]
        width = size
    layers.append(torch.nn.Linear(width, outputs))
    return torch.nn.Sequential(*layers)


def _time(run, obs: np.ndarray | None, calls: int) -> dict[str, float]:
    for _ in range(_WARMUP):
        run(obs)
    samples = np.empty(calls)
    for i in range(calls):
        start = time.perf_counter_ns()
        run(obs)
        samples[i] = time.perf_counter_ns() - start
    us = samples / 1e3
    return {"p50_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()), "calls": calls}


def run_policy_benchmark(calls: int = 2000, progress: bool = True) -> dict[str, object]:
    """Time every case; returns the JSON-ready result."""
    import torch

    from policies.checkpoint import CheckpointMetadata, export_checkpoint, load_checkpoint
    from policies.locomotion import HOLOSOMA_MODELS, LocomotionCfg, LocomotionNet
    from policies.observation import student_layout
    from sim.g1 import STANDING_POSE
    from sim.model import G1ModelCfg
    from sim.simulation import G1Sim

    if calls < 100:
        raise ValueError(f"calls must be at least 100 for a p99, got {calls}")
    default_threads = torch.get_num_threads()
    sim = G1Sim(G1ModelCfg(floor=False))
    joints = list(sim.joint_names)
    layout = student_layout()
    metadata = CheckpointMetadata(
        joint_names=joints, default_pose=sim.pose_vector(STANDING_POSE).tolist(),
        action_scale=0.25,
        kp=[40.0] * len(joints), kd=[2.0] * len(joints),
        observation={"name": layout.name, "version": layout.version, "size": layout.size})
    rng = np.random.default_rng(0)
    obs = rng.standard_normal(layout.size).astype(np.float32)
    cases: dict[str, dict] = {}
    bar = tqdm(total=6 + 2 * len(HOLOSOMA_MODELS), desc="policy bench", disable=not progress,
               file=sys.stderr, leave=False)
    with tempfile.TemporaryDirectory() as tmp:
        mlp = paper_mlp(layout.size, len(joints))
        for suffix, runtime in ((".onnx", "onnx"), (".pt", "torchscript")):
            path = export_checkpoint(mlp, Path(tmp) / f"mlp{suffix}", metadata)
            for label, threads in (("1_thread", 1), ("default_threads", 0)):
                if runtime == "torchscript":
                    torch.set_num_threads(1 if threads == 1 else default_threads)
                loaded = load_checkpoint(path, joints, threads=threads)
                cases[f"mlp_{runtime}_{label}"] = _time(loaded.run, obs, calls)
                bar.update()
        with torch.inference_mode():
            eager = mlp.eval()
            tensor = torch.from_numpy(obs[None])
            torch.set_num_threads(1)
            cases["mlp_torch_eager_1_thread"] = _time(lambda _: eager(tensor), obs, calls)
            bar.update()
            torch.set_num_threads(default_threads)
            cases["mlp_torch_eager_default_threads"] = _time(lambda _: eager(tensor), obs, calls)
            bar.update()
    for model in HOLOSOMA_MODELS:
        for label, threads in (("1_thread", 1), ("default_threads", 0)):
            try:
                net = LocomotionNet(LocomotionCfg(model=model, intra_op_threads=threads))
            except ValueError as exc:  # holosoma-inference not installed
                cases[f"holosoma_{model}_{label}"] = {"skipped": str(exc)}
            else:
                x = np.zeros(100, np.float32)
                cases[f"holosoma_{model}_{label}"] = _time(net.infer, x, calls)
            bar.update()
    bar.close()
    cases.update(student_cases(calls, progress))
    best = min(v["p99_us"] for k, v in cases.items() if k.startswith("mlp_") and "p99_us" in v)
    return {
        "benchmark": "policy",
        "mlp_hidden": list(HIDDEN),
        "observation": layout.describe() | {"terms": None},
        "actions": len(joints),
        "torch_default_threads": default_threads,
        "cases": cases,
        "target_p99_us": TARGET_P99_US,
        "mlp_best_p99_us": best,
        "meets_target": bool(best <= TARGET_P99_US),
        "student_target_p99_us": STUDENT_TARGET_P99_US,
        "student_meets_target": bool(
            cases.get("student_inference", {}).get("p99_us", np.inf) <= STUDENT_TARGET_P99_US),
    }


def student_cases(calls: int, progress: bool = False) -> dict[str, dict]:
    """The shipped student as the loop runs it, on inputs the loop really produced.

    A lock-step loop (the training's, `policies.training.rollout.make_loop`) runs `student`
    on the reciprocating hand for `_STUDENT_TICKS` ticks while every `PolicyInput` is kept; then
    three cases replay those inputs: `student_observe` (the observation builder),
    `student_inference` (the ONNX network alone) and `student_stage` (both, what the loop's
    "policy" stage holds). Skipped with the reason where no student is shipped.
    """
    from policies.training.config import TrainCfg
    from policies.training.rollout import STREAM_HZ, make_loop
    from policies.training.student_policy import SHIPPED_STUDENT
    from server.operators.streams import SyntheticStream
    from server.operators.synthetic_operator import MotionCfg, SyntheticOperator

    if not SHIPPED_STUDENT.exists():
        return {"student_stage": {"skipped": f"{SHIPPED_STUDENT} does not exist"}}
    operator = SyntheticOperator(motion=MotionCfg(motion="reciprocate"))
    loop = make_loop(TrainCfg(), SyntheticStream(operator, source="synthetic",
                                                 rate_hz=STREAM_HZ), policy="student")
    policy = loop.policy
    inputs: list = []
    observe = policy.observe

    def keep(policy_input):
        inputs.append(policy_input)
        return observe(policy_input)

    policy.observe = keep
    for _ in tqdm(range(_STUDENT_TICKS), desc="student in the loop", disable=not progress,
                  file=sys.stderr, leave=False):
        loop.tick()
    policy.observe = observe
    inputs = inputs[-_STUDENT_TICKS // 2:]  # engaged: the operator is being followed
    observations = [observe(i) for i in inputs]
    run = policy.checkpoint.run
    cycle = {"k": 0}

    def replay(step):
        def call(_):
            cycle["k"] = (cycle["k"] + 1) % len(inputs)
            return step(cycle["k"])
        return call

    return {
        "student_observe": _time(replay(lambda k: observe(inputs[k])), None, calls),
        "student_inference": _time(replay(lambda k: run(observations[k])), None, calls),
        "student_stage": _time(replay(lambda k: policy.act(observe(inputs[k]))), None, calls),
    }
