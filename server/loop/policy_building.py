"""The loop's view of the policy registry (policies/policy_registry.py): the same names, with every
refusal as a CommandRejected whose message says what to choose instead."""

from __future__ import annotations

from policies.errors import PolicyError
from policies.policy_registry import make_policy as _make_policy
from policies.policy_registry import policy_base_mode as _policy_base_mode
from policies.policy_registry import policy_spec
from server.errors import CommandRejected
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
