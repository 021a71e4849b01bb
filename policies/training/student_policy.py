"""`student[:PATH]`: a trained student ONNX, run as it was trained (free base, no harness).

A student file is a checkpoint (`policies.checkpoint`: joint names, default pose, action scale,
gains, the `extremcontrol-student` layout) plus a second ONNX metadata entry,
`extremcontrol-training`, saying how it was trained: the expert's horizon h, the data, the
held-out clips, and the joints that had the velocity feedforward (eta) and the model's gravity
and coupling compensation. `StudentPolicy` is `CheckpointPolicy` with those masks applied, so
the PD law around the network is the one it was trained in. `checkpoint:PATH` given a student
file builds this policy too: the checkpoint runtime's own convention (eta on every joint or
none, gravity compensation on all joints) is not the loop the student was trained in.

Without PATH it runs the shipped student, policies/checkpoints/student.onnx, and refuses with a
one-line message naming the command that trains one while that file does not exist.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from policies.base import PolicyOutput
from policies.checkpoint import CheckpointPolicy, onnx_initializers
from policies.errors import CheckpointError, PolicyError
from policies.input_range import InputRange, input_names

__all__ = ["SHIPPED_STUDENT", "TRAINING_KEY", "StudentPolicy", "build_student_policy",
           "read_training_metadata"]

TRAINING_KEY = "extremcontrol-training"
SHIPPED_STUDENT = Path(__file__).resolve().parents[1] / "checkpoints" / "student.onnx"


def read_training_metadata(path: str | os.PathLike) -> dict:
    """The `extremcontrol-training` entry of a student ONNX file.

    Raises:
        CheckpointError: Not an ONNX file, or it lacks the entry (an ordinary checkpoint: run
            it as `checkpoint:PATH`).
    """
    import onnxruntime  # type: ignore[import-untyped]

    path = Path(path)
    if path.suffix != ".onnx":
        raise CheckpointError(f"{path.name}: a student is an .onnx file")
    try:
        session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise CheckpointError(f"{path.name}: not a loadable ONNX model ({exc})") from None
    raw = session.get_modelmeta().custom_metadata_map.get(TRAINING_KEY)
    if raw is None:
        raise CheckpointError(f"{path.name}: no {TRAINING_KEY!r} metadata (not a trained "
                              "student; run it as checkpoint:PATH)")
    try:
        return json.loads(raw)
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path.name}: unreadable {TRAINING_KEY!r} metadata ({exc})"
                              ) from None


def _mask(names: Sequence[str], joint_names: Sequence[str], what: str, source: str) -> np.ndarray:
    unknown = sorted(set(names) - set(joint_names))
    if unknown:
        raise CheckpointError(f"{source}: {what} names joints the model lacks: "
                              f"{', '.join(unknown)}")
    return np.array([n in set(names) for n in joint_names])


class StudentPolicy(CheckpointPolicy):
    """A trained student with the feedforward and compensation masks it was trained with.

    Args:
        path: The student's ONNX file.
        joint_names: The model's 29 joints.
        threads: Runtime intra-op threads.

    Raises:
        CheckpointError: It does not fit the model, or is not a trained student.
    """

    required_period_s: float | None = None  # the rate the loop must run at (the builder's)
    # Trained inside loco-ik's loop, which hands the operator's orientations over at once in a
    # soft engage (policies/loco_ik.py says why); a student must see the engage it was trained
    # on.
    engage_orientations = False

    def __init__(self, path: str | os.PathLike, joint_names: Sequence[str], threads: int = 1):
        super().__init__(path, joint_names, threads)
        self.training = read_training_metadata(path)
        source = Path(path).name
        self.name = "student"
        self.feedforward_mask = _mask(self.training["feedforward_joints"], self.joint_names,
                                      "feedforward_joints", source)
        self.gravity_mask = _mask(self.training["gravity_compensation_joints"],
                                  self.joint_names, "gravity_compensation_joints", source)
        self.horizon_s = float(self.training["horizon_s"])
        self.input_range = _input_range(Path(path), self.checkpoint.layout, self.joint_names,
                                        self.policy_period_s)
        if self.gait is not None and "gait_command" in self.training:
            from policies.gait_observer import GaitObserver

            try:
                self.gait = GaitObserver(self.training["gait_command"],
                                         policy_period_s=self.policy_period_s)
            except (TypeError, ValueError) as exc:
                raise CheckpointError(f"{source}: gait_command: {exc}") from None

    @property
    def last_action(self) -> np.ndarray:
        """(29,) the raw action the observation's `last_action` term holds next tick."""
        return self._last_action.copy()

    def set_last_action(self, action: np.ndarray) -> None:
        """Make `action` the previous action (training: the expert acted this tick instead)."""
        self._last_action = np.asarray(action, float).copy()

    def reset(self, state, default_pose: np.ndarray) -> None:
        super().reset(state, default_pose)
        if self.input_range is not None:
            self.input_range.reset()

    def act(self, observation: np.ndarray) -> PolicyOutput:
        if self.input_range is not None:
            self.input_range.update(observation)
        out = super().act(observation)
        return PolicyOutput(joint_targets=out.joint_targets,
                            gravity_compensation=self.gravity_mask.copy())


def _input_range(path: Path, layout, joint_names: Sequence[str],
                 period_s: float) -> InputRange | None:
    """The read-out of how far the inputs lie from the training data, from the normalisation
    in the file's graph (`obs_mean`, `obs_std`); None for a file without one."""
    weights = onnx_initializers(path, ("obs_mean", "obs_std"))
    if len(weights) != 2 or weights["obs_mean"].shape != (layout.size,):
        return None
    return InputRange(weights["obs_mean"], np.maximum(weights["obs_std"], 1e-6),
                      input_names(layout, joint_names),
                      window_ticks=max(1, round(2.0 / period_s)), period_s=period_s)


def build_student_policy(sim, argument: str | None) -> StudentPolicy:
    """The registry's builder of `student[:PATH]` (policies/policy_registry.py); the shipped
    student without PATH. The policy runs at its own rate."""
    path = Path(argument) if argument else SHIPPED_STUDENT
    if not path.exists():
        if argument:
            raise PolicyError(f"no student at {path}")
        raise PolicyError(f"no trained student is shipped ({path} does not exist): train one "
                          f"with `extremcontrol train student --out {path}` (docs/training.md)")
    policy = StudentPolicy(path, sim.joint_names)
    policy.required_period_s = policy.policy_period_s
    return policy
