"""The loop's view of the policy registry (policies/policy_registry.py): the same names, with every
refusal as a CommandRejected whose message says what to choose instead."""

from __future__ import annotations

from policies.errors import PolicyError
from policies.policy_registry import make_policy as _make_policy
from policies.policy_registry import policy_base_mode as _policy_base_mode
from policies.policy_registry import policy_spec, registered_policies
from server.errors import CommandRejected
from sim.model import G1ModelCfg
from sim.simulation import G1Sim


def policy_base_mode(name: str) -> str:
    """The floating-base mode policy `name` needs; refuses unknown names and bad checkpoints."""
    policy_spec_or_refuse(name)
    try:
        return _policy_base_mode(name)
    except (PolicyError, OSError, ValueError) as exc:
        raise CommandRejected(f"cannot use {name}: {exc}") from None


def policy_spec_or_refuse(name: str):
    try:
        return policy_spec(name)
    except PolicyError as exc:
        raise CommandRejected(str(exc)) from None


def make_policy(name: str, sim: G1Sim):
    """Build policy `name` for the simulated robot `sim`."""
    policy_base_mode(name)
    try:
        return _make_policy(name, sim)
    except (PolicyError, OSError, ValueError) as exc:
        raise CommandRejected(f"cannot use {name}: {exc}") from None



def warm_policy_switches(base_mode: str | None, timestep: float,
                         scenes: tuple[str, ...] = ("none",)) -> None:
    """Do ahead what the first switch to each registered policy would do on the worker thread:
    compile the models (`sim.shared_g1_model`), import the policy's modules (onnxruntime, mink)
    and build it once. Both hold Python's GIL for 0.1-1 s, so done later they would stall the
    running loop; done before it runs, a switch takes ~50 ms of the worker's time and never more
    than a tick of the loop's. Policies that cannot be built here are left for the switch to
    refuse with its own message.

    Args:
        base_mode: The loop's `--base-mode` override, None when each policy picks its own.
        timestep: Physics step [s].
        scenes: The task scenes to compile each policy's model with (sim/scenes.py): the
            loop's. A switch to another scene compiles its model on the worker; that releases
            the interpreter lock (measured: the loop's longest gap 69-100 ms at a scene switch,
            as at a policy switch).
    """
    for spec in registered_policies():
        mode = base_mode or spec.base_mode
        if mode is None or (spec.argument is not None and spec.argument_required):
            continue  # a checkpoint's mode and file come with its argument
        for scene in scenes:
            sim = G1Sim(G1ModelCfg(base_mode=mode, timestep=timestep, scene=scene))
            try:
                _make_policy(spec.name, sim)
            except (PolicyError, OSError, ValueError):
                pass
