"""The motions a student trains on: the synthetic operator's, varied, and real OMOMO clips.

A `MotionSource` names one motion and builds an operator for an episode: an object with
`tracker_poses(t) -> (positions (k, 3), quats (k, 4))` in the world frame (the first six bodies
are the tracked links), as `server.operators.streams.SyntheticStream` renders. Synthetic motions
are drawn with a random speed, turn rate, frequency, amplitude, stature and heading; a clip
plays as `server.bench.floor_bench.ClipOperator` converts it (six SMPL-H bodies, a calibration
pose first); in training (`rng` given) each episode plays a variant of it
(`policies.training.clip_variants`: mirrored, faster or slower, scaled, turned, from a later
start, forwards then backwards).

`split_clips` finds the clips and keeps whole ones out of training: what it returns is what
the checkpoint's metadata records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from policies.training.clip_variants import ClipVariant, draw_variant
from policies.training.reference_wobble import ReferenceWobble, draw_wobble
from server.operators.synthetic_operator import MOTIONS, HumanBody, MotionCfg, SyntheticOperator

__all__ = ["ClipSplit", "MotionSource", "clip_files", "split_clips", "synthetic_operator"]

#: The clip formats `server.bench.floor_bench.ClipOperator` plays.
CLIP_SUFFIXES = (".pt", ".npz")

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class MotionSource:
    """One motion of the data set.

    Attributes:
        name: A synthetic motion (`MOTIONS`) or a clip's name.
        kind: "synthetic" or "clip".
        path: The clip's file (clips only).
    """

    name: str
    kind: str
    path: Path | None = None

    def operator(self, rng: np.random.Generator | None, body_height_m=(1.55, 1.90),
                 wobble: float = 0.0, twist: float = 0.0, swing: float = 0.0,
                 facing: float = 0.0, limbs: float = 0.0):
        """An operator for one episode; `rng` None plays the motion's defaults (evaluation: a
        clip as captured, once), else one drawn from it (a clip: a `ClipVariant`; a synthetic
        motion with `wobble`, `twist`, `swing`, `facing` or `limbs` > 0: a `ReferenceWobble`
        of them)."""
        if self.kind == "clip":
            from server.bench.floor_bench import ClipOperator

            assert self.path is not None
            if rng is None:
                return ClipOperator(self.path)
            clip = ClipOperator(self.path, ping_pong=True)
            draw = draw_variant(rng, clip.captured_s)
            clip.start_at(draw.start_s)
            return ClipVariant(clip, draw)
        operator = synthetic_operator(self.name, rng, body_height_m)
        if rng is None or max(wobble, twist, swing, facing, limbs) <= 0.0:
            return operator
        return ReferenceWobble(operator, draw_wobble(rng, wobble, twist, swing, facing, limbs))

    def duration_s(self, operator, episode_s: float) -> float:
        """How long an episode of it lasts [s]: `episode_s`; a clip played once its own
        length, one that plays on (a training variant) `episode_s` or one pass if longer."""
        if self.kind != "clip":
            return episode_s
        own = float(operator.duration_s)
        return max(episode_s, own) if operator.ping_pong else own


def synthetic_operator(motion: str, rng: np.random.Generator | None,
                       body_height_m: tuple[float, float] = (1.55, 1.90)) -> SyntheticOperator:
    """The synthetic operator doing `motion`, its parameters drawn from `rng` (None: defaults).

    Ranges: walking speed -0.3..0.8 m/s (a quarter of the walks go backwards), turn rate
    0.2..0.8 rad/s either way, frequency 0.3..0.9 Hz, hand amplitude 0.05..0.2 m, `pace` peak
    speed 0.6..1.4 m/s over legs of 2..3.5 m turning in 1.5..3 s, stature in `body_height_m`,
    any heading.
    """
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; choose from {', '.join(MOTIONS)}")
    if rng is None:
        return SyntheticOperator(HumanBody(), MotionCfg(motion=motion))  # type: ignore[arg-type]
    speed = float(rng.uniform(0.15, 0.8))
    if rng.random() < 0.25:
        speed = -float(rng.uniform(0.1, 0.3))
    cfg = MotionCfg(motion=motion,  # type: ignore[arg-type]
                    frequency_hz=float(rng.uniform(0.3, 0.9)),
                    amplitude_m=float(rng.uniform(0.05, 0.2)), speed_mps=speed,
                    yaw_rate=float(rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 0.8)),
                    start_yaw=float(rng.uniform(-math.pi, math.pi)),
                    pace_speed_mps=float(rng.uniform(0.6, 1.4)),
                    pace_length_m=float(rng.uniform(2.0, 3.5)),
                    pace_turn_s=float(rng.uniform(1.5, 3.0)))
    return SyntheticOperator(HumanBody(height_m=float(rng.uniform(*body_height_m))), cfg)


@dataclass(frozen=True)
class ClipSplit:
    """Attributes:
    train: Clips trained on.
    held_out: Clips found and kept for evaluation only.
    missing: Clips asked for (to train on or to hold out) that are not in the clip folder.
    """

    train: tuple[MotionSource, ...]
    held_out: tuple[MotionSource, ...]
    missing: tuple[str, ...]

    def describe(self) -> dict:
        return {"train": [c.name for c in self.train],
                "held_out": [c.name for c in self.held_out], "missing": list(self.missing)}


def clip_files(folder: Path) -> dict[str, Path]:
    """Clip name -> file, for every clip in `folder` (none if it does not exist).

    Raises:
        ValueError: Two files of one name (`a.pt` and `a.npz`).
    """
    found: dict[str, Path] = {}
    if not folder.is_dir():
        return found
    for path in sorted(folder.iterdir()):
        if path.suffix not in CLIP_SUFFIXES or path.name.endswith(".partial.npz"):
            continue
        if path.stem in found:
            raise ValueError(f"two clips named {path.stem!r} in {folder}: "
                             f"{found[path.stem].name} and {path.name}")
        found[path.stem] = path
    return found


def split_clips(clip_dir: str | Path, clips: tuple[str, ...] | None,
                held_out: tuple[str, ...]) -> ClipSplit:
    """The clips of `clip_dir` (OMOMO `.pt` tensors and six-link `.npz` files, such as the
    DeepMimic clips of `server.operators.deepmimic`), split into trained and held out.

    Args:
        clip_dir: The folder (relative paths are from the repository root).
        clips: Clips to train on; None: every clip found that is not held out.
        held_out: Clips never trained on.

    Raises:
        ValueError: A clip both trained on and held out.
    """
    folder = Path(clip_dir)
    folder = folder if folder.is_absolute() else ROOT / folder
    found = clip_files(folder)
    both = sorted(set(clips or ()) & set(held_out))
    if both:
        raise ValueError(f"clips {both} cannot be both trained on and held out")
    wanted = [c for c in found if c not in held_out] if clips is None else list(clips)
    missing = tuple(c for c in (*wanted, *held_out) if c not in found)
    return ClipSplit(
        train=tuple(MotionSource(c, "clip", found[c]) for c in wanted if c in found),
        held_out=tuple(MotionSource(c, "clip", found[c]) for c in held_out if c in found),
        missing=missing)
