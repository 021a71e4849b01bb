"""The feedforward-delay experiment (issue 3, paper Sec. VI-B) against theory.

Expected delays are computed here from the closed-loop transfer functions written out by hand
(the paper's H(s), and the held, backward-difference scheme's fundamental), not taken from the
rows; the batched engine is checked against the Python torque loop of the foundation.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from controller.gains import gains_from_impedance
from server.cli.main import main
from sim.delay_experiment import ROW_FIELDS, DelayExperimentCfg, run_delay_experiment
from sim.impedance import load_gains
from sim.joint_tracking import SineTrackingCfg, target_sequence, track_sine
from sim.model import G1ModelCfg
from sim.pd_rollout import PDRollout
from sim.simulation import G1Sim

OMEGA, PERIOD = 3.14, 0.02


@pytest.fixture(scope="module")
def rollout():
    with PDRollout.g1() as r:
        yield r


def exact_delay(omega_n: float, eta: float) -> float:
    """-phase / omega of H(s) = (w² + 2 η w s) / (s² + 2 w s + w²) at s = j OMEGA (ζ = 1)."""
    s = 1j * OMEGA
    return -np.angle((omega_n**2 + 2 * eta * omega_n * s)
                     / (s * s + 2 * omega_n * s + omega_n**2)) / OMEGA


def held_delay(omega_n: float, eta: float) -> float:
    """The same with the target held for PERIOD and its velocity the backward difference.

    The fundamental of a held sample sequence e^{j w k T} is Z e^{j w t} with
    Z = (1 - e^{-j w T}) / (j w T); the difference quotient multiplies the samples by
    D = (1 - e^{-j w T}) / T before the hold: H_zoh = Z (w² + 2 η w D) / (s² + 2 w s + w²).
    Phases stay within (-pi, pi) here.
    """
    s = 1j * OMEGA
    z = (1 - np.exp(-s * PERIOD)) / (s * PERIOD)
    d = (1 - np.exp(-s * PERIOD)) / PERIOD
    response = z * (omega_n**2 + 2 * eta * omega_n * d) / (s * s + 2 * omega_n * s + omega_n**2)
    return -np.angle(response) / OMEGA


@pytest.mark.parametrize("mode", ["continuous", "zoh"])
@pytest.mark.parametrize("signal_kind", ["sine", "ramp"])
def test_batched_engine_equals_the_python_torque_loop(rollout, mode, signal_kind):
    # The foundation's loop: pd_torque + gravity_torque on torque motors, implicitfast, contacts
    # on. The batch: PD servos with the feedforward in the target, gravcomp, Euler, contacts off.
    cfg = SineTrackingCfg(eta=0.7, mode=mode, signal=signal_kind, duration_s=0.6)
    sim = G1Sim(G1ModelCfg(base_mode="fixed", floor=False))
    loop = track_sine(cfg, sim=sim)
    sim.reset("stand")
    kp, kd = gains_from_impedance(sim.joint_inertia_diagonal(), cfg.omega_n, cfg.zeta)
    j = rollout.joint_index(cfg.joint)
    _, target, velocity = target_sequence(cfg)
    ctrl = np.tile(rollout.q0, (1, cfg.steps(), 1))
    ctrl[0, :, j] += target + cfg.eta * kd[j] / kp[j] * velocity
    q_init = rollout.q0.copy()
    q_init[j] += target[0]
    q, qd = rollout.run(kp[None], kd[None], ctrl, cfg.steps(), q_init=q_init[None])
    np.testing.assert_allclose(q[0, :-1, j], loop.position, atol=1e-9)
    np.testing.assert_allclose(qd[0, :-1, j], loop.velocity, atol=1e-9)
    assert np.ptp(loop.position) > 0.05


@pytest.fixture(scope="module")
def elbow_rows(rollout):
    cfg = DelayExperimentCfg(omega_ns=(10.0, 15.0), etas=(0.0, 0.3, 0.6, 0.9))
    return run_delay_experiment(cfg, rollout=rollout)


@pytest.mark.slow
def test_elbow_delay_matches_theory_in_both_modes(elbow_rows):
    assert len(elbow_rows) == 16
    for row in elbow_rows:
        w, eta = row["omega_n"], row["eta"]
        expected = exact_delay(w, eta) if row["mode"] == "continuous" else held_delay(w, eta)
        measured = row["measured_delay_ms"] / 1e3
        assert abs(measured - expected) <= max(0.006, 0.05 * expected), row
        assert row["theory_delay_ms"] == pytest.approx(1e3 * expected, abs=1e-6)
        assert row["approx_delay_ms"] == pytest.approx(2000.0 * (1 - eta) / w)
    # The first-order formula is 10 ms short of the exact delay at η = 0.9, ω_n = 10.
    row = next(r for r in elbow_rows if (r["omega_n"], r["eta"], r["mode"]) ==
               (10.0, 0.9, "continuous"))
    assert row["exact_delay_ms"] - row["approx_delay_ms"] == pytest.approx(10.0, abs=0.5)


@pytest.mark.slow
def test_rows_carry_the_documented_fields_and_the_calibrated_inertia(elbow_rows):
    shipped = load_gains().joints["left_elbow_joint"].m_eff
    for row in elbow_rows:
        assert set(ROW_FIELDS) <= set(row)
        assert row["mode"] in ("continuous", "zoh") and row["joint"] == "left_elbow_joint"
        assert row["m_eff"] == pytest.approx(shipped)
        assert row["eta_bound"] == pytest.approx(1 - row["omega_n"] * PERIOD / 4)


@pytest.mark.slow
def test_velocity_excess_under_the_hold_does_not_depend_on_eta(elbow_rows):
    # On a ramp the held feedforward velocity is a constant after the first interval, so η only
    # shifts the steady lag: the within-interval velocity ripple cannot depend on it, for the
    # lone joint exactly and for the G1 nearly. Targets every step leave no ripple at all.
    for w in (10.0, 15.0):
        zoh = [r for r in elbow_rows if r["omega_n"] == w and r["mode"] == "zoh"]
        ideal = [r["ideal_velocity_excess"] for r in zoh]
        measured = [r["velocity_excess"] for r in zoh]
        assert np.ptp(ideal) < 1e-6 and min(ideal) > 0
        assert np.ptp(measured) < 0.05 * np.mean(measured) and min(measured) > 0
        continuous = [r for r in elbow_rows if r["omega_n"] == w and r["mode"] == "continuous"]
        assert max(abs(r["velocity_excess"]) for r in continuous) < 0.1 * min(measured)


def test_delay_command_writes_json_and_plot(tmp_path):
    out, plot = tmp_path / "delay.json", tmp_path / "delay.png"
    code = main(["experiment", "delay", "--omega-n", "10", "--eta", "0", "0.9", "--mode", "zoh",
                 "--json", str(out), "--plot", str(plot)])
    assert code == 0
    rows = json.loads(out.read_text())
    assert [(r["eta"], r["mode"]) for r in rows] == [(0.0, "zoh"), (0.9, "zoh")]
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["delay.json", "delay.png"]


def test_delay_command_rejects_an_unknown_joint(capsys):
    assert main(["experiment", "delay", "--joint", "left_tail_joint"]) == 2
    assert "unknown joint 'left_tail_joint'" in capsys.readouterr().err


def test_calibration_interrupted_leaves_no_file(tmp_path):
    out = tmp_path / "gains.json"
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    process = subprocess.Popen([sys.executable, "-m", "server.cli", "calibrate-impedance",
                                "--out", str(out), "--plot", str(tmp_path / "c.png")],
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               # A shell's background job inherits SIGINT ignored, and Python
                               # then installs no KeyboardInterrupt: give the child the default.
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Interrupt once the calibration runs (its progress bar is on stderr).
    seen, deadline = b"", time.monotonic() + 120
    while b"impedance calibration" not in seen and time.monotonic() < deadline:
        chunk = process.stderr.read1(256)
        if not chunk:
            break
        seen += chunk
    assert b"impedance calibration" in seen, seen
    time.sleep(0.5)
    assert process.poll() is None, "the calibration finished before it could be interrupted"
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=60) == 130
    process.stderr.close()
    assert list(tmp_path.iterdir()) == []
