"""Policies by name: the one table of what the server can run.

The loop builds policies from it, and the API, the command-line help and the console list what it
holds, so adding a policy is one module with a builder and one `register_policy` call below.

A name is either a plain registered name (`ik`, `loco-ik`, `student`) or `NAME:ARGUMENT` for a
policy that takes an argument (`checkpoint:PATH`, `student:PATH`). Builders are named as
"module:function" strings and imported only when the policy is built, so listing the registry
loads no network or solver.

A builder has the signature ``build(sim: G1Sim, argument: str | None) -> Policy``. A policy whose
floating-base mode depends on its argument (a checkpoint carries it in its metadata) names a
``base_mode_of(argument: str) -> str`` function the same way.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from policies.errors import PolicyError

if TYPE_CHECKING:
    from policies.base import Policy
    from sim.simulation import G1Sim

__all__ = [
    "PolicySpec",
    "UnknownPolicyError",
    "make_policy",
    "policy_base_mode",
    "policy_spec",
    "policy_usages",
    "register_policy",
    "registered_policies",
]

BASE_MODES = ("free", "fixed", "harness")


class UnknownPolicyError(PolicyError):
    """A policy name that is not registered, or lacks (or has an unexpected) argument."""


@dataclass(frozen=True, kw_only=True)
class PolicySpec:
    """Attributes:
    name: The registered name (`ik`; `checkpoint` for `checkpoint:PATH`).
    summary: One line for help texts and the console.
    builder: "module:function" of ``build(sim, argument) -> Policy``.
    base_mode: The floating-base mode the policy runs in ("free", "fixed", "harness"); None when
        `base_mode_of` decides from the argument.
    base_mode_of: "module:function" of ``base_mode_of(argument) -> str``, for policies whose mode
        comes with their argument.
    argument: Placeholder of the argument (`PATH`), None for a policy without one.
    argument_required: False for a policy that also runs without its argument (`loco-ik` on its
        default network, `loco-ik:fastsac` on another).
    """

    name: str
    summary: str
    builder: str
    base_mode: str | None = None
    base_mode_of: str | None = None
    argument: str | None = None
    argument_required: bool = True

    @property
    def usage(self) -> str:
        """How the policy is named on the command line and in the API (`checkpoint:PATH`,
        `loco-ik[:MODEL]` for an optional argument)."""
        if self.argument is None:
            return self.name
        if not self.argument_required:
            return f"{self.name}[:{self.argument}]"
        return f"{self.name}:{self.argument}"


_REGISTRY: dict[str, PolicySpec] = {}


def register_policy(spec: PolicySpec) -> PolicySpec:
    """Add `spec` to the registry; a second policy under the same name is an error."""
    if spec.name in _REGISTRY:
        raise ValueError(f"a policy named {spec.name!r} is already registered")
    if ":" in spec.name or not spec.name:
        raise ValueError(f"policy name {spec.name!r} must be non-empty and hold no ':'")
    if (spec.base_mode is None) == (spec.base_mode_of is None):
        raise ValueError(f"policy {spec.name!r}: give exactly one of base_mode, base_mode_of")
    if spec.base_mode is not None and spec.base_mode not in BASE_MODES:
        raise ValueError(f"policy {spec.name!r}: base_mode must be one of {BASE_MODES}")
    _REGISTRY[spec.name] = spec
    return spec


def registered_policies() -> tuple[PolicySpec, ...]:
    """Every registered policy, in registration order."""
    return tuple(_REGISTRY.values())


def policy_usages() -> list[str]:
    """The names as a user writes them: ["ik", "loco-ik[:MODEL]", "checkpoint:PATH"]."""
    return [spec.usage for spec in _REGISTRY.values()]


def policy_spec(name: str) -> tuple[PolicySpec, str | None]:
    """The spec and argument of `name` (`checkpoint:/a/b.pt` → (checkpoint spec, "/a/b.pt")).

    Raises:
        UnknownPolicyError: Not registered, or the argument is missing or unexpected; the message
            lists the registered names.
    """
    key, sep, argument = str(name).partition(":")
    spec = _REGISTRY.get(key)
    choices = ", ".join(policy_usages())
    if spec is None:
        raise UnknownPolicyError(f"unknown policy {name!r}; choose one of {choices}")
    if spec.argument is None and sep:
        raise UnknownPolicyError(f"policy {key!r} takes no argument; choose one of {choices}")
    if spec.argument is not None and not argument.strip():
        if spec.argument_required:
            raise UnknownPolicyError(f"{spec.usage} needs a {spec.argument}")
        return spec, None
    return spec, (argument if spec.argument is not None else None)


def _resolve(target: str) -> Callable:
    module, _, function = target.partition(":")
    return getattr(importlib.import_module(module), function)


def policy_base_mode(name: str) -> str:
    """The floating-base mode policy `name` runs in (a checkpoint is opened to read it).

    Raises:
        UnknownPolicyError: An unknown name.
        PolicyError, OSError, ValueError: The argument does not name a usable policy.
    """
    spec, argument = policy_spec(name)
    if spec.base_mode is not None:
        return spec.base_mode
    assert spec.base_mode_of is not None
    mode = _resolve(spec.base_mode_of)(argument)
    if mode not in BASE_MODES:
        raise PolicyError(f"{name}: base mode {mode!r} is not one of {', '.join(BASE_MODES)}")
    return mode


def make_policy(name: str, sim: G1Sim) -> Policy:
    """Build policy `name` for the simulated robot `sim`."""
    spec, argument = policy_spec(name)
    return _resolve(spec.builder)(sim, argument)


# --------------------------------------------------------------------------- built-in policies
def _shipped_student() -> Path:
    # Where `student` without PATH looks (policies/training/student_policy.py: SHIPPED_STUDENT;
    # not imported here, so that listing the registry loads no runtime).
    return Path(__file__).resolve().parent / "checkpoints" / "student.onnx"


register_policy(PolicySpec(
    name="ik", summary="whole-body IK on the six link targets, the pelvis carried by a harness",
    builder="policies.ik_policy:build_ik_policy", base_mode="harness"))
register_policy(PolicySpec(
    name="loco-ik", summary="holosoma locomotion net on legs and waist, IK on the arms (free "
    "base); MODEL: ppo (default), fastsac or an ONNX file",
    builder="policies.loco_ik:build_loco_ik_policy", base_mode="free", argument="MODEL",
    argument_required=False))
register_policy(PolicySpec(
    name="checkpoint", summary="a trained checkpoint (.pt or .onnx) of the paper's interface",
    builder="policies.checkpoint:build_checkpoint_policy",
    base_mode_of="policies.checkpoint:checkpoint_base_mode", argument="PATH"))
register_policy(PolicySpec(
    name="student", summary="the learned whole-body student (one MLP on the paper's link "
    "observation with the expert's gait clock, free base); PATH: another student ONNX. "
    "Without PATH the shipped policies/checkpoints/student.onnx"
    + ("" if _shipped_student().exists() else " (none shipped yet: extremcontrol train student)"),
    builder="policies.training.student_policy:build_student_policy", base_mode="free",
    argument="PATH", argument_required=False))
