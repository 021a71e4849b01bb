"""Supervised fitting of the student on the aggregated data set (mean squared action error)."""

from __future__ import annotations

import sys

import numpy as np
import torch
from tqdm import tqdm

from policies.training.student_net import StudentMLP

__all__ = ["action_error", "fit"]


def action_error(net: StudentMLP, obs: np.ndarray, labels: np.ndarray) -> float:
    """Mean squared error of the net's raw actions against `labels` (N, 29), per entry."""
    if len(obs) == 0:
        return float("nan")
    with torch.inference_mode():
        pred = net(torch.from_numpy(np.asarray(obs, np.float32)))
        return float(torch.mean((pred - torch.from_numpy(np.asarray(labels, np.float32))) ** 2))


def fit(net: StudentMLP, optimiser: torch.optim.Optimizer, obs: np.ndarray,
        labels: np.ndarray, epochs: int, batch_size: int, rng: np.random.Generator,
        progress: bool = False) -> list[float]:
    """`epochs` passes over (obs (N, obs_size), labels (N, 29)) in shuffled batches; returns each
    epoch's mean training loss."""
    x = torch.from_numpy(np.asarray(obs, np.float32))
    y = torch.from_numpy(np.asarray(labels, np.float32))
    n = len(x)
    losses = []
    net.train()
    bar = tqdm(range(epochs), desc="  fit", disable=not progress, file=sys.stderr, leave=False)
    for _ in bar:
        order = torch.from_numpy(rng.permutation(n))
        total = 0.0
        for start in range(0, n, batch_size):
            idx = order[start:start + batch_size]
            loss = torch.mean((net(x[idx]) - y[idx]) ** 2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(idx)
        losses.append(total / max(n, 1))
        bar.set_postfix(loss=f"{losses[-1]:.4f}")
    net.eval()
    return losses
