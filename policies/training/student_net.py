"""The student network: one MLP from the student observation (197, 233 or 240) to 29 raw
actions.

The observation's normalisation (mean and standard deviation of the training data) is part of
the module, as buffers, so the exported ONNX takes the raw observation vector that
`policies.checkpoint.CheckpointPolicy.observe` builds and gives the raw action that its `act`
turns into targets (default + scale * action).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from policies.observation import ObservationLayout

__all__ = ["StudentMLP"]

STD_FLOOR = 1e-2  # constant terms (a standing reference) must not blow up under normalisation


class StudentMLP(nn.Module):
    """Args:
    obs_size: Observation floats (197 for `extremcontrol-student`, 233 for
        `extremcontrol-student-vel`, 240 for `extremcontrol-student-gait`).
    action_size: Actions (29 joints).
    hidden: Hidden layer widths (ELU between them).
    input_clip: Normalised inputs are clipped to ±this many standard deviations (None: not
        clipped). A real person's feet roll and pitch where the synthetic operator's stay flat:
        a term nearly constant in training sits tens of deviations out on a new recording,
        and the network would extrapolate from it.
    """

    obs_mean: torch.Tensor
    obs_std: torch.Tensor

    def __init__(self, obs_size: int = 197, action_size: int = 29,
                 hidden: tuple[int, ...] = (512, 256, 128), input_clip: float | None = None):
        super().__init__()
        if input_clip is not None and not input_clip > 0.0:
            raise ValueError(f"input_clip must be positive or None, got {input_clip}")
        self.input_clip = input_clip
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
        normalised = (obs - self.obs_mean) / self.obs_std
        if self.input_clip is not None:
            normalised = normalised.clamp(-self.input_clip, self.input_clip)
        return self.net(normalised)

    def set_normalisation(self, observations: np.ndarray,
                          columns: np.ndarray | None = None) -> None:
        """Normalise by the mean and standard deviation of `observations` (N, obs_size);
        `columns` (obs_size,) bool: only those inputs (the others keep theirs)."""
        obs = np.asarray(observations, np.float64)
        mean = torch.from_numpy(obs.mean(axis=0)).float()
        std = torch.from_numpy(np.maximum(obs.std(axis=0), STD_FLOOR)).float()
        with torch.no_grad():
            if columns is None:
                self.obs_mean.copy_(mean)
                self.obs_std.copy_(std)
            else:
                keep = torch.from_numpy(np.asarray(columns, bool))
                self.obs_mean[keep] = mean[keep]
                self.obs_std[keep] = std[keep]

    def renormalise(self, observations: np.ndarray) -> None:
        """Normalise by the statistics of `observations` (N, obs_size) and change the first
        layer so that the network computes the same actions (exactly, where no input is
        clipped): W' = W diag(s1 / s0), b' = b + W ((m1 - m0) / s0), for the old mean and
        deviation m0, s0 and the new m1, s1."""
        first = next(m for m in self.net if isinstance(m, nn.Linear))
        old_mean, old_std = self.obs_mean.clone(), self.obs_std.clone()
        self.set_normalisation(observations)
        with torch.no_grad():
            first.bias.add_(first.weight @ ((self.obs_mean - old_mean) / old_std))
            first.weight.mul_((self.obs_std / old_std)[None, :])

    def on_layout(self, old: ObservationLayout, new: ObservationLayout,
                  ) -> tuple[StudentMLP, np.ndarray]:
        """This network taking layout `new` instead of `old`, computing the same actions.

        The first layer's columns (and the normalisation) of every term both layouts have move
        to where `new` puts the term; a term only `new` has comes in with zero weights, so the
        actions do not depend on it until training gives it weights.

        Returns:
            The network, and (new.size,) bool: the inputs that are new.

        Raises:
            ValueError: `new` lacks a term of `old` (the network reads it), or `self` does not
                take `old`.
        """
        if self.obs_mean.shape[0] != old.size:
            raise ValueError(f"the network takes {self.obs_mean.shape[0]} floats, layout "
                             f"{old.name} has {old.size}")
        dropped = sorted(set(old.term_names) - set(new.term_names))
        if dropped:
            raise ValueError(f"layout {new.name} lacks {', '.join(dropped)}, which the network "
                             "reads")
        linears = [m for m in self.net if isinstance(m, nn.Linear)]
        net = StudentMLP(new.size, linears[-1].out_features,
                         tuple(m.out_features for m in linears[:-1]), self.input_clip)
        old_slices = old.slices()
        fresh = np.ones(new.size, bool)
        new_linears = [m for m in net.net if isinstance(m, nn.Linear)]
        first_old, first_new = linears[0], new_linears[0]
        with torch.no_grad():
            for layer_old, layer_new in zip(linears[1:], new_linears[1:], strict=True):
                layer_new.weight.copy_(layer_old.weight)
                layer_new.bias.copy_(layer_old.bias)
            first_new.bias.copy_(first_old.bias)
            first_new.weight.zero_()
            for name, where in new.slices().items():
                if name in old_slices:
                    first_new.weight[:, where] = first_old.weight[:, old_slices[name]]
                    net.obs_mean[where] = self.obs_mean[old_slices[name]]
                    net.obs_std[where] = self.obs_std[old_slices[name]]
                    fresh[where] = False
        return net, fresh

    @classmethod
    def from_onnx(cls, path) -> StudentMLP:
        """The module of a student ONNX file that `export_student` wrote (its weights and
        normalisation; hidden widths and input clip from its training metadata), to train on
        from there.

        Raises:
            CheckpointError: Not a student file, or its weights do not fit its widths.
        """
        from policies.checkpoint import onnx_initializers
        from policies.errors import CheckpointError
        from policies.training.student_policy import read_training_metadata

        training = read_training_metadata(path)
        weights = {name: torch.from_numpy(array.copy())
                   for name, array in onnx_initializers(path).items()}
        net = cls(int(weights["obs_mean"].shape[0]) if "obs_mean" in weights else 197, 29,
                  tuple(training.get("hidden", ())), training.get("input_clip"))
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
