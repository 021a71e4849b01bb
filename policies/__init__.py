"""Policies (observation in, joint position targets out) and the solvers they use."""

from policies.base import Policy, PolicyInput, PolicyOutput, RobotState
from policies.ik_solver import IKCfg, LinkIK

__all__ = ["IKCfg", "LinkIK", "Policy", "PolicyInput", "PolicyOutput", "RobotState"]
