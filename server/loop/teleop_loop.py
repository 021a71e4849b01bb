"""The real-time loop: it owns the simulation and runs mapping → policy → feedforward PD → MuJoCo.

One thread runs it. Every policy tick (default 50 Hz) it drains the command queue, takes the
active source's newest valid frame, maps it, runs the policy, installs the new joint targets, and
steps the physics `decimation` times with the PD law (plus gravity torque where the policy asks)
every step. Then it publishes an immutable Snapshot and hands a TickRecord to listeners.
Commands that need the file system, the network or a child process, or that rebuild the
simulation, are prepared on a worker thread and only swapped in at the top of a later tick
(server/loop/command_handling.py), so no client can stall the loop.

Two clocks. Real time paces ticks on absolute deadlines (`start + k·Δt`), counts ticks that end
after their next deadline, and re-anchors after a stall longer than `max_catchup_s` (counted)
instead of racing to catch up. Lock-step (`realtime=False`) runs on simulated time as fast as the
CPU allows: the loop pumps its own stream (synthetic or replay) up to the tick's time through the
same encode → decode → validate path as zenoh, so results are deterministic.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from controller.calibration import MappingCalibration, RobotCalibrationPose
from controller.engage import EngageBlend
from controller.errors import CalibrationError
from controller.mapping import CartesianMapping
from controller.pd import pd_torque, target_velocity
from controller.pose_check import STILL_WINDOW_S
from controller.prediction import predict_links
from controller.quaternion import quat_from_yaw, quat_mul, quat_to_matrix, yaw_of
from controller.tracking import link_errors
from policies.base import Policy, PolicyInput, RobotState
from server.errors import ServerError
from server.io.frames import PoseFrame
from server.loop import commands as cmd
from server.loop.calibration_store import CalibrationStore
from server.loop.command_handling import LoopCommands
from server.loop.latency import LatencyTracker
from server.loop.policy_building import make_policy, policy_base_mode
from server.loop.pose_window import PoseWindow
from server.loop.safety import SafetyCfg, SafetyMonitor
from server.loop.snapshot import Snapshot
from server.loop.status import LoopStatus
from server.loop.stream_rate import MAX_SPAN_S, StreamHistory, TargetHistory, TargetJacobians
from server.loop.tick_record import TickRecord
from server.loop.timing import STAGES, StageTimes
from server.loop.tuning import JointGains, Tuning, updated
from sim import g1
from sim.calibration_pose import robot_calibration_pose, standing_link_poses
from sim.model import G1ModelCfg
from sim.scenes import THROW_SPEED_MPS, SceneStatus, check_throw_speed, scene_spec
from sim.simulation import G1Sim


@dataclass(kw_only=True)
class LoopCfg:
    """The loop: physics and policy rates, the policy, the source, gains and feedforward.

    Attributes:
        timestep: Physics step dt_sim [s]; the PD law runs every step.
        policy_hz: Policy rate [Hz]; the decimation is 1 / (policy_hz · timestep).
        policy: The policy, by its registered name (policies/policy_registry.py): "ik", "loco-ik" or
            "checkpoint:PATH".
        base_mode: Override the policy's base mode ("free", "fixed", "harness").
        source: The operator source whose frames drive the robot
            (server/operators/source_registry.py): "synthetic", "replay:FILE" or the id of a
            source published over zenoh.
        omega_n: Natural frequency of the gains [rad/s].
        zeta: Damping ratio of the gains.
        eta: Feedforward ratio of the directly driven joints (all groups).
        eta_indirect: Feedforward ratio of the indirect drives (0 as in the paper).
        gravity_compensation: Add the model's gravity torque where the policy asks for it.
        coupling_compensation: Add the model's inertial coupling torque where the policy asks
            for gravity compensation: (M(q) - diag(M_eff)) times the accelerations the per-joint
            PD law commands, so each joint responds as the single-joint H(s) despite the arm's
            off-diagonal inertia (an IK policy cannot lead its targets the way a learned policy
            does).
        realtime: Pace on the wall clock; False is lock-step.
        auto_calibrate_after_s: Calibrate this long after the source's first frame [s] (the
            operator starts in the calibration pose), on the mean of the last 0.5 s of frames
            (or of all of them when sooner) if the operator held still and in the pose in it;
            else try again as long after; None waits for a Calibrate command.
        gains_file: Effective inertias M_eff per joint (`extremcontrol calibrate-impedance`);
            the shipped ω_n = 10 calibration if None. kp = M_eff ω_n², kd = 2 ζ M_eff ω_n at
            any ω_n (M_eff does not depend on ω_n on this model: docs/dynamics.md).
        max_catchup_s: A real-time stall longer than this re-anchors the clock [s].
        latency_window_s: Window of the rolling latency estimates [s].
        engage_s: Soft engage (controller/engage.py): after calibration, Resume or a source
            switch, the link targets travel from the robot's pose to the operator's mapped pose
            over this long [s], the velocity feedforward faded in with them; 0 engages at once.
        engage_gate_m: Resume is refused while either mapped hand is further than this from the
            robot's [m], unless the operator confirms (`Resume(confirm=True)`).
        fallback_policy: A policy (e.g. "loco-ik") that takes over, in the same simulation and
            without a pause, when the running policy's inputs become unlike its training
            (a student's `input_range`, policies/input_range.py): built beside the student,
            swapped in before the policy acts on the tick after the read-out first flags, its
            first targets without feedforward velocity, reported in status and the report
            (`handover`). None (the default): no handover. Once: switch back with a policy
            command.
        target_velocity: Where the feedforward velocity q̇_t comes from: "stream" (the
            default), the joint targets' velocity at the newest operator sample (a quadratic
            through the last three targets on their samples' capture times; measured 2.7 ms less
            end to end than "backward" at 50 Hz with no loss of tracking, `bench floor`);
            "backward", the difference of consecutive joint targets over the policy period (it
            reaches the PD law a whole period late; the default before); "jacobian", the mapped
            link targets' velocity at the newest sample (fitted through the stream's last 3
            frames) as joint velocities, q̇_t = J⁺ v at the targets' configuration (it leads
            and costs tracking accuracy). See docs/latency.md.
        predict_s: Prediction horizon [s], within [0, 0.5]: the mapped link targets are
            extrapolated this far beyond the newest sample at the stream's velocity
            (controller/prediction.py), which cancels as much delay on smooth motion and
            overshoots where it turns; 0 is off. Tracking errors stay measured against the
            unpredicted targets.
        scene: The task scene (sim/scenes.py): "none", "box", "paddle", "catch" or "kick";
            its objects' state and success go into every tick record.
        throw_speed_mps: Horizontal speed of the `catch` scene's throws [m/s].
        safety: Stale-stream handling.
    """

    timestep: float = 0.001
    policy_hz: float = 50.0
    policy: str = "ik"
    base_mode: str | None = None
    source: str = "synthetic"
    omega_n: float = 10.0
    zeta: float = 1.0
    eta: float = 0.9
    eta_indirect: float = 0.0
    gravity_compensation: bool = True
    coupling_compensation: bool = True
    realtime: bool = True
    auto_calibrate_after_s: float | None = 1.0
    gains_file: str | None = None
    max_catchup_s: float = 0.25
    latency_window_s: float = 10.0
    engage_s: float = 2.0
    engage_gate_m: float = 0.35
    fallback_policy: str | None = None
    target_velocity: Literal["backward", "stream", "jacobian"] = "stream"
    predict_s: float = 0.0
    scene: str = "none"
    throw_speed_mps: float = THROW_SPEED_MPS
    safety: SafetyCfg = field(default_factory=SafetyCfg)

    def __post_init__(self) -> None:
        scene_spec(self.scene)  # SimError names the scenes
        check_throw_speed(self.throw_speed_mps)
        if self.target_velocity not in ("backward", "stream", "jacobian"):
            raise ValueError(f"target_velocity must be 'backward', 'stream' or 'jacobian', got "
                             f"{self.target_velocity!r}")
        if not 0.0 <= self.predict_s <= 0.5:
            raise ValueError(f"predict_s must be within [0, 0.5] s, got {self.predict_s}")

    @property
    def uses_stream_rate(self) -> bool:
        """Whether an option needs the stream's link velocities (`predict_s`, "jacobian")."""
        return self.target_velocity == "jacobian" or self.predict_s > 0.0

    @property
    def decimation(self) -> int:
        return max(1, round(1.0 / (self.policy_hz * self.timestep)))

    @property
    def policy_period_s(self) -> float:
        return self.decimation * self.timestep


TickListener = Callable[[TickRecord], None]


@dataclass
class _Built:
    """A simulation and policy prepared off the loop thread (`TeleopLoop._prepare_build`)."""

    name: str
    sim: G1Sim
    scene: str
    base_mode: str
    policy: Policy
    gains: JointGains
    default_pose: np.ndarray
    stand_pelvis: tuple[np.ndarray, np.ndarray]
    arms: np.ndarray
    robot_pose: RobotCalibrationPose
    standing_links: tuple[np.ndarray, np.ndarray]
    fallback: tuple[Policy, JointGains] | None = None


class TeleopLoop(LoopCommands, LoopStatus):
    """Args:
    cfg: Loop configuration.
    store: The FrameStore that ingestion fills (zenoh) or the loop pumps (lock-step).
    stream: Lock-step source: an object with `payloads_until(t_s)`; None in real time.
    calibrations: Where calibrations are saved and loaded.
    inertia: (29,) effective inertias for the gains, overriding `cfg.gains_file`.
    """

    def __init__(self, cfg: LoopCfg, store, stream=None,
                 calibrations: CalibrationStore | None = None,
                 inertia: np.ndarray | None = None):
        self.cfg = cfg
        self.store = store
        self.stream = stream
        self.calibrations = calibrations
        self.commands = cmd.CommandQueue()
        self.listeners: list[TickListener] = []
        # Set by the runtime that owns the synthetic operator: motion name -> result dict.
        self.motion_handler: Callable[[str], dict] | None = None
        # Handlers that other parts (the recorder) register for their command types; they run in
        # the loop thread like every command.
        self.command_handlers: dict[type, Callable[[cmd.Command], dict]] = {}
        # The same for commands that need the disk or the network: the handler returns a
        # cmd.Deferred (it runs in the loop thread before the command is claimed and must
        # change nothing); its steps run as command_handling.LoopCommands describes.
        self.deferred_handlers: dict[type, Callable[[cmd.Command], cmd.Deferred]] = {}
        # Set by the runtime: replay file path -> (the source id its stream publishes as, a
        # start() that starts publishing it), or just the id of a stream already started.
        # Called on a worker thread (it reads the file); start() in the loop thread.
        self.source_handler: Callable[[str], object] | None = None
        self.replay_supported = False
        self.recordings = None
        # Extra status entries (e.g. "recording"), each computed when status is built.
        self.status_extras: dict[str, Callable[[], object]] = {}
        self.source = cfg.source
        self.scene_name = cfg.scene
        self.throw_speed_mps = cfg.throw_speed_mps
        self.scene_status = SceneStatus(cfg.scene)
        self.timing = StageTimes(stages=(*STAGES, "sample_to_targets"))
        self.tuning = updated(Tuning(policy_period_s=cfg.policy_period_s), omega_n=cfg.omega_n,
                              zeta=cfg.zeta, eta=cfg.eta, eta_indirect=cfg.eta_indirect)
        self.safety = SafetyMonitor(cfg.safety)
        self.calibration: MappingCalibration | None = None
        self.calibration_name: str | None = None
        self.calibration_origin: dict | None = None  # when and from what it calibrated
        self.calibration_error = ""
        self._mapping: CartesianMapping | None = None
        self._inertia = inertia
        self.ticks = 0
        self.calibrated_at_s: float | None = None
        self.pelvis_height_min_m = float("inf")
        self.deadline_misses = 0
        self._engage: EngageBlend | None = None
        self._engage_pending = True
        self._engaged_state = "waiting"
        self.engage_progress = 1.0  # s of the soft engage (1: engaged)
        self.stalls = 0
        self.run_wall_s = 0.0
        self.run_sim_s = 0.0
        self._status_dirty = True
        self.policy_errors = 0
        self.listener_errors = 0
        self.last_policy_error = ""
        self.last_listener_error = ""
        self._anchor_ns = time.monotonic_ns() if cfg.realtime else 0
        # Commands whose work runs off the loop thread (cmd.Deferred), oldest first, and the
        # wall time the loop spent applying commands in the ticks that applied any [ms].
        self._in_flight: list = []
        self._retired: list = []  # replaced simulations and policies, freed between ticks
        self.command_times_ms: deque[float] = deque(maxlen=512)
        self.command_time_max_ms = 0.0
        self.commands_applied = 0
        # The stream-rate options' frame history, filled by a tap as frames arrive.
        self._history: StreamHistory | None = None
        self._jacobians: TargetJacobians | None = None
        self._rates: tuple[np.ndarray, np.ndarray] | None = None  # this tick's link velocities
        self._targets_history = (TargetHistory(max_span_s=max(MAX_SPAN_S,
                                                              3.5 * cfg.policy_period_s))
                                 if cfg.target_velocity == "stream" else None)
        self._tick_frame: PoseFrame | None = None  # the frame this tick's targets come from
        if cfg.uses_stream_rate:
            self._history = StreamHistory()
            self._history.follow(self.source)
            store.add_tap(self._history.tap)
        self._build(cfg.policy)
        self._snapshot = self._make_snapshot(None, None, None)

    # ------------------------------------------------------------------ construction
    def _build(self, policy_name: str) -> None:
        """(Re)build the simulation and policy for `policy_name` in the calling thread (at
        construction; a running loop prepares off its thread instead, see `_prepare_build`)."""
        self._install_build(self._prepare_build(policy_name))

    def _prepare_build(self, policy_name: str, scene: str | None = None) -> _Built:
        """Build the simulation (with `scene`, default the one in force) and policy for
        `policy_name`; the robot starts standing, the scene's objects at their start.

        Pure construction that reads only the configuration and changes nothing of the loop, so
        it runs on a worker thread while the loop ticks (it opens checkpoints and gains files
        and compiles the model: far more than a tick). Everything is built and checked here,
        so a policy that cannot run here (wrong rate, unusable checkpoint) changes nothing.
        """
        base_mode = self.cfg.base_mode or policy_base_mode(policy_name)
        scene = scene or self.scene_name
        sim = G1Sim(G1ModelCfg(base_mode=base_mode, timestep=self.cfg.timestep, scene=scene))
        sim.scene.throw_speed_mps = self.throw_speed_mps
        policy: Policy = make_policy(policy_name, sim)
        period = getattr(policy, "required_period_s", None)
        if period is not None and abs(period - self.cfg.policy_period_s) > 1e-3 * period:
            raise ServerError(f"policy {policy.name} runs at {1 / period:g} Hz, not "
                              f"{self.cfg.policy_hz:g} Hz: pass --policy-hz {1 / period:g}")
        inertia = (self._inertia if self._inertia is not None
                   else calibrated_inertia(self.cfg.gains_file, sim.joint_names))

        def gains_of(policy: Policy) -> JointGains:
            gains = JointGains(sim.joint_names, inertia)
            gains.own(policy.gains, policy.gain_mask)
            gains.feedforward_mask = getattr(policy, "feedforward_mask", None)
            return gains

        fallback = None
        name = self.cfg.fallback_policy
        fallback_base = policy_base_mode(name) if name else None  # an unknown name: refused now
        if name and name != policy_name and getattr(policy, "input_range", None) is not None:
            if fallback_base != base_mode:
                raise ServerError(f"fallback policy {name} needs the {fallback_base} "
                                  f"base, {policy.name} runs on {base_mode}")
            backup = make_policy(name, sim)
            fallback = (backup, gains_of(backup))
        arms = np.array([g1.joint_group(n) == "arms" for n in sim.joint_names])
        return _Built(name=policy_name, sim=sim, scene=scene, base_mode=base_mode, policy=policy,
                      gains=gains_of(policy), default_pose=sim.pose_vector(g1.STANDING_POSE),
                      stand_pelvis=sim.pelvis_pose(), arms=arms,
                      robot_pose=robot_calibration_pose(), standing_links=standing_link_poses(),
                      fallback=fallback)

    def _install_build(self, built: _Built) -> None:
        """Swap a prepared simulation and policy in (the loop thread, at the top of a tick).

        Simulated time carries on across a rebuild, so the clocks that depend on it (safe hold,
        latency) stay valid; the gains follow the tuning in force now.
        """
        sim = built.sim
        kp, kd, eta = built.gains.compute(self.tuning)
        retired: list = []
        if hasattr(self, "sim"):
            sim.data.time = self.sim.data.time
            retired = [self.sim, self.policy, self.gains, self.latency]

        self.sim, self.base_mode, self.policy, self.gains = (sim, built.base_mode, built.policy,
                                                             built.gains)
        self.scene_name = built.scene
        self.scene_status = SceneStatus(built.scene, attempts=sim.scene.attempts)
        self._kp, self._kd, self._eta = kp, kd, eta
        self.robot_pose = built.robot_pose
        self.default_pose = built.default_pose
        self._standing_links = built.standing_links
        self._last_targets = None
        if self._targets_history is not None:
            self._targets_history.clear()  # another policy's targets are not this one's
        self._stand_pelvis = built.stand_pelvis
        self._coupling = np.zeros((29, 29))
        self._kd_scale = 1.0
        # A new simulation starts standing: engage softly onto the operator again.
        self._engage, self._engage_pending, self.engage_progress = None, True, 1.0
        self._frozen: np.ndarray | None = None
        self._q_target = self.default_pose.copy()
        self._qd_target = np.zeros(29)
        self._gravity_mask = np.ones(29, bool)
        # A predicting loop's robot may lead its operator: search negative lags that far too.
        self.latency = LatencyTracker(built.arms, tick_hz=self.cfg.policy_hz,
                                      min_lag_s=-self.cfg.predict_s)
        if self.cfg.target_velocity == "jacobian":
            self._jacobians = TargetJacobians(sim.model)
        self._tracking_sum = np.zeros((3, 6))
        self._tracking_count = 0
        self._recent_errors: list[np.ndarray] = []
        self._last_seq: tuple[str, int] | None = None
        self.pose_window = PoseWindow()
        self._first_capture_ns: int | None = None
        self._latest_estimates: dict[str, Any] = {"e2e_ms": None, "control_delay_ms": None,
                                                  "estimates": None}
        self.policy.reset(self._robot_state(), self.default_pose)
        self._policy_name = built.name
        self._fallback = built.fallback
        self.handover: dict | None = None
        self._fresh_targets = False
        # Freeing the old model, data and policy takes 10-25 ms (measured), holding the
        # interpreter lock, so a worker thread would stall the loop as much: the paced loop frees
        # them in the slack before its next deadline instead (`_run_paced`).
        self._retired.extend(retired)
        if not self.cfg.realtime or len(self._retired) > 8:
            self._retired.clear()

    # ------------------------------------------------------------------ public API
    def submit(self, command: cmd.Command) -> Future:
        """Enqueue a command; the Future resolves when a tick has applied or refused it."""
        return self.commands.submit(command)

    @property
    def snapshot(self) -> Snapshot:
        return self._snapshot

    def clock_ns(self) -> int:
        """The loop's clock: monotonic ns in real time, simulated ns in lock-step."""
        if self.cfg.realtime:
            return time.monotonic_ns()
        return round(self.sim.time * 1e9)

    def sim_time_to_clock_ns(self, time_s: float) -> int:
        return self._anchor_ns + round(time_s * 1e9)

    def run_lockstep(self, duration_s: float, progress: Callable[[float], None] | None = None
                     ) -> None:
        """Run `duration_s` of simulated time as fast as possible."""
        ticks = round(duration_s / self.cfg.policy_period_s)
        start = time.monotonic()
        try:
            for k in range(ticks):
                self.tick()
                if progress is not None and k % 50 == 0:
                    progress(self.sim.time)
        finally:
            self.run_wall_s += time.monotonic() - start
            self.run_sim_s += ticks * self.cfg.policy_period_s

    def run_realtime(self, should_stop: Callable[[], bool]) -> None:
        """Tick on absolute deadlines until `should_stop()`."""
        period_ns = round(self.cfg.policy_period_s * 1e9)
        self._anchor_ns = time.monotonic_ns() - round(self.sim.time * 1e9)
        start = time.monotonic_ns()
        self._wall_start = start
        sim_start = self.sim.time
        try:
            self._run_paced(should_stop, start, period_ns)
        finally:
            self.run_wall_s += (time.monotonic_ns() - self._wall_start) * 1e-9
            self.run_sim_s += self.sim.time - sim_start

    def _run_paced(self, should_stop: Callable[[], bool], start: int, period_ns: int) -> None:
        k = 0
        while not should_stop():
            deadline = start + k * period_ns
            now = time.monotonic_ns()
            if self._retired and deadline - now > 5_000_000:
                self._retired.clear()  # a replaced simulation, freed while nothing waits on us
                now = time.monotonic_ns()
            if now < deadline:
                time.sleep((deadline - now) * 1e-9)
            elif now - deadline > self.cfg.max_catchup_s * 1e9:
                # A stall: re-anchor rather than replay the lost time in a burst.
                self.stalls += 1
                start = now - k * period_ns
                self._anchor_ns = now - round(self.sim.time * 1e9)
            self.tick()
            k += 1
            if time.monotonic_ns() > start + k * period_ns:
                self.deadline_misses += 1

    # ------------------------------------------------------------------ one tick
    def tick(self) -> None:
        stage = dict.fromkeys(STAGES, float("nan"))
        t = self.sim.time
        now_ns = self.sim_time_to_clock_ns(t) if not self.cfg.realtime else time.monotonic_ns()
        self._apply_commands()
        self._pump_stream(t)
        frame = self.store.latest(self.source)
        fresh = frame is not None and (
            now_ns - frame.receive_ns <= self.cfg.safety.stale_after_s * 1e9)
        if frame is not None and self._first_capture_ns is None:
            self._first_capture_ns = frame.capture_ns
        new_frame = frame is not None and (frame.source, frame.seq) != self._last_seq
        if new_frame:
            self.pose_window.add(frame)
        self._maybe_auto_calibrate(frame)
        state = self.safety.update(t, fresh, self._mapping is not None)
        if state != "running" or self._engaged_state != "running":
            self._engage_pending = True  # engages at the next tick that teleoperates
        self._engaged_state = state
        if new_frame:
            self._last_seq = (frame.source, frame.seq)
            stage["ingest_wait"] = (now_ns - frame.receive_ns) * 1e-6
            self.timing.add("ingest_wait", now_ns - frame.receive_ns)

        robot = self._robot_state()
        # The objects at the same instant as the robot (an exported picture poses both).
        objects = None
        if self.scene_name != "none":
            driven = (state == "running" and frame is not None and self._mapping is not None
                      and self.engage_progress >= 1.0 and not self._engage_pending)
            self.scene_status = self.sim.scene_status(driven)
            objects = self.sim.object_state()
        targets = None
        observation = None
        teleoperating = state == "running" and frame is not None
        # A balancing policy keeps running in every state, on targets that stand still; a
        # harnessed one is simply held by the PD law.
        balancing = self.base_mode == "free"
        reference = None  # what the tracking errors are measured against
        self._rates = None
        self._tick_frame = frame if teleoperating else None
        if teleoperating or balancing:
            start = time.perf_counter_ns()
            if teleoperating:
                mapped = self._mapping(frame.positions, frame.quats)
                if self.stream is None and new_frame:  # zenoh: the loop sees the newest only
                    self.latency.add_operator(frame.receive_ns * 1e-9, mapped[0])
                aimed = self._predicted(frame, mapped)
                targets = self._soft_engage(t, robot, aimed)
                reference = targets if aimed is mapped else self._engaged(t, mapped)
                self._last_targets = targets
            else:
                policy_targets = self._standing_targets(robot, state)
            stage["mapping"] = self._timed("mapping", start)
            policy_targets = targets if teleoperating else policy_targets
            if self._fallback is not None and teleoperating:
                # On the read-out of the last tick, before this one's targets: the fallback
                # acts this tick under its own gains.
                self._hand_over_if_unlike_training(robot)
            start = time.perf_counter_ns()
            try:
                observation = self.policy.observe(PolicyInput(
                    state=robot, target_positions=policy_targets[0],
                    target_quats=policy_targets[1], policy_period_s=self.cfg.policy_period_s))
                stage["observation"] = self._timed("observation", start)
                start = time.perf_counter_ns()
                output = self.policy.act(observation)
                stage["policy"] = self._timed("policy", start)
            except Exception as exc:  # noqa: BLE001 - a policy failure must not stop the robot
                output = self._policy_failed(exc, robot)
            start = time.perf_counter_ns()
            if output is not None:
                self._install(output.joint_targets, output.harness_target,
                              output.gravity_compensation)
            else:  # keep the targets in force, without feedforward, for this tick
                self._qd_target = np.zeros(29)
            first_torque = self._physics_step()
            stage["pd_apply"] = self._timed("pd_apply", start)
            if output is not None:  # sample in hand to new targets, without waiting for the tick
                self.timing.add("sample_to_targets", round(1e6 * sum(
                    stage[s] for s in ("mapping", "observation", "policy", "pd_apply"))))
            steps_left = self.cfg.decimation - 1
        else:
            self._install_safe(state, t)
            first_torque = None
            steps_left = self.cfg.decimation
        torque = first_torque
        for _ in range(steps_left):
            torque = self._physics_step()

        errors = None
        if reference is not None:
            errors = np.stack(link_errors(robot.link_positions, robot.link_quats, *reference))
            self._tracking_sum += errors
            self._tracking_count += 1
            self._recent_errors.append(errors)
            del self._recent_errors[:-250]
        self.pelvis_height_min_m = min(self.pelvis_height_min_m,
                                       float(self.sim.pelvis_pose()[0][2]))
        # Robot state and the target it was given, both stamped at the start of the tick.
        self.latency.add_robot(now_ns * 1e-9, robot.link_positions, self._q_target, robot.q)
        self.ticks += 1
        record = TickRecord(
            tick=self.ticks, time_s=t, wall_ns=now_ns, frame=frame if new_frame else None,
            target_positions=None if targets is None else targets[0],
            target_quats=None if targets is None else targets[1],
            observation=observation if isinstance(observation, np.ndarray) else None,
            action=self._q_target.copy(), target_velocity=self._qd_target.copy(), q=robot.q,
            qd=robot.qd, torque=np.zeros(29) if torque is None else torque, kp=self._kp,
            kd=self._kd, eta=self._eta, link_positions=robot.link_positions,
            link_quats=robot.link_quats, pelvis_linear_velocity=robot.pelvis_linear_velocity,
            pelvis_angular_velocity=robot.pelvis_angular_velocity, stage_ms=stage, errors=errors,
            safety=state, foot_forces=robot.foot_forces, objects=objects,
            scene=self.scene_status if objects is not None else None)
        for listener in self.listeners:
            try:
                listener(record)
            except Exception as exc:  # noqa: BLE001 - a recorder or publisher must not stop us
                self.listener_errors += 1
                self.last_listener_error = f"{type(listener).__name__}: {exc}"
        if self.ticks % 100 == 0:
            self._refresh_estimates()
        self._snapshot = self._make_snapshot(frame, targets, torque)

    def _hand_over_if_unlike_training(self, robot: RobotState) -> None:
        """Swap the fallback policy in when the running one's inputs are first unlike its
        training (`LoopCfg.fallback_policy`), before it acts this tick. The first targets after
        the change get no velocity feedforward (one policy's targets are not the other's)."""
        monitor = getattr(self.policy, "input_range", None)
        if monitor is None or not monitor.unlike_training or self._fallback is None:
            return
        summary = monitor.summary()
        backup, gains = self._fallback
        self._fallback = None
        backup.reset(robot, self.default_pose)
        self.handover = {
            "from": self.policy.name, "to": backup.name, "at_s": round(self.sim.time, 3),
            "reason": f"inputs unlike training: {summary['worst_input']} at "
                      f"{summary['worst_z']:.0f} standard deviations (median "
                      f"{summary['median_z']:.1f} over 2 s)"}
        self._retired.append(self.policy)
        self.policy, self.gains = backup, gains
        self._kp, self._kd, self._eta = gains.compute(self.tuning)
        self._policy_name = self.cfg.fallback_policy or backup.name
        self._fresh_targets = True
        self._status_dirty = True

    def _soft_engage(self, t: float, robot: RobotState, mapped):
        """The link targets for this tick: the mapped ones, or on their way there from the
        robot's pose while a soft engage lasts (sets the feedforward's scale with it)."""
        if self._engage_pending:
            self._engage_pending = False
            self._engage = (EngageBlend(robot.link_positions.copy(), robot.link_quats.copy(),
                                        start_s=t, duration_s=self.cfg.engage_s)
                            if self.cfg.engage_s > 0 else None)
        if self._engage is not None and self._engage.done(t):
            # The robot trailed the blend, not the operator: latency estimates start afresh.
            self._engage = None
            self.latency.clear()
        if self._engage is None:
            self.engage_progress = 1.0
            return mapped
        positions, quats, s = self._engage.targets(
            t, *mapped, orientations=self.policy.engage_orientations)
        self.engage_progress = s
        return positions, quats

    def _predicted(self, frame: PoseFrame, mapped):
        """The mapped targets the policy gets: `mapped` itself, or extrapolated `predict_s` at
        the stream's velocity (which this tick's q̇_t reuses, `self._rates`)."""
        if self._history is None or self._mapping is None:
            return mapped
        self._history.follow(self.source)
        self._rates = self._history.link_velocities(frame, self._mapping)
        if self._rates is None or self.cfg.predict_s <= 0.0:
            return mapped
        (positions, quats), (linear, angular) = mapped, self._rates
        return predict_links(positions, quats, linear, angular, self.cfg.predict_s)

    def _engaged(self, t: float, mapped):
        """The unpredicted targets as the soft engage blends them (the tracking reference)."""
        if self._engage is None:
            return mapped
        positions, quats, _ = self._engage.targets(
            t, *mapped, orientations=self.policy.engage_orientations)
        return positions, quats

    def _policy_failed(self, exc: Exception, robot: RobotState) -> None:
        """Count a policy that raised, keep the targets in force, and restart the policy from
        the robot's state (an IK that diverged starts again from where the robot is)."""
        self.policy_errors += 1
        self.last_policy_error = f"{self.policy.name}: {type(exc).__name__}: {exc}"
        try:
            self.policy.reset(robot, self.default_pose)
        except Exception:  # noqa: BLE001
            pass
        return None

    def _timed(self, stage: str, start_ns: int) -> float:
        elapsed = time.perf_counter_ns() - start_ns
        self.timing.add(stage, elapsed)
        return elapsed * 1e-6

    def _pump_stream(self, t: float) -> None:
        """Lock-step: feed the stream's messages up to time t through the normal decode path."""
        if self.stream is None:
            return
        for capture_ns, payload in self.stream.payloads_until(t):
            # The stream's clock starts with the simulation; in real time it is anchored too.
            receive_ns = self.sim_time_to_clock_ns(capture_ns * 1e-9)
            frame = self.store.receive(payload, receive_ns=receive_ns)
            if frame is not None and frame.source == self.source and self._mapping is not None:
                self.latency.add_operator(receive_ns * 1e-9,
                                          self._mapping(frame.positions, frame.quats)[0])

    def _maybe_auto_calibrate(self, frame: PoseFrame | None) -> None:
        after = self.cfg.auto_calibrate_after_s
        if (after is None or self.calibration is not None or frame is None
                or self._first_capture_ns is None):
            return
        if (frame.capture_ns - self._first_capture_ns) * 1e-9 < after:
            return
        try:
            # Half a second of stillness, or as much as the operator was asked to wait.
            calibration, origin = self._calibration_from_window(min(after, STILL_WINDOW_S))
            self._set_calibration(calibration, None, origin)
        except CalibrationError as exc:
            self.calibration_error = str(exc)
            self._first_capture_ns = frame.capture_ns  # try again `after` seconds later

    # ------------------------------------------------------------------ targets and physics
    def _install(self, joint_targets: np.ndarray, harness, gravity_mask) -> None:
        previous = self._q_target
        self._q_target = np.asarray(joint_targets, float).copy()
        if self._fresh_targets:  # a handover: no velocity across two policies' targets
            self._fresh_targets = False
            previous = self._q_target
            if self._targets_history is not None:
                self._targets_history.clear()
        stream_rate = None
        if self._targets_history is not None:
            if self._tick_frame is None:
                self._targets_history.clear()  # not the operator's: start afresh
            else:
                stream_rate = self._targets_history.velocity(self._tick_frame, self._q_target)
        if stream_rate is not None:
            # The targets' velocity at the newest sample, on the stream's clock.
            self._qd_target = stream_rate
        elif self._jacobians is not None and self._rates is not None and \
                self._last_targets is not None:
            # The operator's velocity at the newest sample, in joint space: q̇_t = J⁺ v.
            pelvis = self._last_targets[0][0], self._last_targets[1][0]
            self._qd_target = self._jacobians.joint_velocities(self._q_target, *pelvis,
                                                               *self._rates)
        else:
            # Backward difference of consecutive targets over the policy period (it lags ~Δt/2).
            self._qd_target = target_velocity(self._q_target, previous, self.cfg.policy_period_s)
        if harness is not None and self.base_mode == "harness":
            self.sim.set_harness_target(*harness)
        self._gravity_mask = (np.ones(29, bool) if gravity_mask is None
                              else np.asarray(gravity_mask, bool))
        self._kd_scale = 1.0
        if self.cfg.coupling_compensation:
            # Off-diagonal inertia among the compensated joints, refreshed once per tick.
            mask = self._gravity_mask
            coupling = self.sim.actuated_mass_matrix() - np.diag(self.gains.inertia)
            coupling[~mask, :] = 0.0
            coupling[:, ~mask] = 0.0
            self._coupling = coupling / self.gains.inertia[None, :]

    def _install_safe(self, state: str, t: float) -> None:
        self._qd_target = np.zeros(29)
        self._kd_scale = 1.0
        self._coupling[:] = 0.0
        if state == "waiting":
            self._q_target = self.default_pose.copy()
            if self.base_mode == "harness":
                self.sim.set_harness_target(*self._stand_pelvis)
        elif state == "damped":
            if self._frozen is None:
                self._frozen = self._q_target.copy()
            blend = self.safety.damped_blend(t)
            self._q_target = (1 - blend) * self._frozen + blend * self.default_pose
            self._kd_scale = self.cfg.safety.damping_scale
            return
        self._frozen = None

    def _standing_targets(self, robot: RobotState, state: str) -> tuple[np.ndarray, np.ndarray]:
        """Link targets for a balancing policy when nobody teleoperates: hold the last targets
        while the stream is briefly stale, else stand where the robot is (the standing pose's
        links at the robot's pelvis position and heading)."""
        last = getattr(self, "_last_targets", None)
        if state == "hold" and last is not None:
            return last
        positions, quats = self._standing_links
        yaw = float(yaw_of(robot.pelvis_quat))
        heading = quat_from_yaw(yaw)
        rot = quat_to_matrix(heading)
        origin = np.array([robot.pelvis_position[0], robot.pelvis_position[1], 0.0])
        return origin + positions @ rot.T, quat_mul(heading, quats)

    def _physics_step(self) -> np.ndarray:
        """One physics step under the PD law τ = kp(q_t − q) − kd q̇ + η kd q̇_t
        (`controller.pd.pd_torque`), plus the model-based torques the policy asked for, clipped
        to the effort limits; returns the (29,) torque applied [N m]."""
        sim = self.sim
        # The safe states damp harder and drop the feedforward: their targets do not move with
        # the operator.
        kd = self._kd * self._kd_scale
        eta = self._eta * self.engage_progress if self.safety.state == "running" else 0.0
        bias = (self._gravity_mask * sim.gravity_torque() if self.cfg.gravity_compensation
                else None)
        # (M - diag M_eff) @ (pd / M_eff): the coupling torque of the commanded accelerations.
        coupling = self._coupling if self.cfg.coupling_compensation else None
        torque = pd_torque(sim.q, sim.qd, self._q_target, self._qd_target, self._kp, kd, eta,
                           sim.effort_limit, bias=bias, coupling=coupling)
        sim.step(torque)
        return torque

    def _robot_state(self) -> RobotState:
        return RobotState.from_sim(self.sim)


_INERTIA_CACHE: dict[str | None, np.ndarray] = {}


def calibrated_inertia(path: str | None, joint_names) -> np.ndarray:
    """(29,) M_eff from a gains file (the shipped one if None), in `joint_names` order."""
    from sim.impedance_gains import load_gains

    if path not in _INERTIA_CACHE:
        _INERTIA_CACHE[path] = load_gains(path).m_eff(list(joint_names))
    return _INERTIA_CACHE[path].copy()

