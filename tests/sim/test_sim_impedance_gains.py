"""The shipped impedance gains file: loading, checks, and that it matches a fresh calibration.

The file is kept current by `test_shipped_gains_match_a_fresh_calibration`: if the model or the
procedure changes, it fails and prints the command that regenerates the file.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.impedance import (
    GainsFileError,
    ImpedanceCalibrationCfg,
    calibrate_impedance,
    default_gains_path,
    load_gains,
    save_gains,
)
from sim.impedance_gains import (
    ImpedanceGains,
    JointImpedance,
    g1_model_identity,
    regenerate_command,
)
from sim.model import G1ModelCfg, actuated_joint_names, build_g1_spec
from sim.pd_rollout import PDRollout


@pytest.fixture(scope="module")
def shipped() -> ImpedanceGains:
    return load_gains()


def test_the_shipped_file_is_found_and_fits_the_g1(shipped):
    g1_joints = actuated_joint_names(build_g1_spec(G1ModelCfg(base_mode="fixed", floor=False)))
    assert default_gains_path().name == "g1_omega10_zeta1.json"
    assert default_gains_path().is_file()
    assert (shipped.omega_n, shipped.zeta) == (10.0, 1.0)
    assert shipped.joint_names == g1_joints
    assert shipped.model["robot"] == "unitree_g1" and shipped.model["entry"] == "g1_mjlab"
    assert shipped.model["model_hash"] == g1_model_identity()["model_hash"]
    assert shipped.procedure["converged"]
    # The paper's Eq. pd_from_impedance, written out: kp = M ω_n², kd = 2 ζ M ω_n.
    m = shipped.m_eff()
    np.testing.assert_allclose(shipped.kp(), m * 100.0, rtol=1e-12)
    np.testing.assert_allclose(shipped.kd(), 2.0 * m * 10.0, rtol=1e-12)
    reordered = list(reversed(g1_joints))
    np.testing.assert_array_equal(shipped.m_eff(reordered), m[::-1])


def test_shipped_gains_match_a_fresh_calibration(shipped):
    # One more sweep over two joints, the others held by the shipped gains, with the file's own
    # procedure settings: at a converged fixed point the measurement reproduces the file.
    joints = ("left_elbow_joint", "left_hip_pitch_joint")
    procedure = shipped.procedure
    cfg = ImpedanceCalibrationCfg(
        omega_n=shipped.omega_n, zeta=shipped.zeta, joints=joints, max_sweeps=1,
        environments=procedure["environments"], seed=procedure["seed"],
        perturbation_rad=procedure["perturbation_rad"],
        test_kd_fraction=procedure["test_kd_fraction"], pose=shipped.model["pose"],
        timestep=shipped.model["timestep"])
    with PDRollout.g1(cfg.timestep, cfg.pose) as rollout:
        names = rollout.joint_names
        fresh = calibrate_impedance(cfg, rollout=rollout,
                                    initial_gains=(shipped.kp(names), shipped.kd(names)))
    for name in joints:
        expected = shipped.joints[name].m_eff
        measured = fresh.m_eff[fresh.joint(name)]
        assert measured == pytest.approx(expected, rel=0.02), (
            f"{name}: the shipped gains file says M_eff = {expected:.5f}, a fresh calibration "
            f"gives {measured:.5f}. The model or the procedure changed; regenerate the file "
            f"with `{regenerate_command(shipped.omega_n, shipped.zeta)}`")


def test_a_file_for_another_model_is_refused(tmp_path, shipped):
    data = shipped.to_dict()
    data["model"]["model_hash"] = "0123456789abcdef"
    path = tmp_path / "other.json"
    path.write_text(json.dumps(data))
    with pytest.raises(GainsFileError, match="another model.*calibrate-impedance"):
        load_gains(path)
    assert load_gains(path, check_model=False).omega_n == 10.0


def test_a_file_with_missing_joints_is_refused(tmp_path, shipped):
    data = shipped.to_dict()
    del data["joints"]["left_elbow_joint"]
    path = tmp_path / "missing.json"
    path.write_text(json.dumps(data))
    with pytest.raises(GainsFileError, match="no gains for left_elbow_joint"):
        load_gains(path)


@pytest.mark.parametrize("text", ["{not json", '{"format": "something else"}',
                                  '{"format": "extremcontrol-impedance-gains", "version": 1}'])
def test_malformed_files_are_refused(tmp_path, text):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(GainsFileError):
        load_gains(path, check_model=False)


def test_a_missing_file_says_where_it_looked(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.json"):
        load_gains(tmp_path / "nope.json")


def test_save_and_load_round_trip(tmp_path):
    gains = ImpedanceGains(joints={"a": JointImpedance(0.5, 50.0, 10.0)}, omega_n=10.0,
                           zeta=1.0, model={"robot": "toy"}, procedure={"seed": 3})
    path = tmp_path / "sub" / "g.json"
    save_gains(gains, path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["g.json"]  # no .tmp left
    loaded = load_gains(path, check_model=False, joint_names=["a"])
    assert loaded == gains


@pytest.mark.slow
def test_different_random_initial_gains_converge_to_the_same_inertia():
    # Two whole-body calibrations from random initial gains (log-uniform within 4x of the
    # diagonal, different per seed). To keep the cost down: E = 6, a 2% tolerance, and
    # ω_n = 15 (shorter periods); with gravity compensated M_eff does not depend on ω_n (the
    # closed loop only scales in time), which the comparison with the ω_n = 10 file checks.
    results = [calibrate_impedance(ImpedanceCalibrationCfg(omega_n=15.0, seed=seed,
                                                           environments=6, tolerance=0.02))
               for seed in (11, 12)]
    first, second = results
    assert first.converged and second.converged
    assert not np.allclose(first.history_kp[0], second.history_kp[0], rtol=0.1)
    shipped = load_gains()
    for name in ("left_elbow_joint", "left_hip_pitch_joint"):
        a, b = first.m_eff[first.joint(name)], second.m_eff[second.joint(name)]
        assert a == pytest.approx(b, rel=0.05), name
        assert a == pytest.approx(shipped.joints[name].m_eff, rel=0.05), name
