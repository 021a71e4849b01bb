"""What a training run does: `TrainCfg` (the full run) and `quick_cfg` (the CI variant).

The command line (`extremcontrol train student`, server/cli/train_command.py) generates its
options from these fields, so each setting is declared once, here, with its help text.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

from server.operators.synthetic_operator import MOTIONS

__all__ = ["QuickTrainCfg", "RandomisationCfg", "TrainCfg", "quick_cfg"]

#: The synthetic operator's motions; the full run trains on all of them.
ALL_SYNTHETIC: tuple[str, ...] = tuple(MOTIONS)


#: The DeepMimic clips of docs/scripts/deepmimic_clips.py: held out by default, never trained on.
DEEPMIMIC_CLIPS: tuple[str, ...] = ("deepmimic_walk", "deepmimic_dance_a", "deepmimic_dance_b",
                                    "deepmimic_punch", "deepmimic_kick", "deepmimic_spin")


@dataclass(kw_only=True)
class RandomisationCfg:
    """Light domain randomisation, drawn afresh for every episode.

    Attributes:
        mass_scale: Each body's mass and inertia is scaled by a factor in [1 - m, 1 + m] (a
            private copy of the model: the shared one is never written).
        friction_scale: All geoms' sliding friction scaled by one factor in [1 - f, 1 + f].
        joint_pos_noise_rad: Gaussian noise on the measured joint angles [rad] (std); the
            expert and the student both see the noisy state.
        joint_vel_noise_radps: Gaussian noise on the measured joint velocities [rad/s] (std).
        gyro_noise_radps: Gaussian noise on the measured pelvis angular velocity [rad/s] (std).
        rotation_noise: Angle of a random rotation of the measured pelvis orientation, per
            axis [rad] (std).
        disturbance_rad: Standard deviation of correlated offsets on the applied joint
            targets [rad] (not on the labels): the robot strays and the expert's labels show
            the way back (DART).
        disturbance_tau_s: Their correlation time [s].
        stream_delay_max_s: Each operator message arrives late by up to this (uniform, in
            order) [s]: the frame the loop sees at a tick is older by a varying amount.
        body_height_m: Range of the synthetic operator's stature [m].
        reference_wobble: Scale of the roll and pitch given to the synthetic operator's pelvis,
            torso and feet (`policies.training.reference_wobble.draw_wobble`: at 1, up to
            0.12 rad on the trunk, 0.2 rad roll and 0.5 rad pitch on the feet, 0.3-2 Hz); a
            person has them, the synthetic operator does not, and the expert reads none of them
            (0: none; 1.5, the default, trained the shipped student).
        reference_twist: Scale of the wobble's turns about the vertical, sideways torso lean and
            deeper pelvis bend (`draw_wobble`'s `twist`: at 1, feet turn up to 0.35 rad from
            the heading; 0: none; 1.5, the default, trained the shipped student).
        reference_swing: Largest swing of the whole synthetic operator about the vertical
            through its pelvis, back and forth at 0.1-0.35 Hz (`draw_wobble`'s `swing`) [rad];
            0: none; 1.2, the default, trained the shipped student.
        reference_facing: Largest constant turn of the whole synthetic operator from the way
            it moves (`draw_wobble`'s `facing`, uniform in ±this, turned in after calibration
            at up to 1.5 rad/s) [rad, at most π]: a walk becomes a walk backwards or
            sideways. 0: none; π, the default, trained the shipped student.
        reference_limbs: Scale in [0, 1] of the hands' and feet's moves off the synthetic
            motion (`draw_wobble`'s `limbs`, `draw_limbs`: arms turned about the shoulders down
            to hanging and up above the head, elbows bent, hands rolled, feet kicking up to
            0.9 m at 1). 0, the default: none (the shipped student was trained without).
    """

    mass_scale: float = 0.05
    friction_scale: float = 0.2
    joint_pos_noise_rad: float = 0.01
    joint_vel_noise_radps: float = 0.15
    gyro_noise_radps: float = 0.05
    rotation_noise: float = 0.01
    disturbance_rad: float = 0.05
    disturbance_tau_s: float = 0.2
    stream_delay_max_s: float = 0.03
    body_height_m: tuple[float, float] = (1.55, 1.90)
    reference_wobble: float = 1.5
    reference_twist: float = 1.5
    reference_swing: float = 1.2
    reference_facing: float = math.pi
    reference_limbs: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.reference_wobble <= 1.6:
            raise ValueError(f"reference_wobble must be within [0, 1.6], got "
                             f"{self.reference_wobble}")
        if not 0.0 <= self.reference_twist <= 2.0:
            raise ValueError(f"reference_twist must be within [0, 2], got "
                             f"{self.reference_twist}")
        if not 0.0 <= self.reference_swing <= 1.6:
            raise ValueError(f"reference_swing must be within [0, 1.6] rad, got "
                             f"{self.reference_swing}")
        if not 0.0 <= self.reference_facing <= math.pi:
            raise ValueError(f"reference_facing must be within [0, pi] rad, got "
                             f"{self.reference_facing}")
        if not 0.0 <= self.reference_limbs <= 1.0:
            raise ValueError(f"reference_limbs must be within [0, 1], got "
                             f"{self.reference_limbs}")
        for name in ("mass_scale", "friction_scale"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be within [0, 1), got {getattr(self, name)}")
        if self.stream_delay_max_s < 0.0 or self.stream_delay_max_s > 0.2:
            raise ValueError(f"stream_delay_max_s must be within [0, 0.2] s, got "
                             f"{self.stream_delay_max_s}")
        low, high = self.body_height_m
        if not 1.0 <= low <= high <= 2.3:
            raise ValueError(f"body_height_m must be an interval within [1.0, 2.3] m, got "
                             f"{self.body_height_m}")


@dataclass(kw_only=True)
class TrainCfg:
    """Teacher -> student distillation of the `loco-ik` expert into one MLP (DAgger).

    Attributes:
        quick: The CI variant (`QuickTrainCfg`): its defaults instead, under 3 minutes (a few
            short episodes, one 10 s stays-up check).
        horizon_s: How far ahead of the student's targets the expert's are [s] (0: no
            future; the paper's robot leads its operator by about the control delay).
        expert_feedback: Keep the expert's pull towards the target pelvis position and heading
            (and its integral), as `loco-ik` runs. It reads the robot's world pose. A gait
            student sees the command that pull makes (`gait_command`, computed from the same
            pose by its own runtime), so it can correct a global drift as `loco-ik` does; the
            other layouts do not observe the world pose, and their labels would depend on
            something they cannot see. Off, the expert follows the operator's velocity alone
            and drifts (pelvis E_pos 0.69 m on 20 s of `walk`).
        iterations: DAgger iterations (iteration 0: the expert acts; then the student).
        beta_decay: Probability that the expert acts in a tick of iteration i is
            beta_decay ** i (1 in iteration 0).
        motions: Synthetic operator motions to train on (each iteration plays each once,
            with randomised speed, rate, frequency, stature and heading).
        clips: Real motion clips (OMOMO, data/clips/) to train on; None: every clip found
            there that is not held out.
        clip_variants: Episodes of each training clip per iteration, each a variant drawn
            afresh (`policies.training.clip_variants.draw_variant`: mirrored half of the time,
            0.7-1.3x as fast, 0.9-1.1x as tall, any heading), played forwards then backwards
            for `episode_s` (one pass if longer).
        held_out_clips: Clips never trained on, kept for evaluation (recorded in the
            checkpoint).
        clip_dir: Where the clips are (docs/scripts/clip_through_bridge.py fetches them).
        episode_s: Simulated length of a synthetic episode [s] (a clip plays its own length);
            the loop calibrates after 1 s and engages over 2 s, so the operator is followed
            from 3 s on.
        epochs: Passes over the aggregated data set after each iteration.
        batch_size: Samples per gradient step.
        learning_rate: Adam's step size.
        hidden: Hidden layer widths of the MLP.
        input_clip: The MLP clips its normalised inputs to ±this many standard deviations
            (None: not clipped; `StudentMLP`; 3, the default, trained the shipped student), so
            that a term the training data hardly varies (the feet's roll and pitch: flat for the
            synthetic operator) cannot drive it far outside what it learned when a new
            person's recording varies it.
        eta: Velocity feedforward ratio the student is trained (and deployed) with.
        omega_n: Natural frequency of the server's arm gains [rad/s].
        timestep: Physics step [s] (the locomotion net was trained on 5 ms).
        fall_height_m: An episode ends when the pelvis goes below this [m].
        eval_motions: Synthetic motions of the final stays-up check (the trained ONNX, by
            name, in the real loop).
        eval_s: Simulated length of each stays-up check [s].
        eval_height_m: The pelvis must stay above this in the check [m].
        minutes: Wall-clock budget: no iteration starts that would end past it [min].
        seed: Seed of every random draw (motions, randomisation, mixing, the network).
        keep_iterations: Keep the student of every iteration (`iterN.onnx`, each with its
            training entry) in `<out without .onnx>.iterations/`, to pick an earlier one by
            evaluation; otherwise they live in a temporary directory.
        out: The ONNX file to write; its training log (.train.json) and curve (.train.png)
            go beside it.
        init: A student ONNX to start from (its weights; `hidden` is then its own; the
            normalisation is taken afresh from iteration 0's data, the first layer changed to
            compute the same actions: `StudentMLP.renormalise`); "shipped":
            policies/checkpoints/student.onnx if it exists, else from scratch; None: from
            scratch. A student of another layout is carried over term by term, the terms it
            lacks entering with zero weights (`StudentMLP.on_layout`).
        observation: The student's observation layout: "extremcontrol-student-gait" (the
            targets' link velocities, and the expert's locomotion command and gait clock
            computed from the targets as the expert does: the expert steps by that clock),
            "extremcontrol-student-vel" (the velocities only) or "extremcontrol-student" (the
            paper's terms alone; docs/observation.md).
        randomisation: Domain randomisation.
    """

    quick: bool = False
    horizon_s: float = 0.05
    expert_feedback: bool = True
    iterations: int = 16
    beta_decay: float = 0.8
    motions: tuple[str, ...] = ALL_SYNTHETIC
    clips: tuple[str, ...] | None = None
    clip_variants: int = 3
    held_out_clips: tuple[str, ...] = ("sub10_largebox_049", *DEEPMIMIC_CLIPS)
    clip_dir: str = "data/clips"
    episode_s: float = 20.0
    epochs: int = 4
    batch_size: int = 512
    learning_rate: float = 1e-3
    hidden: tuple[int, ...] = (512, 256, 128)
    input_clip: float | None = 3.0
    eta: float = 0.9
    omega_n: float = 10.0
    timestep: float = 0.005
    fall_height_m: float = 0.5
    eval_motions: tuple[str, ...] = ("reciprocate", "reach", "walk", "turn")
    eval_s: float = 20.0
    eval_height_m: float = 0.6
    minutes: float = 85.0
    seed: int = 0
    keep_iterations: bool = False
    out: str = "runs/student/student.onnx"
    init: str | None = None
    observation: Literal["extremcontrol-student-gait", "extremcontrol-student-vel",
                         "extremcontrol-student"] = "extremcontrol-student-gait"
    randomisation: RandomisationCfg = field(default_factory=RandomisationCfg)

    def __post_init__(self) -> None:
        if not 0.0 <= self.horizon_s <= 0.5:
            raise ValueError(f"horizon_s must be within [0, 0.5] s, got {self.horizon_s}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be at least 1, got {self.iterations}")
        if not 0.0 <= self.beta_decay <= 1.0:
            raise ValueError(f"beta_decay must be within [0, 1], got {self.beta_decay}")
        if self.clip_variants < 1:
            raise ValueError(f"clip_variants must be at least 1, got {self.clip_variants}")
        if not self.episode_s > 0.0:
            raise ValueError(f"episode_s must be positive, got {self.episode_s}")
        if self.epochs < 1 or self.batch_size < 1 or not self.learning_rate > 0:
            raise ValueError("epochs and batch_size must be at least 1, learning_rate positive")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden must list positive widths, got {self.hidden}")
        if self.input_clip is not None and not self.input_clip > 0.0:
            raise ValueError(f"input_clip must be positive (or None), got {self.input_clip}")
        if not self.minutes > 0:
            raise ValueError(f"minutes must be positive, got {self.minutes}")
        if not self.out.endswith(".onnx"):
            raise ValueError(f"out must be an .onnx file, got {self.out!r}")
        unknown = sorted(set(self.motions) - set(ALL_SYNTHETIC)) + sorted(
            set(self.eval_motions) - set(ALL_SYNTHETIC))
        if unknown:
            raise ValueError(f"unknown motions {unknown}; choose from {', '.join(ALL_SYNTHETIC)}")
        held = set(self.held_out_clips) & set(self.clips or ())
        if held:
            raise ValueError(f"clips {sorted(held)} are held out for evaluation and cannot be "
                             "trained on")


@dataclass(kw_only=True)
class QuickTrainCfg(TrainCfg):
    """The CI variant of `TrainCfg` (same fields): under 3 minutes on two slow cores, synthetic
    motions only, 4 iterations of two 9 s episodes, one 10 s stays-up check, starting from the
    shipped student where there is one (from scratch, 3 minutes of data do not make a student
    that stands: docs/training.md)."""

    quick: bool = True
    iterations: int = 4
    motions: tuple[str, ...] = ("reciprocate", "walk")
    clips: tuple[str, ...] | None = ()
    episode_s: float = 9.0
    epochs: int = 30
    batch_size: int = 256
    hidden: tuple[int, ...] = (256, 128)
    eval_motions: tuple[str, ...] = ("reciprocate",)
    eval_s: float = 10.0
    minutes: float = 3.0
    out: str = "runs/student-quick/student.onnx"
    init: str | None = "shipped"


def quick_cfg(**changes) -> TrainCfg:
    """The CI variant (`QuickTrainCfg`); `changes` override its fields."""
    return QuickTrainCfg(**changes)


def replace(cfg: TrainCfg, **changes) -> TrainCfg:
    """`cfg` with `changes` (validated again)."""
    return dataclasses.replace(cfg, **changes)
