"""`loco-ik` through the server's own loop: free base, the holosoma locomotion net on the legs,
IK on the arms, the synthetic operator walking and turning (issue 7's acceptance runs)."""

from __future__ import annotations

import numpy as np
import pytest

from server.app.headless import HeadlessCfg, OperatorCfg, build_report
from server.bench.loco_ik_bench import run_motion
from server.io.ingest import FrameStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.synthetic_operator import MotionCfg


def run(motion: str, duration_s: float):
    """`motion` for `duration_s` through the bench's lock-step run (server/bench/loco_ik_bench.py)
    at the product's physics step; the headless report and the (N, 2) foot forces [N]."""
    loop_cfg = LoopCfg(realtime=False, policy="loco-ik")
    result = run_motion(motion, duration_s, timestep=loop_cfg.timestep)
    assert not result.fell and result.simulated_s == pytest.approx(duration_s)
    cfg = HeadlessCfg(loop=loop_cfg, duration_s=duration_s,
                      operator=OperatorCfg(motion=MotionCfg(motion=motion)))
    return build_report(result.loop, cfg, result.wall_s, result.loop.store), result.foot_forces


def support_switches(forces: np.ndarray, weight_n: float) -> int:
    """How often the foot carrying most of the weight changes (a stance foot lifting off)."""
    carrying = np.where(forces[:, 0] > 0.8 * weight_n, 0,
                        np.where(forces[:, 1] > 0.8 * weight_n, 1, -1))
    single = carrying[carrying >= 0]
    return int(np.count_nonzero(np.diff(single)))


@pytest.mark.slow
def test_walking_and_turning_for_60_s_stays_up_alternates_feet_and_tracks():
    report, forces = run("walk_turn", 60.0)
    assert report["policy"] == "loco-ik" and report["base_mode"] == "free"
    assert report["pelvis_height_min_m"] > 0.5
    weight = 33.34 * 9.81  # the G1's mass (model subtree mass) times g
    # The gait clock is 1 s: ~2 support changes a second while walking (54 s of it here).
    assert support_switches(forces, weight) >= 40
    by_link = report["tracking_by_link"]
    assert by_link["pelvis"]["E_pos"] <= 0.35  # the paper's robot: 0.07-0.34 m
    for hand in ("left_hand", "right_hand"):
        assert by_link[hand]["E_l_pos"] <= 0.08, by_link


@pytest.mark.slow
def test_standing_and_reaching_keeps_the_hands_within_5_cm():
    report, forces = run("reach", 30.0)
    assert report["pelvis_height_min_m"] > 0.6
    for hand in ("left_hand", "right_hand"):
        assert report["tracking_by_link"][hand]["E_l_pos"] <= 0.05, report["tracking_by_link"]


def test_loco_ik_runs_the_network_its_argument_names_with_that_networks_gains():
    pytest.importorskip("holosoma_inference")
    from policies.locomotion import LocomotionCfg, LocomotionNet
    from server.errors import CommandRejected
    from server.loop import commands as cmd

    loop = TeleopLoop(LoopCfg(realtime=False, policy="loco-ik:fastsac", timestep=0.005),
                      FrameStore())
    # The gains the FastSAC network's own metadata carries, read without the loop.
    net = LocomotionNet(LocomotionCfg(model="fastsac"))
    assert loop.policy.net.path == net.path != LocomotionNet(LocomotionCfg(model="ppo")).path
    records = []
    loop.listeners.append(records.append)
    loop.run_lockstep(0.1)
    legs = loop.policy.gain_mask
    assert len(records) == 5
    names = loop.sim.joint_names
    expected_kp = np.array([net.kp[net.joint_names.index(names[j])] for j in np.flatnonzero(legs)])
    np.testing.assert_allclose(records[-1].kp[legs], expected_kp)
    np.testing.assert_array_equal(records[-1].eta[legs], 0.0)  # feedforward on the arms only
    # A network that does not exist is refused, and the loop keeps the one it runs.
    future = loop.submit(cmd.SetPolicy("loco-ik:no-such-net"))
    loop.tick()
    with pytest.raises(CommandRejected, match="no-such-net"):
        future.result(timeout=1)
    assert loop.policy.net.cfg.model == "fastsac"
