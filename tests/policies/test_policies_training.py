"""The student training pipeline (policies/training/): the pieces that can fail on their own.

Every run here is the server's real loop (lock-step, free base, `loco-ik` as the expert) on the
real G1 model; the expected values come from elsewhere than the code under test: the loop's
own targets some ticks later (the expert's future), a second `loco-ik` replaying the expert's
inputs (the labels), torch running the module itself (the exported ONNX), the layout's own size
and the deployed `CheckpointPolicy` building the same observation.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from policies.checkpoint import CheckpointPolicy, load_checkpoint  # noqa: E402
from policies.errors import CheckpointError, PolicyError  # noqa: E402
from policies.loco_ik import LocoIKPolicy  # noqa: E402
from policies.observation import (  # noqa: E402
    student_gait_layout,
    student_layout,
    student_velocity_layout,
)
from policies.policy_registry import make_policy, policy_base_mode, policy_usages  # noqa: E402
from policies.training import student_policy  # noqa: E402
from policies.training.average import average_students  # noqa: E402
from policies.training.config import QuickTrainCfg, RandomisationCfg, quick_cfg  # noqa: E402
from policies.training.delayed_stream import DelayedStream  # noqa: E402
from policies.training.export import export_student, student_metadata  # noqa: E402
from policies.training.motions import MotionSource, split_clips  # noqa: E402
from policies.training.randomisation import PrivateModel  # noqa: E402
from policies.training.rollout import (  # noqa: E402
    Episodes,
    expert_command_settings,
    expert_setup,
    training_setup,
)
from policies.training.student_net import StudentMLP  # noqa: E402
from policies.training.student_policy import StudentPolicy  # noqa: E402
from server.cli.generate import UsageError  # noqa: E402
from server.cli.train_command import average_arguments, train_config  # noqa: E402
from sim import G1ModelCfg, G1Sim, g1  # noqa: E402
from sim.model import shared_g1_model  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

NO_RANDOMISATION = RandomisationCfg(mass_scale=0.0, friction_scale=0.0, joint_pos_noise_rad=0.0,
                                    joint_vel_noise_radps=0.0, gyro_noise_radps=0.0,
                                    rotation_noise=0.0, disturbance_rad=0.0,
                                    stream_delay_max_s=0.0, reference_wobble=0.0,
                                    reference_twist=0.0, reference_swing=0.0)


@pytest.fixture(scope="module")
def setup():
    return training_setup(quick_cfg())


@pytest.fixture(scope="module")
def student_file(setup, tmp_path_factory):
    """A small student (random weights, normalised on made-up data) and its torch module."""
    torch.manual_seed(0)
    net = StudentMLP(197, 29, (32, 16))
    net.set_normalisation(np.random.default_rng(0).normal(0.0, 0.5, (64, 197)))
    with torch.no_grad():
        net.net[-1].weight.mul_(0.01)  # small actions: the robot stays near the default pose
    meta = student_metadata(setup.joint_names, setup.default_pose, setup.action_scale,
                            setup.kp, setup.kd, setup.policy_rate_hz)
    training = {"horizon_s": 0.05, "feedforward_joints": list(setup.feedforward_joints),
                "gravity_compensation_joints": list(setup.gravity_joints),
                "held_out": {"clips": ["sub10_largebox_049"]}, "hidden": [32, 16]}
    path = export_student(net, tmp_path_factory.mktemp("student") / "student.onnx", meta,
                          training)
    return path, net


def test_the_student_observation_is_the_deployable_197_float_layout(setup, student_file):
    layout = student_layout()
    assert layout.size == 197 and layout.deployable and layout.horizon == 1
    path, net = student_file
    assert net.net[0].in_features == layout.size and net.net[-1].out_features == 29
    # The student's observation during training is the deployed checkpoint runtime's.
    policy = StudentPolicy(path, setup.joint_names)
    deployed = CheckpointPolicy(path, setup.joint_names)
    sim = G1Sim(G1ModelCfg(base_mode="free", timestep=0.005))
    from policies.base import PolicyInput, RobotState

    state = RobotState.from_sim(sim)
    positions, quats = sim.link_poses()
    for p in (policy, deployed):
        p.reset(state, setup.default_pose)
    for shift in (0.0, 0.01):  # the second tick sees the targets move
        inputs = PolicyInput(state=state, target_positions=positions + shift,
                             target_quats=quats, policy_period_s=0.02)
        mine, theirs = policy.observe(inputs), deployed.observe(inputs)
        assert mine.shape == (197,) and mine.dtype == np.float32
        np.testing.assert_array_equal(mine, theirs)
        np.testing.assert_array_equal(mine[layout.slices()["joint_pos"]],
                                      state.q.astype(np.float32))


def test_the_exported_onnx_loads_and_acts_as_the_torch_module(setup, student_file):
    path, net = student_file
    loaded = load_checkpoint(path, setup.joint_names)
    meta = loaded.metadata
    assert meta.base_mode == "free" and meta.velocity_feedforward
    assert meta.observation["name"] == "extremcontrol-student" and loaded.layout.size == 197
    obs = np.random.default_rng(3).normal(0.0, 1.0, 197).astype(np.float32)
    expected = net(torch.from_numpy(obs[None])).detach().numpy()[0]
    np.testing.assert_allclose(loaded.run(obs), expected, rtol=1e-5, atol=1e-6)
    # The training metadata travels in the same file.
    training = student_policy.read_training_metadata(path)
    assert training["horizon_s"] == 0.05
    assert training["held_out"]["clips"] == ["sub10_largebox_049"]
    # A run can start from the file again (`--init`): the same module comes back.
    again = StudentMLP.from_onnx(path)
    np.testing.assert_allclose(again.act(obs), expected, rtol=1e-6, atol=1e-7)


def test_student_by_name_runs_with_the_masks_it_was_trained_with(setup, student_file,
                                                                 monkeypatch, tmp_path):
    path, net = student_file
    sim = G1Sim(G1ModelCfg(base_mode="free", timestep=0.005))
    assert "student[:PATH]" in policy_usages() and policy_base_mode("student") == "free"
    policy = make_policy(f"student:{path}", sim)
    arms = np.array([g1.joint_group(n) == "arms" for n in sim.joint_names])
    assert policy.name == "student" and policy.base_mode == "free"
    # The soft engage it was trained under (loco-ik's loop) hands orientations over at once.
    assert policy.engage_orientations is LocoIKPolicy.engage_orientations is False
    np.testing.assert_array_equal(policy.feedforward_mask, arms)  # eta only where trained
    np.testing.assert_allclose(policy.gains[0], setup.kp)
    obs = np.zeros(197, np.float32)
    out = policy.act(obs)
    np.testing.assert_array_equal(out.gravity_compensation, arms)
    expected = setup.default_pose + setup.action_scale * net.act(obs)
    np.testing.assert_allclose(out.joint_targets, expected, atol=1e-5)
    # The shipped student: used when present, a one-line refusal naming the command if not.
    monkeypatch.setattr(student_policy, "SHIPPED_STUDENT", tmp_path / "none.onnx")
    with pytest.raises(PolicyError, match="extremcontrol train student"):
        make_policy("student", sim)
    monkeypatch.setattr(student_policy, "SHIPPED_STUDENT", path)
    assert make_policy("student", sim).checkpoint.path == path
    # The generic runtime's name for the same file runs it with its masks as well.
    generic = make_policy(f"checkpoint:{path}", sim)
    assert isinstance(generic, StudentPolicy)
    np.testing.assert_array_equal(generic.feedforward_mask, arms)
    np.testing.assert_array_equal(generic.act(obs).gravity_compensation, arms)


def test_a_student_carried_onto_the_velocity_layout_acts_as_before(student_file):
    _, net = student_file
    old, new = student_layout(), student_velocity_layout()
    widened, fresh = net.on_layout(old, new)
    where = new.slices()["ref_link_velocities"]
    expected_fresh = np.zeros(new.size, bool)
    expected_fresh[where] = True
    np.testing.assert_array_equal(fresh, expected_fresh)
    rng = np.random.default_rng(1)
    for _ in range(3):
        obs_old = rng.normal(0.0, 1.0, old.size).astype(np.float32)
        obs_new = np.empty(new.size, np.float32)
        for name, at in old.slices().items():
            obs_new[new.slices()[name]] = obs_old[at]
        obs_new[where] = rng.normal(0.0, 5.0, where.stop - where.start)  # any velocities
        np.testing.assert_allclose(widened.act(obs_new), net.act(obs_old), atol=1e-5)
    # Normalising only the new inputs leaves the old ones' statistics as they were.
    before = widened.obs_mean.clone()
    widened.set_normalisation(rng.normal(3.0, 2.0, (100, new.size)), fresh)
    np.testing.assert_array_equal(widened.obs_mean[~torch.from_numpy(fresh)],
                                  before[~torch.from_numpy(fresh)])
    assert abs(float(widened.obs_mean[where].mean()) - 3.0) < 0.3
    with pytest.raises(ValueError, match="lacks ref_link_velocities"):
        widened.on_layout(new, old)


def test_renormalising_keeps_the_actions_and_takes_the_new_datas_statistics(student_file):
    _, net = student_file
    net = StudentMLP.from_onnx(student_file[0])  # a copy: the fixture's module stays as it is
    rng = np.random.default_rng(4)
    obs = rng.normal(0.0, 1.0, (20, 197)).astype(np.float32)
    before = net(torch.from_numpy(obs)).detach().numpy()
    data = rng.normal(2.0, 3.0, (500, 197))
    net.renormalise(data)
    # The new statistics are numpy's of the data (deviations floored as set_normalisation's).
    np.testing.assert_allclose(net.obs_mean.numpy(), data.mean(axis=0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(net.obs_std.numpy(), data.std(axis=0), rtol=1e-5)
    np.testing.assert_allclose(net(torch.from_numpy(obs)).detach().numpy(), before,
                               rtol=1e-4, atol=1e-5)


def test_clipped_inputs_act_alike_beyond_the_clip_in_torch_and_in_the_onnx_file(setup,
                                                                                tmp_path):
    torch.manual_seed(1)
    net = StudentMLP(197, 29, (16,), input_clip=3.0)  # mean 0, deviation 1: inputs are z
    with pytest.raises(ValueError, match="input_clip"):
        StudentMLP(197, 29, (16,), input_clip=0.0)
    meta = student_metadata(setup.joint_names, setup.default_pose, setup.action_scale,
                            setup.kp, setup.kd, setup.policy_rate_hz)
    path = export_student(net, tmp_path / "clipped.onnx", meta,
                          {"hidden": [16], "input_clip": 3.0})
    loaded = load_checkpoint(path, setup.joint_names)
    obs = np.zeros(197, np.float32)
    far, at_clip, inside = obs.copy(), obs.copy(), obs.copy()
    far[5], at_clip[5], inside[5] = 50.0, 3.0, 2.0
    for act in (net.act, loaded.run, StudentMLP.from_onnx(path).act):
        np.testing.assert_allclose(act(far), act(at_clip), atol=1e-6)
        assert np.abs(act(inside) - act(at_clip)).max() > 1e-4  # below the clip it still reads
    assert StudentMLP.from_onnx(path).input_clip == 3.0
    with pytest.raises(ValueError, match="input_clip"):
        quick_cfg(input_clip=-1.0)


def _episode(setup, student, motion, seconds, beta, horizon_s, records=None):
    cfg = quick_cfg(horizon_s=horizon_s, episode_s=seconds, randomisation=NO_RANDOMISATION)
    return Episodes(cfg, setup).run(MotionSource(motion, "synthetic"), student, beta,
                                    np.random.default_rng(0), randomise=False,
                                    keep_inputs=True, listener=records)


def test_the_expert_sees_the_operator_h_ahead(setup, student_file):
    # h = 0.1 s is 5 policy ticks (and 12 messages at 120 Hz): after the soft engage (calibrated
    # at 1 s, engaged over 2 s) the expert's targets at tick k are the loop's own at tick k + 5.
    path, _ = student_file
    records: list = []
    result, dagger, _ = _episode(setup, StudentPolicy(path, setup.joint_names), "walk", 5.0,
                                 1.0, 0.1, records.append)
    assert not result.fell
    ahead = 5
    ticks = [k for k, r in enumerate(records) if r.time_s > 3.3 and k + ahead < len(records)]
    assert len(ticks) > 50
    for k in ticks:
        expert = dagger.expert_inputs[k]
        np.testing.assert_allclose(expert.target_positions, records[k + ahead].target_positions,
                                   atol=2e-5)
        np.testing.assert_allclose(np.abs(np.sum(expert.target_quats
                                                 * records[k + ahead].target_quats, -1)),
                                   1.0, atol=1e-6)
    # ... which is not the present: the walking pelvis moved ~3 cm in those 0.1 s.
    moved = [np.linalg.norm(dagger.expert_inputs[k].target_positions[0]
                            - records[k].target_positions[0]) for k in ticks]
    assert np.mean(moved) > 0.015


def test_a_gait_student_sees_the_clock_its_expert_steps_by(setup, student_file, tmp_path):
    # The gait terms are computed by the student's own runtime from the targets; the expected
    # values are a second loco-ik's command and gait clock replaying the expert's inputs.
    _, net = student_file
    layout = student_gait_layout()
    assert layout.size == 240 and layout.deployable
    widened, _ = net.on_layout(student_layout(), layout)
    cfg = quick_cfg()
    meta = student_metadata(setup.joint_names, setup.default_pose, setup.action_scale,
                            setup.kp, setup.kd, setup.policy_rate_hz, layout.name)
    training = {"horizon_s": 0.0, "feedforward_joints": list(setup.feedforward_joints),
                "gravity_compensation_joints": list(setup.gravity_joints),
                "gait_command": expert_command_settings(cfg), "hidden": [32, 16]}
    path = export_student(widened, tmp_path / "gait.onnx", meta, training)
    result, dagger, _ = _episode(setup, StudentPolicy(path, setup.joint_names), "walk", 6.0,
                                 1.0, 0.0)
    assert not result.fell
    shadow = LocoIKPolicy(setup.joint_names)
    expert_setup(shadow, cfg)
    shadow.reset(dagger.expert_inputs[0].state, setup.default_pose)
    at = layout.slices()
    walking = 0
    for k, inputs in enumerate(dagger.expert_inputs):
        command = shadow.observe(inputs).command
        phase = shadow.net.phase
        np.testing.assert_allclose(result.observations[k][at["gait_command"]], command,
                                   atol=1e-5)
        np.testing.assert_allclose(result.observations[k][at["gait_clock"]],
                                   np.concatenate([np.cos(phase), np.sin(phase)]), atol=1e-5)
        walking += not shadow.net.standing
    # Both states were seen: standing until the walk starts (3 s), then stepping.
    assert 50 < walking < len(dagger.expert_inputs) - 50


def test_dagger_labels_are_the_experts_actions_on_the_students_states(setup, student_file):
    path, net = student_file
    records: list = []
    result, dagger, _ = _episode(setup, StudentPolicy(path, setup.joint_names), "reciprocate",
                                 1.2, 0.0, 0.0, records.append)
    assert all(dagger.student_acted)
    # The robot followed the student: the applied targets are the student's actions.
    student_targets = setup.default_pose + setup.action_scale * np.array(
        [net.act(o) for o in result.observations])
    np.testing.assert_allclose(np.array([r.action for r in records]), student_targets,
                               atol=1e-4)
    # A second loco-ik fed the same inputs gives the labels: the expert's answer on those
    # states, which are not the student's.
    shadow = LocoIKPolicy(setup.joint_names)
    expert_setup(shadow, quick_cfg())  # configured as the episode's expert
    shadow.reset(dagger.expert_inputs[0].state, setup.default_pose)
    for k, inputs in enumerate(dagger.expert_inputs):
        np.testing.assert_array_equal(inputs.state.q, records[k].q)  # the visited state
        targets = shadow.act(shadow.observe(inputs)).joint_targets
        np.testing.assert_allclose(result.labels[k], (targets - setup.default_pose)
                                   / setup.action_scale, atol=1e-4)
    assert np.abs(result.labels - np.array([net.act(o) for o in result.observations])).max() > 0.5


def test_randomised_physics_lives_in_a_private_copy_of_the_model():
    shared = shared_g1_model(G1ModelCfg(base_mode="free", timestep=0.005))
    mass = shared.body_mass.copy()
    private = PrivateModel(shared)
    drawn = private.draw(RandomisationCfg(mass_scale=0.1, friction_scale=0.3),
                         np.random.default_rng(1))
    np.testing.assert_array_equal(shared.body_mass, mass)  # the shared model is untouched
    assert not np.allclose(private.model.body_mass[1:], mass[1:])
    assert drawn["mass_kg"] == pytest.approx(private.model.body_mass.sum())
    sim = G1Sim(G1ModelCfg(base_mode="free", timestep=0.005))
    private.install(sim)
    assert sim.model is private.model
    sim.step(np.zeros(29))
    assert np.isfinite(sim.q).all()
    with pytest.raises(ValueError):
        private.install(sim)  # not a simulation of the shared model any more


def test_a_delayed_stream_delivers_in_order_late_by_at_most_its_delay():
    class Clock:
        source = "synthetic"

        def payloads_until(self, t_s):
            n0 = getattr(self, "n", 0)
            self.n = int(t_s * 100) + 1
            return [(round(k * 1e7), b"%d" % k) for k in range(n0, self.n)]

    stream = DelayedStream(Clock(), 0.03, np.random.default_rng(0))
    arrived = []
    for tick in range(1, 101):
        arrived += stream.payloads_until(tick * 0.02)
    arrival = np.array([a for a, _ in arrived])
    capture = np.array([int(p) * 1e7 for _, p in arrived])
    assert [int(p) for _, p in arrived] == list(range(len(arrived)))  # none lost, in order
    assert np.all(np.diff(arrival) >= 0) and np.all(arrival >= capture)
    assert np.all(arrival - capture <= 0.03e9 + 1e7) and np.mean(arrival - capture) > 5e6


def test_clips_are_split_whole_and_a_held_out_clip_is_never_trained_on(tmp_path):
    for name in ("a", "b", "c"):
        (tmp_path / f"{name}.pt").write_bytes(b"")
    split = split_clips(tmp_path, None, ("b", "z"))
    assert [c.name for c in split.train] == ["a", "c"]
    assert [c.name for c in split.held_out] == ["b"] and split.missing == ("z",)
    with pytest.raises(ValueError):
        split_clips(tmp_path, ("a", "b"), ("b",))
    with pytest.raises(ValueError):
        quick_cfg(clips=("b",), held_out_clips=("b",))


def test_the_average_of_iterates_acts_as_the_module_with_the_mean_weights(setup, tmp_path):
    meta = student_metadata(setup.joint_names, setup.default_pose, setup.action_scale,
                            setup.kp, setup.kd, setup.policy_rate_hz)
    data = np.random.default_rng(5).normal(0.0, 0.5, (64, 197))
    deploy = {"horizon_s": 0.0, "feedforward_joints": list(setup.feedforward_joints),
              "gravity_compensation_joints": list(setup.gravity_joints)}
    nets, files = [], []
    for k in range(3):  # iterates of one run: one normalisation, different weights
        torch.manual_seed(10 + k)
        net = StudentMLP(197, 29, (16, 8), input_clip=3.0)
        net.set_normalisation(data)
        nets.append(net)
        files.append(export_student(net, tmp_path / f"iter{k}.onnx", meta,
                                    {**deploy, "hidden": [16, 8], "input_clip": 3.0,
                                     "iterations": k}))
    out = tmp_path / "average.onnx"
    summary = average_students(files, out)
    assert summary["out"] == str(out) and summary["size_bytes"] == out.stat().st_size
    # Independent: torch's mean of the state dicts, run by torch itself.
    mean = StudentMLP(197, 29, (16, 8), input_clip=3.0)
    mean.load_state_dict({k: torch.stack([n.state_dict()[k].float() for n in nets]).mean(0)
                          for k in nets[0].state_dict()})
    obs = np.random.default_rng(6).normal(0.0, 1.0, (5, 197)).astype(np.float32)
    loaded = load_checkpoint(out, setup.joint_names)
    for x in obs:
        np.testing.assert_allclose(loaded.run(x), mean.act(x), rtol=1e-5, atol=1e-6)
    assert np.abs(loaded.run(obs[0]) - nets[-1].act(obs[0])).max() > 1e-3  # not the last one
    entry = student_policy.read_training_metadata(out)
    assert entry["averaged_from"] == [f.name for f in files] and entry["iterations"] == 2
    StudentPolicy(out, setup.joint_names)  # deployable by name like any student
    # Another run's normalisation, another width, or one file: refused, nothing written.
    other = StudentMLP(197, 29, (16, 8), input_clip=3.0)
    other.set_normalisation(data + 1.0)
    stranger = export_student(other, tmp_path / "other.onnx", meta,
                              {**deploy, "hidden": [16, 8], "input_clip": 3.0})
    wider = export_student(StudentMLP(197, 29, (32, 8), input_clip=3.0), tmp_path / "w.onnx",
                           meta, {**deploy, "hidden": [32, 8], "input_clip": 3.0})
    refused = tmp_path / "refused.onnx"
    for bad, match in (([files[0], stranger], "obs_mean"), ([files[0], wider], "hidden"),
                       ([files[0]], "two or more")):
        with pytest.raises(CheckpointError, match=match):
            average_students(bad, refused)
        assert not refused.exists()
    with pytest.raises(UsageError, match="where to write"):
        average_arguments([str(files[0]), str(files[1])])
    with pytest.raises(UsageError, match="no such file"):
        average_arguments(["--out", str(refused), str(files[0]), str(tmp_path / "none.onnx")])
    assert average_arguments(["--out", "x.onnx", str(files[0]), str(files[1])]) == (
        "x.onnx", [str(files[0]), str(files[1])])


def test_the_command_line_takes_the_quick_variant_and_refuses_unknown_targets():
    cfg = train_config(["student", "--quick", "--horizon-s", "0", "--iterations", "2"])
    assert isinstance(cfg, QuickTrainCfg) and cfg.quick
    assert cfg.horizon_s == 0.0 and cfg.iterations == 2 and cfg.minutes == 3.0
    full = train_config(["student", "--dr.mass-scale", "0.1"])
    assert not full.quick and full.randomisation.mass_scale == 0.1 and full.iterations == 16
    with pytest.raises(UsageError):
        train_config(["teacher"])
    with pytest.raises(UsageError):
        train_config([])
    with pytest.raises(UsageError, match="train average --out"):
        train_config(["average", "--iterations", "2"])  # files, not training options


@pytest.mark.slow
def test_a_tiny_run_writes_the_student_its_log_and_curve_and_the_loss_falls(tmp_path):
    from policies.training.train import train_student

    cfg = quick_cfg(iterations=2, motions=("reciprocate",), episode_s=4.0, epochs=40,
                    batch_size=64, eval_s=1.0, hidden=(32,), init=None,
                    out=str(tmp_path / "s.onnx"), keep_iterations=True)
    log = train_student(cfg, progress=False)
    assert log["checks"]["loss_fell"]
    assert (tmp_path / "s.onnx").stat().st_size == log["size_bytes"] > 0
    assert json.loads((tmp_path / "s.train.json").read_text())["training"]["iterations"] == 2
    assert (tmp_path / "s.train.png").read_bytes()[:4] == b"\x89PNG"
    training = student_policy.read_training_metadata(tmp_path / "s.onnx")
    assert training["data"]["synthetic_motions"] == ["reciprocate"]
    assert training["samples"] == sum(it["samples_new"] for it in log["iterations"])
    assert [it["beta"] for it in log["iterations"]] == [1.0, cfg.beta_decay]
    assert log["stays_up"][0]["motion"] == "reciprocate"
    # Every iteration's student is kept, each loadable by name with its own training entry.
    kept = sorted((tmp_path / "s.iterations").glob("iter*.onnx"))
    assert [p.name for p in kept] == ["iter0.onnx", "iter1.onnx"]
    assert student_policy.read_training_metadata(kept[0])["iterations"] == 0
