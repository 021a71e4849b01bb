"""Weight averaging of DAgger iterates: one student whose weights are the mean of several.

Successive iterates of one run differ in what they do on motions none of them trained on far
more than in their training loss (on the held-out clip, iterates next to each other of the same
run stood 60 s or fell after 8 s). The mean of their weights (stochastic weight averaging, over
DAgger iterations instead of SGD epochs) is one network nearer the middle of where the run
wandered. That is only meaningful where the iterates compute in the same coordinates: the same
graph, layout, hidden widths, input clip and input normalisation; iterates of one run share all
of them (the normalisation is set once, at iteration 0), and anything else is refused.

The averaged file is a copy of the last iterate's, its weights replaced, its training entry
extended by `averaged_from` (the files' names, in order).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from policies.errors import CheckpointError

__all__ = ["average_students"]

#: Initializers that must be equal across the averaged files (the input normalisation).
SHARED = ("obs_mean", "obs_std")
#: Training-entry keys that must agree: what the weights mean.
SAME_MEANING = ("hidden", "input_clip", "observation", "gait_command", "horizon_s", "eta",
                "policy_rate_hz", "feedforward_joints", "gravity_compensation_joints")


def average_students(files: Sequence[str | os.PathLike], out: str | os.PathLike) -> dict:
    """Write to `out` the student whose weights are the mean of `files`' (two or more student
    ONNX files that `export_student` wrote, iterates of one run); returns {"out", "size_bytes",
    "averaged_from"}. The file appears complete or not at all.

    Raises:
        CheckpointError: Fewer than two files, one that is not a student, or files whose
            graphs, normalisation or training entries (`SAME_MEANING`) differ; nothing is
            written.
    """
    import onnx
    from onnx import numpy_helper

    from policies.training.student_policy import TRAINING_KEY, read_training_metadata

    paths = [Path(f) for f in files]
    if len(paths) < 2:
        raise CheckpointError(f"averaging needs two or more students, got {len(paths)}")
    entries = [read_training_metadata(p) for p in paths]  # refuses what is not a student
    models = [onnx.load(str(p)) for p in paths]
    base, first = models[-1], entries[0]
    for path, entry in zip(paths[1:], entries[1:], strict=True):
        differ = [k for k in SAME_MEANING if entry.get(k) != first.get(k)]
        if differ:
            raise CheckpointError(f"{path.name} and {paths[0].name} differ in "
                                  f"{', '.join(differ)}: their weights do not mean the same")
    names = [t.name for t in base.graph.initializer]
    for path, model in zip(paths, models, strict=True):
        if [t.name for t in model.graph.initializer] != names or \
                model.graph.node != base.graph.node:
            raise CheckpointError(f"{path.name}: not the same graph as {paths[-1].name}")
    for i, name in enumerate(names):
        arrays = [numpy_helper.to_array(m.graph.initializer[i]) for m in models]
        if any(a.shape != arrays[0].shape or a.dtype != arrays[0].dtype for a in arrays):
            raise CheckpointError(f"{name}: the files' shapes differ")
        if name in SHARED or arrays[0].dtype.kind != "f":
            if not all(np.array_equal(a, arrays[0]) for a in arrays):
                raise CheckpointError(f"the files' {name} differ (another normalisation or "
                                      "graph constant): average iterates of one run")
            continue
        mean = np.mean(np.stack(arrays), axis=0).astype(arrays[0].dtype)
        base.graph.initializer[i].CopyFrom(numpy_helper.from_array(mean, name))
    training = dict(entries[-1], averaged_from=[p.name for p in paths])
    props = {p.key: p for p in base.metadata_props}
    props[TRAINING_KEY].value = json.dumps(training)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    staged = out.with_name(out.stem + ".staged.onnx")
    onnx.save(base, str(staged))
    os.replace(staged, out)
    return {"out": str(out), "size_bytes": out.stat().st_size,
            "averaged_from": [str(p) for p in paths]}
