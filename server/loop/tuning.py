"""Gains and velocity feedforward ratios in force, and the rules for changing them.

Joints are in named groups (`arms`, `legs`, `waist`). η is set per group for the directly driven
joints; the indirect drives (ankles, waist roll/pitch, through linkages) keep their own η, 0 by
default as in the paper, unless set explicitly. ω_n sets kp = M ω_n², kd = 2 ζ M ω_n through each
joint's effective inertia M, except on joints whose gains a loaded policy carries. Every change is
checked against the discrete-time bound η ≤ 1 − ω_n Δt / (4ζ) (Δt the policy period); a change that
would break it is refused and nothing changes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from controller.gains import gains_from_impedance
from controller.theory import eta_upper_bound
from server.errors import CommandRejected
from sim import g1

GROUPS: tuple[str, ...] = ("arms", "legs", "waist")
OMEGA_N_RANGE: tuple[float, float] = (2.0, 30.0)  # rad/s; outside it the gains are unsafe/useless


@dataclass(frozen=True)
class Tuning:
    """The tunable parameters (immutable; a change makes a new one).

    Attributes:
        omega_n: Natural frequency [rad/s].
        zeta: Damping ratio.
        eta: Feedforward ratio per group for the directly driven joints.
        eta_indirect: Feedforward ratio of the indirect drives.
        policy_period_s: Δt of the bound [s].
    """

    omega_n: float = 10.0
    zeta: float = 1.0
    eta: tuple[tuple[str, float], ...] = (("arms", 0.9), ("legs", 0.9), ("waist", 0.9))
    eta_indirect: float = 0.0
    policy_period_s: float = 0.02

    @property
    def eta_by_group(self) -> dict[str, float]:
        return dict(self.eta)

    @property
    def eta_bound(self) -> float:
        """The largest η the bound admits at this ω_n and policy period."""
        return float(eta_upper_bound(self.omega_n, self.policy_period_s, self.zeta))

    def as_dict(self) -> dict[str, object]:
        return {"omega_n": self.omega_n, "zeta": self.zeta, "eta": self.eta_by_group,
                "eta_indirect": self.eta_indirect, "eta_bound": self.eta_bound,
                "policy_period_s": self.policy_period_s}


def validate(tuning: Tuning) -> None:
    """Raise CommandRejected, saying what is wrong, unless `tuning` is admissible."""
    low, high = OMEGA_N_RANGE
    if not np.isfinite(tuning.omega_n) or not (low <= tuning.omega_n <= high):
        raise CommandRejected(f"ω_n = {tuning.omega_n:g} rad/s is outside the allowed "
                              f"{low:g}–{high:g} rad/s")
    if not np.isfinite(tuning.zeta) or not (0.3 <= tuning.zeta <= 3.0):
        raise CommandRejected(f"ζ = {tuning.zeta:g} is outside the allowed 0.3–3")
    bound = tuning.eta_bound
    values = {**tuning.eta_by_group, "indirect": tuning.eta_indirect}
    for group, value in values.items():
        if not np.isfinite(value) or value < 0.0:
            raise CommandRejected(f"η {group} = {value:g} is outside the allowed 0–{bound:.3f}")
        if value > bound + 1e-12:
            raise CommandRejected(
                f"η {group} = {value:g} exceeds the bound 1 − ω_n Δt / (4ζ) = {bound:.3f} "
                f"(ω_n {tuning.omega_n:g} rad/s, ζ {tuning.zeta:g}, Δt "
                f"{1e3 * tuning.policy_period_s:g} ms): lower η or ω_n, or raise ζ")


def updated(tuning: Tuning, *, omega_n: float | None = None, zeta: float | None = None,
            eta: float | None = None, eta_arms: float | None = None,
            eta_legs: float | None = None, eta_waist: float | None = None,
            eta_indirect: float | None = None) -> Tuning:
    """A validated copy of `tuning` with the given fields changed.

    `eta` sets arms, legs and waist together; the per-group values override it.

    Raises:
        CommandRejected: if the result breaks a rule (then nothing changes).
    """
    groups = tuning.eta_by_group
    if eta is not None:
        groups = {group: float(eta) for group in GROUPS}
    for group, value in (("arms", eta_arms), ("legs", eta_legs), ("waist", eta_waist)):
        if value is not None:
            groups[group] = float(value)
    new = replace(
        tuning,
        omega_n=tuning.omega_n if omega_n is None else float(omega_n),
        zeta=tuning.zeta if zeta is None else float(zeta),
        eta=tuple((group, groups[group]) for group in GROUPS),
        eta_indirect=tuning.eta_indirect if eta_indirect is None else float(eta_indirect),
    )
    validate(new)
    return new


class JointGains:
    """Per-joint kp, kd, η from a Tuning and the joints' effective inertia.

    Args:
        joint_names: The 29 joints, model order.
        inertia: (29,) effective inertia M per joint [kg m²].
    """

    def __init__(self, joint_names: list[str] | tuple[str, ...], inertia: np.ndarray):
        self.joint_names = tuple(joint_names)
        self.inertia = np.asarray(inertia, dtype=float)
        self.group = np.array([g1.joint_group(n) for n in self.joint_names])
        self.indirect = np.array([g1.is_indirect_drive(n) for n in self.joint_names])
        self.owned_mask = np.zeros(len(self.joint_names), dtype=bool)
        # Joints where η may act (None: all); a policy trained without feedforward switches it
        # off on the joints it drives.
        self.feedforward_mask: np.ndarray | None = None
        self._owned_kp = np.zeros(len(self.joint_names))
        self._owned_kd = np.zeros(len(self.joint_names))

    def own(self, gains: tuple[np.ndarray, np.ndarray] | None, mask: np.ndarray | None) -> None:
        """Gains a policy carries for the joints in `mask` (ω_n leaves them alone)."""
        if gains is None:
            self.owned_mask[:] = False
            return
        self.owned_mask = np.ones(len(self.joint_names), bool) if mask is None else np.asarray(
            mask, bool).copy()
        self._owned_kp, self._owned_kd = (np.asarray(g, float).copy() for g in gains)

    def compute(self, tuning: Tuning) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(kp, kd, eta), each (29,)."""
        kp, kd = gains_from_impedance(self.inertia, tuning.omega_n, tuning.zeta)
        kp = np.where(self.owned_mask, self._owned_kp, kp)
        kd = np.where(self.owned_mask, self._owned_kd, kd)
        by_group = tuning.eta_by_group
        eta = np.array([by_group[g] for g in self.group])
        eta[self.indirect] = tuning.eta_indirect
        if self.feedforward_mask is not None:
            eta = np.where(self.feedforward_mask, eta, 0.0)
        return kp, kd, eta
