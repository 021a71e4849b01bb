"""The checkpoint runtime: a test exports a tiny torch MLP, loads it, runs it, and a checkpoint
whose metadata does not fit is refused with a message that names the difference.

Expected actions come from running the torch module itself (the independent computation);
expected targets from the metadata's default + scale * action.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from policies.checkpoint import (  # noqa: E402
    CheckpointMetadata,
    CheckpointPolicy,
    export_checkpoint,
    load_checkpoint,
)
from policies.errors import CheckpointError  # noqa: E402
from policies.observation import student_layout  # noqa: E402
from server.io.ingest import FrameStore  # noqa: E402
from server.loop.teleop_loop import LoopCfg, TeleopLoop  # noqa: E402
from server.operators.streams import SyntheticStream  # noqa: E402
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator  # noqa: E402
from sim import G1ModelCfg, G1Sim, g1  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def sim():
    return G1Sim(G1ModelCfg(base_mode="harness", timestep=0.005))


@pytest.fixture(scope="module")
def mlp():
    torch.manual_seed(0)
    layout = student_layout()
    net = torch.nn.Sequential(torch.nn.Linear(layout.size, 16), torch.nn.Tanh(),
                              torch.nn.Linear(16, 29))
    with torch.no_grad():
        net[2].weight.mul_(0.01)  # small actions: the robot stays near its default pose
    return net


@pytest.fixture(scope="module")
def metadata(sim):
    layout = student_layout()
    return CheckpointMetadata(
        joint_names=list(sim.joint_names),
        default_pose=sim.pose_vector(g1.STANDING_POSE).tolist(), action_scale=0.25,
        kp=[60.0] * 29, kd=[3.0] * 29, policy_rate_hz=50.0, base_mode="harness",
        observation={"name": layout.name, "version": layout.version, "size": layout.size})


@pytest.mark.parametrize("suffix", [".pt", ".onnx"])
def test_an_exported_checkpoint_loads_and_computes_what_the_module_computes(
        tmp_path, sim, mlp, metadata, suffix):
    path = export_checkpoint(mlp, tmp_path / f"policy{suffix}", metadata)
    assert not (tmp_path / f"policy{suffix}.tmp").exists()
    loaded = load_checkpoint(path, sim.joint_names)
    assert loaded.metadata.joint_names == list(sim.joint_names)
    assert loaded.layout.name == "extremcontrol-student"
    obs = np.random.default_rng(1).standard_normal(197).astype(np.float32)
    expected = mlp(torch.from_numpy(obs[None])).detach().numpy()[0]
    np.testing.assert_allclose(loaded.run(obs), expected, rtol=1e-5, atol=1e-6)


def test_the_policy_runs_in_the_loop_at_its_rate_with_its_gains(tmp_path, sim, mlp, metadata):
    policy = CheckpointPolicy(export_checkpoint(mlp, tmp_path / "p.pt", metadata),
                              sim.joint_names)
    assert policy.name == "checkpoint:p.pt" and policy.base_mode == "harness"
    assert policy.policy_period_s == pytest.approx(0.02)
    np.testing.assert_allclose(policy.gains[0], 60.0)
    assert not policy.feedforward_mask.any()  # trained without velocity feedforward
    # The server's loop on 5 ms physics, the synthetic operator holding the calibration pose and
    # calibrated on its first frame, so the policy runs from the first tick.
    stream = SyntheticStream(SyntheticOperator(motion=MotionCfg(motion="calibration")))
    cfg = LoopCfg(realtime=False, policy=f"checkpoint:{policy.checkpoint.path}", timestep=0.005,
                  auto_calibrate_after_s=0.0)
    loop = TeleopLoop(cfg, FrameStore(), stream=stream)
    records = []
    loop.listeners.append(records.append)
    loop.run_lockstep(0.5)
    ran = [r for r in records if r.observation is not None]
    assert len(ran) == 25  # 50 Hz for 0.5 s on 5 ms physics, every tick
    # Each tick's targets are default + 0.25 * the module's action on that tick's observation,
    # under the checkpoint's own gains and no feedforward.
    for record in ran:
        obs = torch.from_numpy(record.observation.astype(np.float32)[None])
        action = mlp(obs).detach().numpy()[0]
        np.testing.assert_allclose(record.action,
                                   np.array(metadata.default_pose) + 0.25 * action,
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(record.kp, 60.0)
        np.testing.assert_allclose(record.kd, 3.0)
        np.testing.assert_array_equal(record.eta, 0.0)


def test_a_checkpoint_with_a_wrong_joint_order_is_refused(tmp_path, sim, mlp, metadata):
    names = list(sim.joint_names)
    names[3], names[9] = names[9], names[3]  # left and right knee swapped
    bad = dataclasses.replace(metadata, joint_names=names)
    path = export_checkpoint(mlp, tmp_path / "swapped.onnx", bad)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path, sim.joint_names)
    message = str(err.value)
    assert "joint order differs at 2 positions" in message
    assert "#3 'right_knee_joint' (model: 'left_knee_joint')" in message


def test_every_misfit_is_listed(tmp_path, sim, mlp, metadata):
    bad = dataclasses.replace(
        metadata, joint_names=list(sim.joint_names[:28]) + ["tail_joint"], kp=[1.0] * 5,
        observation={"name": "extremcontrol-student", "version": 2, "size": 200})
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(export_checkpoint(mlp, tmp_path / "bad.pt", bad), sim.joint_names)
    message = str(err.value)
    for fragment in ("joints the checkpoint lacks: right_wrist_yaw_joint",
                     "joints the model lacks: tail_joint", "kp has 5 values for 29 joints",
                     "version 2, this build has version 1", "observation size 200"):
        assert fragment in message


def test_a_network_that_does_not_fit_its_layout_is_refused(tmp_path, sim, metadata):
    wrong = torch.nn.Sequential(torch.nn.Linear(100, 29))
    path = export_checkpoint(wrong, tmp_path / "wrong.pt",
                             dataclasses.replace(metadata, observation={
                                 "name": "extremcontrol-student", "version": 1, "size": 197}))
    with pytest.raises(CheckpointError, match=r"does not take a \(197,\) observation"):
        load_checkpoint(path, sim.joint_names)


def test_files_without_metadata_or_of_other_kinds_are_refused(tmp_path, sim, mlp):
    scripted = torch.jit.script(mlp)
    torch.jit.save(scripted, str(tmp_path / "plain.pt"))
    with pytest.raises(CheckpointError, match="no 'extremcontrol' metadata"):
        load_checkpoint(tmp_path / "plain.pt", sim.joint_names)
    (tmp_path / "x.pkl").write_bytes(b"0")
    with pytest.raises(CheckpointError, match=r"\.pt \(TorchScript\) or \.onnx"):
        load_checkpoint(tmp_path / "x.pkl", sim.joint_names)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "none.pt", sim.joint_names)
