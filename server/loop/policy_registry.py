"""Policies by name: `ik` (harness), `loco-ik` (free base), `checkpoint:PATH`."""

from __future__ import annotations

from server.errors import CommandRejected
from sim.simulation import G1Sim

POLICY_NAMES = ("ik", "loco-ik", "checkpoint:PATH")


def _checkpoint_path(name: str) -> str:
    path = name.removeprefix("checkpoint:")
    if not path:
        raise CommandRejected("checkpoint:PATH needs a path to a .pt or .onnx checkpoint")
    return path


def policy_base_mode(name: str) -> str:
    """The floating-base mode policy `name` needs; refuses unknown names and bad checkpoints."""
    if name == "ik":
        return "harness"
    if name == "loco-ik":
        return "free"
    if name.startswith("checkpoint:"):
        from policies.checkpoint import load_checkpoint
        from policies.errors import PolicyError
        from sim.model import actuated_joint_names, load_g1_spec

        try:
            loaded = load_checkpoint(_checkpoint_path(name), actuated_joint_names(load_g1_spec()))
        except (PolicyError, OSError, ValueError) as exc:
            raise CommandRejected(f"cannot use {name}: {exc}") from None
        return loaded.metadata.base_mode
    raise CommandRejected(f"unknown policy {name!r}; choose one of {', '.join(POLICY_NAMES)}")


def make_policy(name: str, sim: G1Sim):
    """Build policy `name` for the simulated robot `sim`."""
    policy_base_mode(name)
    if name == "ik":
        from policies.ik_policy import IKPolicy

        return IKPolicy(sim.model, sim.joint_names)
    if name == "loco-ik":
        from policies.loco_ik import LocoIKPolicy

        policy = LocoIKPolicy(sim.joint_names)
        policy.required_period_s = policy.policy_period_s
        return policy
    from policies.checkpoint import CheckpointPolicy

    policy = CheckpointPolicy(_checkpoint_path(name), sim.joint_names)
    policy.required_period_s = policy.policy_period_s
    return policy
