"""The paper's delay theory against MuJoCo: one G1 joint tracking a sine (issue: foundation).

Expected values come from the closed-loop transfer function H(s) of Sec. III-B evaluated by
`controller.theory` (exact phase, not the first-order 2(1 - η)/ω_n), with the gains computed from
the joint's effective inertia taken as the diagonal of the joint-space inertia matrix at the pose.
"""

from __future__ import annotations

import pytest

from controller.delay import estimate_delay, whole_periods
from controller.theory import delay_approx, delay_exact
from sim.joint_tracking import SineTrackingCfg, track_sine
from sim.model import G1ModelCfg
from sim.simulation import G1Sim

OMEGA = 3.14
OMEGA_N = 10.0


@pytest.fixture(scope="module")
def fixed_sim():
    return G1Sim(G1ModelCfg(base_mode="fixed", floor=False))


def measured_delay(result, omega: float) -> float:
    window = whole_periods(len(result.time_s), 0.001, omega, settle_s=2.0, min_periods=5)
    return estimate_delay(result.reference[window], result.position[window], 0.001,
                          max_lag_s=0.4)


@pytest.mark.slow
@pytest.mark.parametrize("eta", [0.0, 0.5, 0.9])
def test_elbow_sine_delay_matches_the_exact_closed_loop_phase(fixed_sim, eta):
    cfg = SineTrackingCfg(joint="left_elbow_joint", omega=OMEGA, omega_n=OMEGA_N, eta=eta,
                          mode="continuous", duration_s=12.2)
    result = track_sine(cfg, sim=fixed_sim)
    measured = measured_delay(result, OMEGA)
    exact = delay_exact(OMEGA, OMEGA_N, eta)
    assert abs(measured - exact) <= max(0.006, 0.05 * exact), (measured, exact)
    # The first-order formula is a different number at high η (20 ms vs. 30 ms at 0.9).
    if eta == 0.9:
        assert delay_approx(OMEGA_N, eta) == pytest.approx(0.020)
        assert exact == pytest.approx(0.030, abs=0.002)


@pytest.mark.slow
def test_without_gravity_compensation_the_delay_moves_away_from_theory(fixed_sim):
    # The reason the experiment compensates gravity: the elbow's kp at ω_n = 10 is a few N m/rad,
    # comparable with gravity's own stiffness, which shifts the oscillation and the delay.
    compensated = track_sine(SineTrackingCfg(eta=0.0, duration_s=12.2), sim=fixed_sim)
    raw = track_sine(SineTrackingCfg(eta=0.0, duration_s=12.2, gravity_compensation=False),
                     sim=fixed_sim)
    exact = delay_exact(OMEGA, OMEGA_N, 0.0)
    error_compensated = abs(measured_delay(compensated, OMEGA) - exact)
    error_raw = abs(measured_delay(raw, OMEGA) - exact)
    assert error_raw > 2 * error_compensated
