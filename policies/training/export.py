"""Write a student: the checkpoint ONNX (`policies.checkpoint.export_checkpoint`) plus its
`extremcontrol-training` metadata entry (policies/training/student_policy.py)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from policies.checkpoint import CheckpointMetadata, export_checkpoint
from policies.observation import student_layout
from policies.training.student_policy import TRAINING_KEY

__all__ = ["export_student", "student_metadata"]


def student_metadata(joint_names, default_pose, action_scale, kp, kd,
                     policy_rate_hz: float) -> CheckpointMetadata:
    """The checkpoint metadata of a student: free base, the student layout, velocity
    feedforward on (the joints it acts on are named in the training metadata)."""
    layout = student_layout()
    return CheckpointMetadata(
        joint_names=list(joint_names), default_pose=[float(v) for v in default_pose],
        action_scale=[float(v) for v in action_scale], kp=[float(v) for v in kp],
        kd=[float(v) for v in kd],
        observation={"name": layout.name, "version": layout.version, "size": layout.size},
        policy_rate_hz=float(policy_rate_hz), velocity_feedforward=True, base_mode="free")


def export_student(module, path: str | os.PathLike, metadata: CheckpointMetadata,
                   training: dict) -> Path:
    """Export `module` to the ONNX file `path` with both metadata entries; the file appears
    complete or not at all."""
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    staged = path.with_name(path.stem + ".staged.onnx")
    export_checkpoint(module, staged, metadata)
    model = onnx.load(str(staged))
    entry = model.metadata_props.add()
    entry.key, entry.value = TRAINING_KEY, json.dumps(training)
    onnx.save(model, str(staged))
    os.replace(staged, path)
    return path
