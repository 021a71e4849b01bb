"""The real loop applies the paper's PD law with velocity feedforward on every physics step.

The lock-step TeleopLoop follows a moving synthetic operator. A spy on `sim.step` (it calls
through) records, per physics step, the state the torque was computed from, the torque MuJoCo got
and the gravity torque; a tick listener records each tick's joint targets. The expected torque is
written out here from the paper's equation,

    tau = clip(kp (q_t - q) - kd qd + eta kd qd_t + g(q) [+ C pd], -limit, +limit),
    qd_t = (q_t[k] - q_t[k-1]) / period,

not taken from `controller.pd`. On the same steps the spy also asks the loop for the torque it
would apply with eta = 0 from the very same state: the two differ by exactly eta kd qd_t (times
(I + C) with coupling compensation) wherever neither is clipped.
"""

from __future__ import annotations

import numpy as np
import pytest

from server.io.ingest import FrameStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator
from sim import g1

ETA = 0.9
POLICY_HZ = 50.0
TIMESTEP_S = 0.001
TICKS = 60  # 1.2 s: calibrated at 0.4 s, the operator moves from 0.9 s on
CHECKED = 15  # the last ticks, all running with the operator moving


class LawSpy:
    """Records every physics step of `loop` (a real call through) and each tick's targets."""

    def __init__(self, loop: TeleopLoop):
        self.loop = loop
        self.sim = loop.sim
        self._step = loop.sim.step
        self._probing = False
        self.steps: list[dict] = []
        self.ticks: list[dict] = []
        loop.sim.step = self.step
        loop.listeners.append(self.on_tick)

    def step(self, torque: np.ndarray) -> None:
        if self._probing:  # the eta = 0 torque asked for below: note it, do not step
            self._probe = np.array(torque, copy=True)
            return
        sim, loop = self.sim, self.loop
        record = {"q": sim.q, "qd": sim.qd, "torque": np.array(torque, copy=True),
                  "gravity": sim.gravity_torque(), "mass": sim.actuated_mass_matrix().copy(),
                  "state": loop.safety.state, "torque_eta0": None}
        if loop.safety.state == "running":
            # The same loop, the same state, the same targets: only eta set to zero.
            eta, self._probing = loop._eta, True
            loop._eta = np.zeros_like(eta)
            try:
                loop._physics_step()
            finally:
                loop._eta, self._probing = eta, False
            record["torque_eta0"] = self._probe
        self._step(torque)
        record["applied"] = sim.applied_torque  # what MuJoCo's actuators produced
        self.steps.append(record)

    def on_tick(self, record) -> None:
        self.ticks.append({"q_target": record.action.copy(),
                           "qd_target": record.target_velocity.copy(), "kp": record.kp.copy(),
                           "kd": record.kd.copy(), "eta": record.eta.copy(),
                           "state": record.safety, "end": len(self.steps)})


def run_loop(coupling: bool) -> tuple[TeleopLoop, LawSpy]:
    operator = SyntheticOperator(motion=MotionCfg(
        motion="reciprocate", calibration_s=0.6, blend_s=0.3, frequency_hz=1.0, amplitude_m=0.1))
    cfg = LoopCfg(realtime=False, timestep=TIMESTEP_S, policy_hz=POLICY_HZ, policy="ik", eta=ETA,
                  eta_indirect=0.0, gravity_compensation=True, coupling_compensation=coupling,
                  auto_calibrate_after_s=0.4, engage_s=0.0,  # the full η from the first tick
                  target_velocity="backward")  # the q̇_t checked below; "stream": floor options
    loop = TeleopLoop(cfg, FrameStore(), stream=SyntheticStream(operator))
    spy = LawSpy(loop)
    for _ in range(TICKS):
        loop.tick()
    return loop, spy


@pytest.mark.parametrize("coupling", [False, True], ids=["plain", "coupling"])
def test_every_physics_step_applies_the_pd_law_with_velocity_feedforward(coupling):
    loop, spy = run_loop(coupling)
    names = loop.sim.joint_names
    limit = loop.sim.effort_limit
    arms = np.array([g1.joint_group(n) == "arms" for n in names])
    # The paper's eta: the set value on direct drives, none through the linkages.
    eta = np.array([0.0 if g1.is_indirect_drive(n) else ETA for n in names])
    period_s = 1.0 / POLICY_HZ
    steps_per_tick = round(period_s / TIMESTEP_S)
    inertia = loop.gains.inertia  # M_eff, the diagonal the per-joint gains were designed for

    feedforward_arms = target_speed_arms = 0.0
    checked_steps = 0
    for k in range(TICKS - CHECKED, TICKS):
        tick, previous = spy.ticks[k], spy.ticks[k - 1]
        assert tick["state"] == previous["state"] == "running"
        np.testing.assert_array_equal(tick["eta"], eta)
        q_t = tick["q_target"]
        qd_t = (q_t - previous["q_target"]) / period_s  # backward difference of the targets
        np.testing.assert_allclose(tick["qd_target"], qd_t, rtol=1e-9, atol=1e-9)
        kp, kd = tick["kp"], tick["kd"]
        steps = spy.steps[previous["end"]:tick["end"]]
        assert len(steps) == steps_per_tick
        if coupling:
            # (M - diag M_eff) / M_eff with M at the tick's start, where the loop refreshes it;
            # the IK policy asks for compensation on every joint.
            c = (steps[0]["mass"] - np.diag(inertia)) / inertia[None, :]
        else:
            c = np.zeros((29, 29))
        feedforward = eta * kd * qd_t
        feedforward_arms = max(feedforward_arms, float(np.abs(feedforward[arms]).max()))
        target_speed_arms = max(target_speed_arms, float(np.abs(qd_t[arms]).max()))
        for s in steps:
            assert s["state"] == "running"
            pd = kp * (q_t - s["q"]) - kd * s["qd"] + feedforward
            law = pd + s["gravity"] + c @ pd
            np.testing.assert_allclose(s["torque"], np.clip(law, -limit, limit),
                                       rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(s["applied"], s["torque"], rtol=1e-9, atol=1e-9)
            pd0 = kp * (q_t - s["q"]) - kd * s["qd"]
            law0 = pd0 + s["gravity"] + c @ pd0
            np.testing.assert_allclose(s["torque_eta0"], np.clip(law0, -limit, limit),
                                       rtol=1e-9, atol=1e-9)
            free = (np.abs(law) < limit) & (np.abs(law0) < limit)
            assert free[arms].all()
            np.testing.assert_allclose((s["torque"] - s["torque_eta0"])[free],
                                       (feedforward + c @ feedforward)[free],
                                       rtol=1e-9, atol=1e-9)
            checked_steps += 1
    assert checked_steps == CHECKED * steps_per_tick
    # The operator moves: the arm targets do (over 1 rad/s here), and their feedforward torque is
    # far above the tolerances used above (several N m here).
    assert target_speed_arms > 0.5
    assert feedforward_arms > 1.0
