"""Policies by name: `ik` (harness), `loco-ik` (free base), `checkpoint:PATH`."""

from __future__ import annotations

from server.errors import CommandRejected
from sim.simulation import G1Sim

POLICY_NAMES = ("ik", "loco-ik", "checkpoint:PATH")


def policy_base_mode(name: str) -> str:
    """The floating-base mode policy `name` needs; refuses unknown names."""
    if name == "ik":
        return "harness"
    if name == "loco-ik" or name.startswith("checkpoint:"):
        return "free"
    raise CommandRejected(f"unknown policy {name!r}; choose one of {', '.join(POLICY_NAMES)}")


def make_policy(name: str, sim: G1Sim):
    """Build policy `name` for the simulated robot `sim`."""
    policy_base_mode(name)
    if name == "ik":
        from policies.ik_policy import IKPolicy

        return IKPolicy(sim.model, sim.joint_names)
    raise CommandRejected(f"policy {name!r} is not available in this build yet")
