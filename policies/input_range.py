"""How far a learned policy's inputs lie from what it was trained on (`LoopCfg.fallback_policy`
hands over on it).

A student normalises its observation by the mean and standard deviation of its training data
(`obs_mean`, `obs_std` in its ONNX file) and clips the result. When an operator does what no
training motion did (kicks, dances, swings both arms), some inputs sit tens of standard
deviations out, and the network's answer is a guess: it may fall. `InputRange` watches each
observation's largest normalised deviation |z| = |o - mean| / std and says, over a rolling
window, whether the inputs are unlike the training's, and which input is furthest out.

Why a median over a window and a threshold of 8: one tick's largest |z| over ~240 inputs is
noisy and heavy-tailed even on training motions (its p99 reached 18 on a wobbled `pace`). With
the shipped student, its median over full 2 s windows peaked at 4.1 on the nine synthetic
motions and the training clip, at 7.6 with the training's wobble (`pace`), at 7.2 on the
held-out OMOMO clip and at 5.7 on DeepMimic's walk, and at 12.7-29.4 on DeepMimic's punch,
kick, spin and two dances, which no student had seen; it crossed 8 0.5-3.6 s before the pelvis
went below 0.6 m in each of the four of those runs that fell (docs/training.md, *A second
held-out set*).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

from controller.links import LINK_NAMES
from policies.observation import ObservationLayout

__all__ = ["UNLIKE_TRAINING_Z", "InputRange", "input_names"]

#: A window whose median largest |z| exceeds this is "unlike training".
UNLIKE_TRAINING_Z = 8.0

_LOCAL = [name for name in LINK_NAMES if name != "pelvis"]
_PER_LINK = {"ref_link_poses": (9, _LOCAL), "diff_link_poses": (9, _LOCAL),
             "ref_link_velocities": (6, list(LINK_NAMES))}
_JOINT_TERMS = ("last_action", "joint_pos", "joint_vel")


def input_names(layout: ObservationLayout, joint_names: Sequence[str]) -> list[str]:
    """A readable name of every element of `layout`'s vector, e.g. "ref_link_velocities:
    right_foot linear" or "joint_vel: left_knee_joint"."""
    names: list[str] = []
    for term in layout.terms:
        if term.name in _PER_LINK and layout.horizon == 1:
            width, links = _PER_LINK[term.name]
            parts = (("position", 3), ("rotation", 6)) if width == 9 else (("linear", 3),
                                                                             ("angular", 3))
            for link in links:
                for part, size in parts:
                    names += [f"{term.name}: {link} {part}"] * size
        elif term.name in _JOINT_TERMS and term.size == len(joint_names):
            names += [f"{term.name}: {joint}" for joint in joint_names]
        else:
            names += [f"{term.name}[{i}]" for i in range(term.size)]
    return names


class InputRange:
    """A rolling read-out of an observation's distance from the training data.

    Args:
        mean: (n,) the training inputs' mean.
        std: (n,) their standard deviation (> 0).
        names: n readable input names (`input_names`).
        window_ticks: Ticks in the rolling window (2 s at the policy's rate).
        period_s: The policy period [s] (for the seconds counted).
        threshold: The median largest |z| above which the window is unlike training.

    Raises:
        ValueError: Shapes that disagree, a std that is not positive, or a window < 1.
    """

    def __init__(self, mean: np.ndarray, std: np.ndarray, names: Sequence[str],
                 window_ticks: int, period_s: float, threshold: float = UNLIKE_TRAINING_Z):
        self.mean, self.std = np.asarray(mean, float).ravel(), np.asarray(std, float).ravel()
        if not (self.mean.shape == self.std.shape == (len(names),)):
            raise ValueError(f"mean {self.mean.shape}, std {self.std.shape} and {len(names)} "
                             "names must have one size")
        if not np.all(self.std > 0.0) or window_ticks < 1 or not period_s > 0.0:
            raise ValueError("std must be positive, window_ticks at least 1, period_s > 0")
        self.names, self.threshold, self.period_s = list(names), float(threshold), period_s
        self._window: deque[tuple[float, int]] = deque(maxlen=int(window_ticks))  # (|z|, k)
        self._median: float | None = None  # of the full window, set by `update`
        self.unlike_s = 0.0  # seconds of ticks whose window was unlike training
        self.peak_median_z = 0.0  # the largest window median so far
        self.ticks = 0
        self.first_unlike_tick: int | None = None  # `ticks` when it was first unlike training

    def reset(self) -> None:
        """Forget the window (a new run); the seconds unlike training, the peak median and
        the tick counts are kept."""
        self._window.clear()
        self._median = None

    def update(self, observation: np.ndarray) -> None:
        """Take one tick's observation, (n,); the window's median is computed here, once."""
        z = np.abs(np.asarray(observation, float).ravel() - self.mean) / self.std
        k = int(np.argmax(z))
        self._window.append((float(z[k]), k))
        self.ticks += 1
        if len(self._window) < (self._window.maxlen or 0):
            return  # a few ticks' median is as noisy as one tick's
        self._median = float(np.median([largest for largest, _ in self._window]))
        self.peak_median_z = max(self.peak_median_z, self._median)
        if self._median > self.threshold:
            self.unlike_s += self.period_s
            if self.first_unlike_tick is None:
                self.first_unlike_tick = self.ticks

    @property
    def median_z(self) -> float | None:
        """The window's median of each tick's largest |z|; None until the window is full."""
        return self._median

    @property
    def unlike_training(self) -> bool:
        return self._median is not None and self._median > self.threshold

    def summary(self) -> dict:
        """For status and reports: the window's median largest |z| (None until 2 s of ticks),
        whether that is unlike training, the input furthest out in the window and its |z|, the
        threshold, the seconds so far unlike training and the largest window median so far."""
        common = {"threshold": self.threshold, "unlike_s": round(self.unlike_s, 2),
                  "peak_median_z": round(self.peak_median_z, 2)}
        if not self._window:
            return {"median_z": None, "unlike_training": False, "worst_input": None,
                    "worst_z": None, **common}
        z, k = max(self._window)
        median = self._median
        return {"median_z": None if median is None else round(median, 2),
                "unlike_training": self.unlike_training, "worst_input": self.names[k],
                "worst_z": round(z, 1), **common}
