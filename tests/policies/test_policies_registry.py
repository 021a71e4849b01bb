"""Policies and operator sources by name: what is registered is what the loop builds, the
console offers and the API lists; adding one is one builder and one registration."""

from __future__ import annotations

import numpy as np
import pytest

from console.panels.source_panel import _policy_choices
from policies.base import Policy, PolicyOutput
from policies.policy_registry import _REGISTRY as POLICY_TABLE
from policies.policy_registry import (
    PolicySpec,
    UnknownPolicyError,
    make_policy,
    policy_base_mode,
    policy_spec,
    policy_usages,
    register_policy,
    registered_policies,
)
from server.app.headless import HeadlessCfg, run_headless
from server.errors import CommandRejected, ServerError
from server.io.ingest import FrameStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.source_registry import _REGISTRY as SOURCE_TABLE
from server.operators.source_registry import (
    SourceSpec,
    make_stream,
    register_source,
    source_usages,
)
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator
from sim import g1
from sim.simulation import G1Sim

OFFSET_RAD = 0.05


class OffsetPolicy(Policy):
    """Holds the standing pose plus a constant offset on every joint: its targets are known
    without running it, so the loop's installed targets can be checked against them."""

    name = "test-offset"
    base_mode = "fixed"
    policy_period_s = 0.02

    def __init__(self, joint_names, offset_rad: float):
        self.joint_names = tuple(joint_names)
        self.offset_rad = offset_rad
        self.calls = 0

    def reset(self, state, default_pose) -> None:
        self.target = np.asarray(default_pose, float) + self.offset_rad

    def observe(self, inputs):
        return inputs

    def act(self, observation) -> PolicyOutput:
        self.calls += 1
        return PolicyOutput(joint_targets=self.target.copy())


def build_offset_policy(sim, argument):
    return OffsetPolicy(sim.joint_names, float(argument))


class CountingStream:
    """The synthetic operator's stream, counting what the loop pumped from it."""

    def __init__(self):
        self.inner = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="reach")),
                                     source="counted")
        self.source = "counted"
        self.messages = 0

    def payloads_until(self, t_s):
        out = list(self.inner.payloads_until(t_s))
        self.messages += len(out)
        return out


def build_counting_stream(argument, operator):
    return CountingStream()


@pytest.fixture
def offset_policy():
    spec = register_policy(PolicySpec(
        name="test-offset", summary="constant offset (test)", argument="RAD",
        builder=f"{__name__}:build_offset_policy", base_mode="fixed"))
    yield spec
    del POLICY_TABLE[spec.name]


@pytest.fixture
def counting_source():
    spec = register_source(SourceSpec(name="test-counted", summary="counted (test)",
                                      builder=f"{__name__}:build_counting_stream"))
    yield spec
    del SOURCE_TABLE[spec.name]


def test_the_built_in_policies_are_registered_with_their_base_modes():
    assert policy_usages()[:3] == ["ik", "loco-ik[:MODEL]", "checkpoint:PATH"]
    assert policy_spec("loco-ik") == policy_spec("loco-ik:")  # its argument is optional
    assert policy_spec("loco-ik:fastsac")[1] == "fastsac"
    assert policy_base_mode("ik") == "harness" and policy_base_mode("loco-ik") == "free"
    sim = G1Sim()
    assert make_policy("ik", sim).name == "ik"


@pytest.mark.parametrize("name", ["nope", "ik:extra", "checkpoint:", "checkpoint"])
def test_a_bad_policy_name_is_refused_with_every_choice(name):
    with pytest.raises(UnknownPolicyError) as info:
        policy_spec(name)
    message = str(info.value)
    assert "checkpoint:PATH" in message or "needs a PATH" in message


def test_the_loop_refuses_an_unknown_policy_naming_the_registered_ones():
    from server.loop.policy_building import policy_base_mode as loop_base_mode

    with pytest.raises(CommandRejected) as info:
        loop_base_mode("nope")
    for usage in policy_usages():
        assert usage in str(info.value)


def test_a_registered_policy_runs_in_the_real_loop_by_name(offset_policy):
    assert "test-offset:RAD" in policy_usages()
    assert "test-offset" in _policy_choices()  # the console's dropdown reads the registry
    installed = []
    loop = TeleopLoop(LoopCfg(realtime=False, policy=f"test-offset:{OFFSET_RAD}"),
                      FrameStore(), stream=SyntheticStream(SyntheticOperator()))
    loop.listeners.append(lambda record: installed.append(record.action))
    loop.run_lockstep(2.0)  # it auto-calibrates after 1 s, then the policy runs
    assert loop.policy.name == "test-offset" and loop.base_mode == "fixed"
    assert loop.policy.calls > 0
    # What the policy must command, computed from the model's standing pose, not the policy.
    expected = loop.sim.pose_vector(g1.STANDING_POSE) + OFFSET_RAD
    np.testing.assert_allclose(installed[-1], expected, atol=1e-12)


def test_a_registered_source_drives_a_headless_run(counting_source):
    assert source_usages()[:2] == ["synthetic", "replay:FILE"]
    assert "test-counted" in source_usages()
    report = run_headless(HeadlessCfg(loop=LoopCfg(realtime=False, source="test-counted"),
                                      duration_s=2.0), progress=False)
    assert report["source"] == "counted"
    assert report["calibrated"] is True


def test_a_source_argument_is_checked_and_zenoh_names_pass_through():
    assert make_stream("mocap", None) is None  # arrives over zenoh
    with pytest.raises(ServerError):
        make_stream("replay:", None)
    with pytest.raises(ServerError):
        make_stream("synthetic:walk", None)


def test_every_registered_policy_lists_a_summary():
    assert all(spec.summary for spec in registered_policies())
