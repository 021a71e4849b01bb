"""Policies (observation in, joint position targets out) and the solvers they use."""

from policies.ik_solver import IKCfg, LinkIK

__all__ = ["IKCfg", "LinkIK"]
