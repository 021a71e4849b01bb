"""Write a student: the checkpoint ONNX (`policies.checkpoint.export_checkpoint`) plus its
`extremcontrol-training` metadata entry (policies/training/student_policy.py)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from policies.checkpoint import CheckpointMetadata, export_checkpoint
from policies.observation import ObservationLayout
from policies.training.student_policy import TRAINING_KEY

__all__ = ["STUDENT_LAYOUTS", "export_student", "student_layout_named", "student_metadata"]

#: The layouts a student can be trained on (deployable, one frame).
STUDENT_LAYOUTS: tuple[str, ...] = ("extremcontrol-student", "extremcontrol-student-vel",
                                     "extremcontrol-student-gait")


def student_layout_named(name: str) -> ObservationLayout:
    """The student layout `name` (one of STUDENT_LAYOUTS)."""
    from policies.checkpoint import known_layouts

    if name not in STUDENT_LAYOUTS:
        raise ValueError(f"unknown student observation {name!r}; choose one of "
                         f"{', '.join(STUDENT_LAYOUTS)}")
    return known_layouts()[name]


def student_metadata(joint_names, default_pose, action_scale, kp, kd,
                     policy_rate_hz: float,
                     observation: str = "extremcontrol-student") -> CheckpointMetadata:
    """The checkpoint metadata of a student: free base, the student layout named
    `observation` (a deployable layout of `policies.checkpoint.known_layouts`), velocity
    feedforward on (the joints it acts on are named in the training metadata)."""
    layout = student_layout_named(observation)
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
