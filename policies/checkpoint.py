"""Trained policies on disk: TorchScript (.pt) or ONNX (.onnx) with their metadata.

A checkpoint carries what it takes to run it (mjlab's exporter does the same): joint names and
order, default pose, action scale, kp/kd, the observation layout (name, version, size) and the
policy rate, as JSON. ONNX keeps it in the model's `metadata_props` (key `extremcontrol`),
TorchScript in the archive's extra file `metadata.json`. `load_checkpoint` refuses a checkpoint
whose metadata does not fit the robot model or a layout this build knows, with one line per
difference; `CheckpointPolicy` runs one in the loop (joint targets = default + scale * action).
"""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from policies.base import Policy, PolicyInput, PolicyOutput, RobotState
from policies.errors import CheckpointError, ObservationError
from policies.observation import (
    ObservationInputs,
    ObservationLayout,
    observation_terms,
    student_gait_layout,
    student_layout,
    student_velocity_layout,
    teacher_layout,
)

__all__ = ["CheckpointMetadata", "CheckpointPolicy", "LoadedCheckpoint", "export_checkpoint",
           "onnx_initializers",
           "load_checkpoint"]

METADATA_KEY = "extremcontrol"
FORMAT_VERSION = 1
_SUFFIXES = (".pt", ".onnx")


@dataclass(kw_only=True)
class CheckpointMetadata:
    """What a checkpoint says about itself. Per-joint lists are in `joint_names` order.

    Attributes:
        joint_names: The joints the network's actions drive, in action order.
        default_pose: Targets at zero action [rad].
        action_scale: Radians per unit action (one value, or one per joint).
        kp, kd: The PD gains it was trained with [N m/rad], [N m s/rad].
        observation: {"name", "version", "size"} of its observation layout.
        policy_rate_hz: The rate it was trained at [Hz].
        velocity_feedforward: Trained with the velocity feedforward (eta > 0) on its joints.
        base_mode: The floating-base mode it expects.
        format_version: Version of this metadata format.
    """

    joint_names: list[str]
    default_pose: list[float]
    action_scale: float | list[float]
    kp: list[float]
    kd: list[float]
    observation: dict
    policy_rate_hz: float = 50.0
    velocity_feedforward: bool = False
    base_mode: str = "free"
    format_version: int = FORMAT_VERSION

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str, source: str) -> CheckpointMetadata:
        try:
            raw = json.loads(text)
            return cls(**raw)
        except (json.JSONDecodeError, TypeError) as exc:
            raise CheckpointError(f"{source}: unreadable checkpoint metadata ({exc})") from None

    def problems(self, joint_names: Sequence[str], layouts: dict[str, ObservationLayout]):
        """Every way this metadata does not fit the model's joints or a known layout."""
        out: list[str] = []
        mine, model = list(self.joint_names), list(joint_names)
        if self.format_version != FORMAT_VERSION:
            out.append(f"metadata format version {self.format_version}, this build reads "
                       f"{FORMAT_VERSION}")
        if len(mine) != len(model):
            out.append(f"joint count: the checkpoint has {len(mine)} joints, the model "
                       f"{len(model)}")
        missing, extra = sorted(set(model) - set(mine)), sorted(set(mine) - set(model))
        if missing:
            out.append(f"joints the checkpoint lacks: {', '.join(missing)}")
        if extra:
            out.append(f"joints the model lacks: {', '.join(extra)}")
        if not missing and not extra and mine != model:
            pairs = enumerate(zip(mine, model, strict=True))
            wrong = [f"#{i} {a!r} (model: {b!r})" for i, (a, b) in pairs if a != b]
            out.append(f"joint order differs at {len(wrong)} positions: {'; '.join(wrong[:4])}"
                       + (" ..." if len(wrong) > 4 else ""))
        n = len(mine)
        for name in ("default_pose", "kp", "kd"):
            if len(getattr(self, name)) != n:
                out.append(f"{name} has {len(getattr(self, name))} values for {n} joints")
        if not np.isscalar(self.action_scale) and len(self.action_scale) != n:
            out.append(f"action_scale has {len(self.action_scale)} values for {n} joints")
        if not self.policy_rate_hz > 0:
            out.append(f"policy_rate_hz must be positive, got {self.policy_rate_hz}")
        obs = self.observation
        layout = layouts.get(obs.get("name"))
        if layout is None:
            out.append(f"observation layout {obs.get('name')!r} is unknown; known: "
                       f"{', '.join(layouts)}")
        else:
            if obs.get("version") != layout.version:
                out.append(f"observation layout {layout.name} version {obs.get('version')}, "
                           f"this build has version {layout.version}")
            if obs.get("size") != layout.size:
                out.append(f"observation size {obs.get('size')}, layout {layout.name} "
                           f"v{layout.version} has {layout.size}")
        return out


def known_layouts() -> dict[str, ObservationLayout]:
    return {layout.name: layout for layout in (student_layout(), student_velocity_layout(),
                                               student_gait_layout(), teacher_layout())}


@dataclass
class LoadedCheckpoint:
    """A checkpoint ready to run: `run(obs (size,) float32) -> action (n,)`."""

    path: Path
    metadata: CheckpointMetadata
    layout: ObservationLayout
    run: Callable[[np.ndarray], np.ndarray] = field(repr=False)


def onnx_initializers(path: str | os.PathLike, names: Sequence[str] | None = None
                      ) -> dict[str, np.ndarray]:
    """The constant tensors (weights, normalisation) of an ONNX file by name; `names` picks
    some (the others are not converted)."""
    import onnx
    from onnx import numpy_helper

    return {t.name: numpy_helper.to_array(t) for t in onnx.load(str(path)).graph.initializer
            if names is None or t.name in names}


def _onnx_runner(path: Path, threads: int):
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    try:
        session = onnxruntime.InferenceSession(str(path), options,
                                               providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise CheckpointError(f"{path.name}: not a loadable ONNX model ({exc})") from None
    meta = session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
    name = session.get_inputs()[0].name

    def run(obs: np.ndarray) -> np.ndarray:
        return session.run(None, {name: obs.reshape(1, -1)})[0][0]

    return meta, run


def _torch_runner(path: Path, threads: int):
    import torch

    extra = {"metadata.json": ""}
    try:
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except (RuntimeError, ValueError) as exc:
        raise CheckpointError(f"{path.name}: not a loadable TorchScript archive ({exc})") from None
    module.eval()
    if threads > 0:
        torch.set_num_threads(threads)
    meta = extra["metadata.json"]
    meta = meta.decode() if isinstance(meta, bytes) else meta

    def run(obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return module(torch.from_numpy(obs.reshape(1, -1))).numpy()[0]

    return meta or None, run


def load_checkpoint(path: str | os.PathLike, joint_names: Sequence[str],
                    threads: int = 1) -> LoadedCheckpoint:
    """Load and check a checkpoint against the model's joints and the known layouts.

    Args:
        path: A .pt (TorchScript) or .onnx file.
        joint_names: The model's joints, in its order.
        threads: Intra-op threads of the runtime (1 is the steadiest for small MLPs; 0 leaves
            the runtime's default). For TorchScript this sets torch's process-wide count.

    Raises:
        FileNotFoundError: If there is no such file.
        CheckpointError: If it is not a regular file (a FIFO, a directory or a device, which a
            runtime would block on or misread); else listing every difference, one per line.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise FileNotFoundError(f"no checkpoint at {path}") from None
    if not stat.S_ISREG(mode):
        raise CheckpointError(f"{path} is not a regular file")
    if path.suffix not in _SUFFIXES:
        raise CheckpointError(f"{path.name}: a checkpoint is a .pt (TorchScript) or .onnx file")
    raw, run = (_onnx_runner if path.suffix == ".onnx" else _torch_runner)(path, threads)
    if raw is None:
        raise CheckpointError(f"{path.name}: no {METADATA_KEY!r} metadata; export it with "
                              "policies.export_checkpoint")
    metadata = CheckpointMetadata.from_json(raw, path.name)
    layouts = known_layouts()
    problems = metadata.problems(joint_names, layouts)
    if not problems:
        layout = layouts[metadata.observation["name"]]
        try:
            action = np.asarray(run(np.zeros(layout.size, np.float32)))
        except Exception as exc:  # the runtime's own errors say what the network expected
            problems.append(f"the network does not take a ({layout.size},) observation: "
                            f"{str(exc).splitlines()[0]}")
        else:
            if action.shape != (len(joint_names),):
                problems.append(f"the network outputs {action.shape}, not ({len(joint_names)},)")
    if problems:
        raise CheckpointError(f"{path.name} does not fit:\n  " + "\n  ".join(problems))
    return LoadedCheckpoint(path, metadata, layouts[metadata.observation["name"]], run)


def export_checkpoint(module, path: str | os.PathLike, metadata: CheckpointMetadata) -> Path:
    """Write a torch module with its metadata: TorchScript for .pt, ONNX for .onnx.

    The file appears complete or not at all (written to `path.tmp`, then renamed).
    """
    import torch

    path = Path(path)
    if path.suffix not in _SUFFIXES:
        raise CheckpointError(f"{path.name}: export to a .pt or .onnx file")
    tmp = path.with_name(path.name + ".tmp")
    size = int(metadata.observation["size"])
    module = module.eval()
    if path.suffix == ".pt":
        scripted = torch.jit.script(module)
        torch.jit.save(scripted, str(tmp), _extra_files={"metadata.json": metadata.to_json()})
    else:
        import onnx

        torch.onnx.export(module, (torch.zeros(1, size),), str(tmp), input_names=["obs"],
                          output_names=["action"], dynamo=False)
        model = onnx.load(str(tmp))
        entry = model.metadata_props.add()
        entry.key, entry.value = METADATA_KEY, metadata.to_json()
        onnx.save(model, str(tmp))
    os.replace(tmp, path)
    return path


class CheckpointPolicy(Policy):
    """A trained policy from a checkpoint, on the paper's deployable observation.

    Args:
        path: The checkpoint.
        joint_names: The model's 29 joints (the checkpoint must use the same order).
        threads: Runtime intra-op threads.

    Raises:
        CheckpointError: If it does not fit, or needs observation terms that a live run does
            not have (a teacher's privileged or future terms).
    """

    def __init__(self, path: str | os.PathLike, joint_names: Sequence[str], threads: int = 1):
        super().__init__(joint_names)
        self.checkpoint = load_checkpoint(path, joint_names, threads)
        meta, layout = self.checkpoint.metadata, self.checkpoint.layout
        if not layout.deployable or layout.horizon != 1:
            raise CheckpointError(f"{self.checkpoint.path.name} uses layout {layout.name}, "
                                  "whose privileged or future terms a live run does not have")
        self.name = f"checkpoint:{self.checkpoint.path.name}"
        self.base_mode = meta.base_mode
        self.policy_period_s = 1.0 / meta.policy_rate_hz
        self.gains = (np.array(meta.kp, float), np.array(meta.kd, float))
        self.gain_mask = None
        self.feedforward_mask = None if meta.velocity_feedforward else np.zeros(
            len(self.joint_names), bool)
        self.default_pose = np.array(meta.default_pose, float)
        self.action_scale = np.broadcast_to(np.asarray(meta.action_scale, float),
                                            self.default_pose.shape).copy()
        self._last_action = np.zeros(len(self.joint_names))
        self._prev_targets: tuple[np.ndarray, np.ndarray] | None = None
        self.gait = None
        if {"gait_command", "gait_clock"} & set(layout.term_names):
            from policies.gait_observer import GaitObserver

            self.gait = GaitObserver(policy_period_s=self.policy_period_s)

    def reset(self, state: RobotState, default_pose: np.ndarray) -> None:
        self._last_action = np.zeros(len(self.joint_names))
        self._prev_targets = None
        if self.gait is not None:
            self.gait.reset()

    def observe(self, inputs: PolicyInput) -> np.ndarray:
        p, q = np.asarray(inputs.target_positions), np.asarray(inputs.target_quats)
        prev = self._prev_targets or (p, q)  # the first tick sees no motion
        self._prev_targets = (p.copy(), q.copy())
        layout = self.checkpoint.layout
        obs_in = ObservationInputs(target_positions=np.stack([prev[0], p]),
                                   target_quats=np.stack([prev[1], q]),
                                   frame_period_s=inputs.policy_period_s, state=inputs.state,
                                   last_action=self._last_action,
                                   gait=None if self.gait is None else self.gait(
                                       inputs.state, p, q, inputs.policy_period_s))
        try:
            return layout.pack(observation_terms(obs_in, layout))
        except ObservationError as exc:
            raise CheckpointError(f"{self.name}: {exc}") from None

    def act(self, observation: np.ndarray) -> PolicyOutput:
        action = np.asarray(self.checkpoint.run(observation), float)
        self._last_action = action
        return PolicyOutput(joint_targets=self.default_pose + self.action_scale * action)


def checkpoint_base_mode(path: str) -> str:
    """The floating-base mode a checkpoint was trained in (from its metadata)."""
    from sim.model import actuated_joint_names, load_g1_spec

    return load_checkpoint(path, actuated_joint_names(load_g1_spec())).metadata.base_mode


def build_checkpoint_policy(sim, argument: str | None) -> CheckpointPolicy:
    """The registry's builder of `checkpoint:PATH` (policies/policy_registry.py); the policy runs
    at its own rate."""
    if not argument:
        raise CheckpointError("checkpoint:PATH needs a path to a .pt or .onnx checkpoint")
    if _is_trained_student(argument):
        # A student file says which joints had eta and compensation in training; the generic
        # convention (eta on all or none) would run it in a loop it never saw.
        from policies.training.student_policy import build_student_policy

        return build_student_policy(sim, argument)
    policy = CheckpointPolicy(argument, sim.joint_names)
    policy.required_period_s = policy.policy_period_s
    return policy


def _is_trained_student(path: str) -> bool:
    """Whether `path` is an ONNX file with the `extremcontrol-training` entry (a student)."""
    from policies.training.student_policy import read_training_metadata

    if not path.endswith(".onnx") or not Path(path).is_file():
        return False
    try:
        read_training_metadata(path)
    except CheckpointError:
        return False
    return True
