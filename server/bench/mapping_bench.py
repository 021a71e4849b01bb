"""`extremcontrol bench mapping`: Cartesian mapping against joint-space IK, frame by frame.

Both map the same sequence of synthetic operator frames (120 Hz) in one process. The IK baseline
is the paper's "Joint-Space (raw)": six frame tasks on the same links, daqp, 3 warm-started
iterations per frame (with joint limits).
"""

from __future__ import annotations

import os
import platform
import sys
import time

import mujoco
import numpy as np
from tqdm import tqdm

from controller.calibration import calibrate
from controller.mapping import CartesianMapping
from policies.ik_solver import IKCfg, LinkIK
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator
from sim.calibration_pose import robot_calibration_pose
from sim.model import G1ModelCfg, build_g1_model

STREAM_HZ = 120.0


def machine_info() -> dict[str, object]:
    """What the numbers were measured on."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "mujoco": mujoco.__version__, "platform": sys.platform}


def _statistics(prefix: str, samples_ns: list[int]) -> dict[str, float]:
    """Mean, median, p90, p95 (the paper's table reports mean, p90, p95), p99 and max [µs]."""
    us = np.asarray(samples_ns, dtype=float) / 1e3
    return {f"{prefix}_us_mean": float(us.mean()), f"{prefix}_us_median": float(np.median(us)),
            **{f"{prefix}_us_p{q}": float(np.percentile(us, q)) for q in (90, 95, 99)},
            f"{prefix}_us_max": float(us.max())}


def run_mapping_benchmark(frames: int = 2000, motion: str = "reach",
                          progress: bool = True) -> dict[str, object]:
    """Time both methods on `frames` frames; returns the JSON-ready result."""
    if frames < 10:
        raise ValueError(f"frames must be at least 10, got {frames}")
    model = build_g1_model(G1ModelCfg(base_mode="free", floor=False))
    robot = robot_calibration_pose(model)
    operator = SyntheticOperator(HumanBody(), MotionCfg(motion=motion, calibration_s=1.0))
    calibration = calibrate(*operator.link_poses(0.0), robot)
    mapping = CartesianMapping(calibration)
    times = 1.0 + np.arange(frames) / STREAM_HZ
    inputs = [operator.link_poses(t) for t in times]

    mapping_ns, targets = [], []
    for positions, quats in inputs:
        start = time.perf_counter_ns()
        result = mapping(positions, quats)
        mapping_ns.append(time.perf_counter_ns() - start)
        targets.append(result)

    ik = LinkIK(model, IKCfg(iterations=3), q_init=model.key("calibration").qpos)
    ik_ns = []
    for positions, quats in tqdm(targets, desc="mink IK", disable=not progress, leave=False,
                                 file=sys.stderr):
        start = time.perf_counter_ns()
        ik.solve(positions, quats)
        ik_ns.append(time.perf_counter_ns() - start)

    batch = (np.stack([p for p, _ in inputs]), np.stack([q for _, q in inputs]))
    start = time.perf_counter_ns()
    mapping(*batch)
    batch_us_per_frame = (time.perf_counter_ns() - start) / 1e3 / frames

    mapping_stats, ik_stats = _statistics("mapping", mapping_ns), _statistics("ik", ik_ns)
    return {
        "benchmark": "mapping",
        "frames": frames,
        "motion": motion,
        **mapping_stats,
        "mapping_batch_us_per_frame": batch_us_per_frame,
        **ik_stats,
        "ik_iterations": 3,
        "ik_solver": "mink + daqp, 6 frame tasks, joint limits, warm-started",
        "speedup": ik_stats["ik_us_median"] / mapping_stats["mapping_us_median"],
        "machine": machine_info(),
    }
