"""Gains and η rules: the discrete-time bound, ω_n range, indirect drives, policy-owned gains."""

from __future__ import annotations

import numpy as np
import pytest

from controller.gains import gains_from_impedance
from server.errors import CommandRejected
from server.loop.tuning import JointGains, Tuning, updated
from sim import g1
from sim.model import actuated_joint_names, load_g1_spec

JOINTS = actuated_joint_names(load_g1_spec())


def test_bound_is_one_minus_omega_n_dt_over_four():
    tuning = Tuning(omega_n=10.0, policy_period_s=0.02)
    assert tuning.eta_bound == pytest.approx(1 - 10.0 * 0.02 / 4)  # 0.95, as in the paper


def test_the_bound_follows_zeta():
    # 1 − ω_n Δt / (4ζ): at ζ = 0.5 the bound is 0.90, so η = 0.92 is refused there, not at ζ = 1.
    assert Tuning(omega_n=10.0, zeta=0.5, policy_period_s=0.02).eta_bound == pytest.approx(0.90)
    tuning = updated(Tuning(), eta=0.92)
    with pytest.raises(CommandRejected, match=r"exceeds the bound 1 − ω_n Δt / \(4ζ\) = 0\.900"):
        updated(tuning, zeta=0.5)
    assert updated(tuning, zeta=0.5, eta=0.9).zeta == 0.5


def test_eta_above_the_bound_is_refused_and_nothing_changes():
    tuning = Tuning()
    with pytest.raises(CommandRejected, match="exceeds the bound"):
        updated(tuning, eta=0.97)
    assert tuning.eta_by_group["arms"] == 0.9


def test_omega_n_that_would_put_the_current_eta_above_the_bound_is_refused():
    tuning = updated(Tuning(), eta=0.9)
    # At omega_n = 25 the bound is 1 - 25 * 0.02 / 4 = 0.875 < 0.9.
    with pytest.raises(CommandRejected, match="bound"):
        updated(tuning, omega_n=25.0)
    assert updated(tuning, omega_n=25.0, eta=0.85).omega_n == 25.0


@pytest.mark.parametrize("bad", [{"omega_n": 0.5}, {"omega_n": float("nan")}, {"eta": -0.1},
                                 {"eta_arms": float("inf")}, {"zeta": 10.0}])
def test_out_of_range_values_are_refused(bad):
    with pytest.raises(CommandRejected):
        updated(Tuning(), **bad)


def test_per_group_eta_and_indirect_drives_stay_off_by_default():
    gains = JointGains(JOINTS, np.ones(29))
    tuning = updated(Tuning(), eta_arms=0.8, eta_legs=0.5, eta_waist=0.3)
    _, _, eta = gains.compute(tuning)
    for name, value in zip(JOINTS, eta, strict=True):
        if g1.is_indirect_drive(name):
            assert value == 0.0, name
        else:
            expected = {"arms": 0.8, "legs": 0.5, "waist": 0.3}[g1.joint_group(name)]
            assert value == expected, name
    _, _, eta = gains.compute(updated(tuning, eta_indirect=0.2))
    assert eta[JOINTS.index("left_ankle_pitch_joint")] == 0.2


def test_omega_n_sets_gains_through_the_inertia_but_not_policy_owned_ones():
    inertia = np.linspace(0.01, 0.5, 29)
    gains = JointGains(JOINTS, inertia)
    owned = np.array(["hip" in n or "knee" in n or "ankle" in n for n in JOINTS])
    gains.own((np.full(29, 100.0), np.full(29, 2.0)), owned)
    kp, kd, _ = gains.compute(updated(Tuning(), omega_n=12.0, eta=0.5))
    expected_kp, expected_kd = gains_from_impedance(inertia, 12.0)  # kp = M w^2, kd = 2 M w
    np.testing.assert_allclose(kp[~owned], expected_kp[~owned])
    np.testing.assert_allclose(kd[~owned], expected_kd[~owned])
    assert np.all(kp[owned] == 100.0) and np.all(kd[owned] == 2.0)

