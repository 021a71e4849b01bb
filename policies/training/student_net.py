"""The student network: one MLP from the student observation (197) to 29 raw actions.

The observation's normalisation (mean and standard deviation of the training data) is part of
the module, as buffers, so the exported ONNX takes the raw observation vector that
`policies.checkpoint.CheckpointPolicy.observe` builds and gives the raw action that its `act`
turns into targets (default + scale * action).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

__all__ = ["StudentMLP"]

STD_FLOOR = 1e-2  # constant terms (a standing reference) must not blow up under normalisation


class StudentMLP(nn.Module):
    """Args:
    obs_size: Observation floats (197 for `extremcontrol-student`).
    action_size: Actions (29 joints).
    hidden: Hidden layer widths (ELU between them).
    """

    obs_mean: torch.Tensor
    obs_std: torch.Tensor

    def __init__(self, obs_size: int = 197, action_size: int = 29,
                 hidden: tuple[int, ...] = (512, 256, 128)):
        super().__init__()
        self.register_buffer("obs_mean", torch.zeros(obs_size))
        self.register_buffer("obs_std", torch.ones(obs_size))
        layers: list[nn.Module] = []
        width = obs_size
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ELU()]
            width = h
        layers.append(nn.Linear(width, action_size))
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(batch, obs_size) raw observations -> (batch, action_size) raw actions."""
        return self.net((obs - self.obs_mean) / self.obs_std)

    def set_normalisation(self, observations: np.ndarray) -> None:
        """Normalise by the mean and standard deviation of `observations` (N, obs_size)."""
        obs = np.asarray(observations, np.float64)
        with torch.no_grad():
            self.obs_mean.copy_(torch.from_numpy(obs.mean(axis=0)).float())
            self.obs_std.copy_(torch.from_numpy(np.maximum(obs.std(axis=0), STD_FLOOR)).float())

    @classmethod
    def from_onnx(cls, path) -> StudentMLP:
        """The module of a student ONNX file that `export_student` wrote (its weights and
        normalisation, hidden widths from its training metadata), to train on from there.

        Raises:
            CheckpointError: Not a student file, or its weights do not fit its widths.
        """
        import onnx
        from onnx import numpy_helper

        from policies.errors import CheckpointError
        from policies.training.student_policy import read_training_metadata

        training = read_training_metadata(path)
        weights = {t.name: torch.from_numpy(numpy_helper.to_array(t).copy())
                   for t in onnx.load(str(path)).graph.initializer}
        net = cls(int(weights["obs_mean"].shape[0]) if "obs_mean" in weights else 197, 29,
                  tuple(training.get("hidden", ())))
        try:
            net.load_state_dict(weights)
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: its weights do not fit a student of hidden widths "
                                  f"{training.get('hidden')}: {str(exc).splitlines()[0]}"
                                  ) from None
        return net

    def act(self, obs: np.ndarray) -> np.ndarray:
        """One (obs_size,) observation -> (action_size,) action, without gradients."""
        with torch.inference_mode():
            return self(torch.from_numpy(np.asarray(obs, np.float32)[None])).numpy()[0]
