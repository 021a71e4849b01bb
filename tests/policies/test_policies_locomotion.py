"""The holosoma G1 locomotion wrapper, checked against holosoma-inference's own policy code.

holosoma_inference.policies imports hardware and logging packages that the project installs
without (netifaces, loguru, termcolor, tyro, sshkeyboard, wandb, pinocchio, defusedxml, zmq:
`pip install --no-deps`). None of them takes part in building an observation or running the
network, so the test puts inert stand-ins for exactly the missing ones into sys.modules while it
imports the package, then drives the package's real `LocomotionPolicy` methods
(`update_phase_time`, `rl_inference` -> `prepare_obs_for_rl`, its own onnxruntime session)
with its own G1 config values, tick by tick beside our wrapper on the same simulated states.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import sys
import types
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("holosoma_inference")

from controller.pd import pd_torque  # noqa: E402
from policies.locomotion import (  # noqa: E402
    HOLOSOMA_DEFAULT_POSE,
    OBS_TERMS,
    LocomotionCfg,
    LocomotionNet,
    holosoma_model_path,
)
from sim import G1ModelCfg, G1Sim  # noqa: E402
from sim.model import lowest_foot_point  # noqa: E402

_ABSENT_DEPENDENCIES = ("netifaces", "loguru", "termcolor", "tyro", "sshkeyboard", "wandb",
                        "pinocchio", "defusedxml", "zmq")


class _Inert(types.ModuleType):
    """Any attribute is another inert object; calling one returns itself (logger.info(...))."""

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return _Inert(name)

    def __call__(self, *args, **kwargs):
        return self


@pytest.fixture(scope="module")
def holosoma():
    saved = dict(sys.modules)
    for name in _ABSENT_DEPENDENCIES:
        try:
            importlib.import_module(name)
        except ImportError:
            sys.modules[name] = _Inert(name)
    if "importlib_metadata" not in sys.modules:  # its pycompat shim for Python < 3.12
        shim = types.ModuleType("importlib_metadata")
        shim.entry_points = importlib.metadata.entry_points
        sys.modules["importlib_metadata"] = shim
    try:
        yield SimpleNamespace(
            loco=importlib.import_module("holosoma_inference.policies.locomotion"),
            robot=importlib.import_module("holosoma_inference.config.config_values.robot"),
            obs=importlib.import_module("holosoma_inference.config.config_values.observation"),
            task=importlib.import_module("holosoma_inference.config.config_values.task"))
    finally:
        for name in set(sys.modules) - set(saved):
            del sys.modules[name]


def test_our_constants_are_holosomas(holosoma):
    robot = holosoma.robot.g1_29dof
    net = LocomotionNet()
    assert net.joint_names == tuple(robot.dof_names)
    np.testing.assert_allclose(net.default_pose, robot.default_dof_angles)
    assert set(HOLOSOMA_DEFAULT_POSE) <= set(robot.dof_names)
    task = holosoma.task.locomotion
    assert (task.policy_action_scale, task.gait_period, task.rl_rate) == (0.25, 1.0, 50)
    obs = holosoma.obs.loco_g1_29dof
    # holosoma sorts the configured terms by name before concatenating them.
    assert [name for name, _, _ in OBS_TERMS] == sorted(obs.obs_dict["actor_obs"])
    assert obs.obs_dict["actor_obs"] != sorted(obs.obs_dict["actor_obs"])
    for name, size, scale in OBS_TERMS:
        assert (obs.obs_dims[name], obs.obs_scales[name]) == (size, scale)


def _holosoma_policy(holosoma, model: str):
    """holosoma's LocomotionPolicy without its hardware: its own init steps for config,
    observation buffers, the ONNX session, commands and the gait clock."""
    task = holosoma.task.locomotion
    policy = object.__new__(holosoma.loco.LocomotionPolicy)
    debug = SimpleNamespace(force_zero_angular_velocity=False, force_upright_imu=False,
                            force_zero_action=False)
    policy.config = SimpleNamespace(
        observation=holosoma.obs.loco_g1_29dof,
        task=SimpleNamespace(debug=debug, print_observations=False, use_phase=True,
                             gait_period=task.gait_period,
                             desired_base_height=task.desired_base_height))
    policy._init_robot_config(holosoma.robot.g1_29dof)
    policy._init_obs_config()
    policy.policy_action_scale, policy.rl_rate = task.policy_action_scale, task.rl_rate
    policy.setup_policy(str(holosoma_model_path(model)))
    policy.last_policy_action = np.zeros((1, 29))
    policy._init_command_components()
    policy._init_phase_components()
    policy.is_standing = False
    policy.phase = np.array([[0.0, np.pi]])
    return policy


@pytest.mark.parametrize("model", ["ppo", "fastsac"])
def test_observation_and_targets_match_holosomas_own_code(holosoma, model):
    theirs = _holosoma_policy(holosoma, model)
    ours = LocomotionNet(LocomotionCfg(model=model))
    sim = G1Sim(G1ModelCfg(timestep=0.005))
    sim.set_joint_state(ours.default_pose)
    sim.data.qpos[2] -= lowest_foot_point(sim.model, sim.data)
    # Stand, walk, turn, stand again: exercises the clock's freeze at pi and its restart.
    commands = [(0, 0, 0)] * 20 + [(0.3, 0.1, 0)] * 40 + [(0, 0, 0.5)] * 30 + [(0, 0, 0)] * 20
    targets = ours.default_pose
    for command in commands:
        _, quat = sim.pelvis_pose()
        lin, ang = sim.pelvis_velocity()
        state = np.concatenate([np.zeros(3), quat, sim.q, lin, ang, sim.qd])[None]
        theirs.lin_vel_command[0] = command[:2]
        theirs.ang_vel_command[0, 0] = command[2]
        theirs.update_phase_time()
        their_targets = theirs.rl_inference(state)[0] + theirs.default_dof_angles

        ours.advance_clock(np.array(command, float))
        obs = ours.observation(sim.q, sim.qd, quat, ang, np.array(command, float))
        np.testing.assert_allclose(obs, theirs.obs_buf_dict["actor_obs"][0], atol=1e-6)
        targets = ours.targets(ours.infer(obs))
        np.testing.assert_allclose(targets, their_targets, atol=1e-5)
        for _ in range(4):
            sim.step(pd_torque(sim.q, sim.qd, targets, 0.0, ours.kp, ours.kd, 0.0,
                               sim.effort_limit))
    assert sim.pelvis_pose()[0][2] > 0.6


def test_the_gait_clock():
    net = LocomotionNet()
    step = 2 * np.pi * 0.02  # 1 s period at 50 Hz
    net.advance_clock(np.array([0.3, 0.0, 0.0]))
    np.testing.assert_allclose(net.phase, [step, np.pi + step - 2 * np.pi])
    net.advance_clock(np.array([0.005, 0.0, 0.005]))  # below 0.01: both feet frozen at pi
    np.testing.assert_allclose(net.phase, [np.pi, np.pi])
    assert net.standing
    net.advance_clock(np.array([0.0, 0.0, 0.2]))  # walking again restarts at (0, pi)
    np.testing.assert_allclose(net.phase, [0.0, np.pi])


def test_gains_come_from_the_onnx_metadata():
    import json

    import onnx

    meta = {p.key: json.loads(p.value) for p in onnx.load(str(holosoma_model_path("ppo")))
            .metadata_props}
    net = LocomotionNet()
    np.testing.assert_allclose(net.kp, meta["kp"])
    np.testing.assert_allclose(net.kd, meta["kd"])


@pytest.mark.parametrize("model", ["ppo", "fastsac"])
def test_it_stands_and_walks_on_its_own(model):
    net = LocomotionNet(LocomotionCfg(model=model))
    sim = G1Sim(G1ModelCfg(timestep=0.005))
    for tick in range(300):  # 2 s standing, 4 s at 0.3 m/s
        _, quat = sim.pelvis_pose()
        _, ang = sim.pelvis_velocity()
        command = np.array([0.3 if tick >= 100 else 0.0, 0.0, 0.0])
        targets = net.step(sim.q, sim.qd, quat, ang, command)
        for _ in range(4):
            sim.step(pd_torque(sim.q, sim.qd, targets, 0.0, net.kp, net.kd, 0.0,
                               sim.effort_limit))
        assert sim.pelvis_pose()[0][2] > 0.6
    assert sim.pelvis_pose()[0][0] > 0.6  # 4 s at 0.3 m/s would be 1.2 m
