"""One training episode: a motion streamed into the server's own loop, DAgger inside it.

The loop is the product's (`TeleopLoop`, lock-step on simulated time, free base, policy
`loco-ik`: its gains, the feedforward PD law at the deployment eta, gravity and coupling
compensation on the arms, the 1 s auto-calibration and 2 s soft engage). Its policy is then
replaced by a `DaggerPolicy` around the very `loco-ik` it built, so the expert's gains and masks
stay in force; the student is trained with these, and its file names them
(policies/training/student_policy.py).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from policies.base import RobotState
from policies.errors import PolicyError
from policies.locomotion import HOLOSOMA_DEFAULT_POSE
from policies.training.config import TrainCfg
from policies.training.dagger import DaggerPolicy
from policies.training.delayed_stream import DelayedStream
from policies.training.expert import FutureTargets, targets_to_action
from policies.training.motions import MotionSource
from policies.training.randomisation import PrivateModel, SensorNoise, TargetDisturbance
from policies.training.student_policy import StudentPolicy
from sim import g1

__all__ = ["EpisodeResult", "TrainingSetup", "make_loop", "run_episode", "training_setup"]

STREAM_HZ = 120.0
EXPERT = "loco-ik"
ARM_ACTION_SCALE = 1.0  # IK arm targets lie radians from the default; legs use the net's 0.25
LEG_ACTION_SCALE = 0.25


def make_loop(cfg: TrainCfg, stream, policy: str = EXPERT, fallback_policy: str | None = None):
    """The lock-step loop of an episode (or of an evaluation, with `policy`, and the loop's
    `fallback_policy` if given)."""
    from server.io.ingest import FrameStore
    from server.loop.teleop_loop import LoopCfg, TeleopLoop

    loop_cfg = LoopCfg(realtime=False, policy=policy, timestep=cfg.timestep, eta=cfg.eta,
                       omega_n=cfg.omega_n, fallback_policy=fallback_policy)
    return TeleopLoop(loop_cfg, FrameStore(stale_after_s=loop_cfg.safety.stale_after_s),
                      stream=stream)


def expert_setup(expert, cfg: TrainCfg) -> None:
    """Configure the `loco-ik` the loop built as the expert (its own LocoIKCfg instance):
    without `cfg.expert_feedback` its command is the operator's velocity alone."""
    if not cfg.expert_feedback:
        expert.cfg.position_gain = expert.cfg.yaw_gain = expert.cfg.integral_gain = 0.0


def expert_command_settings(cfg: TrainCfg) -> dict:
    """The expert's command settings (`policies.gait_observer.GAIT_FIELDS`) as `expert_setup`
    leaves them: what a gait student's own `GaitObserver` must run to see the expert's clock."""
    from types import SimpleNamespace

    from policies.gait_observer import GAIT_FIELDS
    from policies.loco_ik import LocoIKCfg

    expert = SimpleNamespace(cfg=LocoIKCfg())
    expert_setup(expert, cfg)
    return {name: float(getattr(expert.cfg, name)) for name in GAIT_FIELDS}


@dataclass(frozen=True)
class TrainingSetup:
    """What the student's file must say about the loop it is trained in.

    Attributes:
        joint_names: The model's 29 joints.
        default_pose: (29,) targets at zero action: the locomotion net's default [rad].
        action_scale: (29,) radians per unit action.
        kp, kd: (29,) the gains in force in the loop [N m/rad], [N m s/rad].
        feedforward_joints: Joints the velocity feedforward acts on (the expert's mask).
        gravity_joints: Joints with gravity and coupling compensation (the expert's arms).
        policy_rate_hz: The loop's policy rate [Hz].
    """

    joint_names: tuple[str, ...]
    default_pose: np.ndarray
    action_scale: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    feedforward_joints: tuple[str, ...]
    gravity_joints: tuple[str, ...]
    policy_rate_hz: float


def training_setup(cfg: TrainCfg) -> TrainingSetup:
    """Build one loop with the expert and read its gains and masks."""
    from server.operators.streams import SyntheticStream
    from server.operators.synthetic_operator import SyntheticOperator

    loop = make_loop(cfg, SyntheticStream(SyntheticOperator(), rate_hz=STREAM_HZ))
    expert = loop.policy
    names = tuple(loop.sim.joint_names)
    kp, kd, _eta = loop.gains.compute(loop.tuning)
    feedforward = expert.feedforward_mask
    ff = (names if feedforward is None
          else tuple(n for n, m in zip(names, feedforward, strict=True) if m))
    arms = np.array([g1.joint_group(n) == "arms" for n in names])
    # loco-ik asks for gravity (and so coupling) compensation on its arms; DaggerPolicy checks
    # every tick that the expert's mask is this one.
    gravity = tuple(n for n, m in zip(names, arms, strict=True) if m)
    return TrainingSetup(
        joint_names=names, default_pose=loop.sim.pose_vector(HOLOSOMA_DEFAULT_POSE),
        action_scale=np.where(arms, ARM_ACTION_SCALE, LEG_ACTION_SCALE), kp=kp.copy(),
        kd=kd.copy(), feedforward_joints=ff, gravity_joints=gravity,
        policy_rate_hz=1.0 / loop.cfg.policy_period_s)


@dataclass
class EpisodeResult:
    """Attributes:
    motion: The motion's name.
    simulated_s: Simulated time it ran [s] (less than asked if the robot fell).
    fell: The pelvis went below the fall height.
    pelvis_min_m: Lowest pelvis height [m].
    observations: (N, obs_size) what the student saw (noisy).
    labels: (N, 29) the expert's raw actions at those states.
    student_fraction: Share of ticks in which the student acted.
    wall_s: Wall time [s].
    randomisation: The physical parameters drawn.
    """

    motion: str
    simulated_s: float
    fell: bool
    pelvis_min_m: float
    observations: np.ndarray
    labels: np.ndarray
    student_fraction: float
    wall_s: float
    randomisation: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {"motion": self.motion, "simulated_s": round(self.simulated_s, 2),
                "fell": self.fell, "pelvis_min_m": round(self.pelvis_min_m, 3),
                "samples": len(self.labels),
                "student_fraction": round(self.student_fraction, 3),
                "wall_s": round(self.wall_s, 2), **self.randomisation}


class Episodes:
    """Runs episodes with one private model copy for the randomised physics.

    Args:
        cfg: The run.
        setup: The loop's gains and masks (`training_setup`).
    """

    def __init__(self, cfg: TrainCfg, setup: TrainingSetup):
        self.cfg, self.setup = cfg, setup
        self._private: PrivateModel | None = None
        self.to_action = targets_to_action(setup.default_pose, setup.action_scale)

    def run(self, source: MotionSource, student: StudentPolicy, beta: float,
            rng: np.random.Generator, progress: bool = False, randomise: bool = True,
            keep_inputs: bool = False, listener=None
            ) -> tuple[EpisodeResult, DaggerPolicy, object]:
        """One episode of `source`; returns its result, the DaggerPolicy and the loop.

        `randomise` False plays the motion's defaults on the nominal robot without noise,
        disturbance or delay; `listener` gets the loop's TickRecord of every tick.

        Raises:
            PolicyError: The expert or the student raised inside the loop (the loop would
                count it and carry on; a training run must not).
        """
        from server.operators.streams import SyntheticStream

        cfg, dr = self.cfg, self.cfg.randomisation
        operator = source.operator(rng if randomise else None, dr.body_height_m,
                                   dr.reference_wobble, dr.reference_twist,
                                   dr.reference_swing, dr.reference_facing,
                                   dr.reference_limbs)
        duration = source.duration_s(operator, cfg.episode_s)
        stream: SyntheticStream | DelayedStream = SyntheticStream(operator, source="synthetic",
                                                                  rate_hz=STREAM_HZ)
        if randomise and dr.stream_delay_max_s > 0:
            stream = DelayedStream(stream, dr.stream_delay_max_s, rng)
        loop = make_loop(cfg, stream)
        expert_setup(loop.policy, cfg)
        drawn: dict = {}
        if randomise and (dr.mass_scale > 0 or dr.friction_scale > 0):
            if self._private is None:
                self._private = PrivateModel(loop.sim.model)
            drawn = self._private.draw(dr, rng)
            self._private.install(loop.sim)
        noise = SensorNoise(dr, rng) if randomise else (lambda state: state)
        disturbance = (TargetDisturbance(dr.disturbance_rad, dr.disturbance_tau_s,
                                         loop.cfg.policy_period_s, len(self.setup.joint_names),
                                         rng)
                       if randomise and dr.disturbance_rad > 0 else None)
        dagger = DaggerPolicy(loop.policy, student, FutureTargets(loop, operator, cfg.horizon_s),
                              self.to_action, beta, noise, rng, keep_inputs=keep_inputs,
                              disturbance=disturbance)
        mask = dagger.expert.feedforward_mask
        if mask is not None and not np.array_equal(
                mask, np.isin(self.setup.joint_names, self.setup.feedforward_joints)):
            raise PolicyError("the expert's feedforward joints are not the student's")
        loop.policy = dagger
        if listener is not None:
            loop.listeners.append(listener)
        dagger.reset(RobotState.from_sim(loop.sim), loop.default_pose)
        ticks = round(duration / loop.cfg.policy_period_s)
        fell = False
        start = time.perf_counter()
        for _ in tqdm(range(ticks), desc=f"  {source.name}", disable=not progress,
                      file=sys.stderr, leave=False):
            loop.tick()
            if loop.policy_errors:
                raise PolicyError(f"episode {source.name}: {loop.last_policy_error}")
            if loop.pelvis_height_min_m < cfg.fall_height_m:
                fell = True
                break
        acted = np.array(dagger.student_acted, bool)
        result = EpisodeResult(
            motion=source.name, simulated_s=loop.ticks * loop.cfg.policy_period_s, fell=fell,
            pelvis_min_m=float(loop.pelvis_height_min_m),
            observations=np.array(dagger.observations, np.float32).reshape(
                -1, student.checkpoint.layout.size),
            labels=np.array(dagger.labels, np.float32).reshape(-1, 29),
            student_fraction=float(acted.mean()) if acted.size else 0.0,
            wall_s=time.perf_counter() - start, randomisation=drawn)
        return result, dagger, loop


def run_episode(cfg: TrainCfg, setup: TrainingSetup, source: MotionSource,
                student: StudentPolicy, beta: float, rng: np.random.Generator,
                **kwargs) -> tuple[EpisodeResult, DaggerPolicy, object]:
    """One episode without a shared model copy (tests; `Episodes.run` for a run)."""
    return Episodes(cfg, setup).run(source, student, beta, rng, **kwargs)
