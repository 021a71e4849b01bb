"""The shipped student against `loco-ik` on the same motions, in the same loop (issue 17, item 3).

Each synthetic motion with its default parameters (`pace`: back and forth over 3 m at up to 1.4
m/s) and each named real clip (OMOMO or DeepMimic; played forwards, then backwards, and so on: a
long run on a short real recording without a jump), streamed at 120 Hz into the server's loop in
lock-step exactly as training evaluates (`policies.training.rollout.make_loop`: dt_sim 5 ms, 50 Hz,
η 0.9, ω_n 10, free base), once with `student[:PATH]` and once with `loco-ik`. Per run: whether the
pelvis stayed above 0.6 m, its lowest height, pelvis E_pos, hands E_l_pos and E_l_rot (means over
the teleoperated ticks), and the policy stage's p50 / p99 [ms]. `loco-ik-before` is `loco-ik` with
its command clips and yaw gain as they were before issue 17 (`LOCO_IK_BEFORE`). `--wobble S` plays
the synthetic motions with the training's reference wobble of scale S
(`policies.training.reference_wobble`: the pelvis, torso and feet roll and pitch as a person's do;
`--twist T` also turns them about the vertical, leans the torso and deepens the pelvis's bend,
`--swing A` swings the whole operator about the vertical by up to A rad, `--facing F` turns it to a
constant angle within ±F rad of the way it moves: walks backwards, `--limbs L` moves the arms about
the shoulders and kicks the feet), drawn from `--wobble-seed` plus the motion's index, the same for
every policy.

    python docs/scripts/student_vs_loco_ik.py [--student FILE] [--seconds 30] \
        [--motions walk pace] [--clips sub10_largebox_049] \
        [--policies student loco-ik loco-ik-before] [--wobble 1.5] [--twist 1.5] [--swing 1.2] \
        [--facing 3.14] [--limbs 1] [--fallback-policy loco-ik] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from controller import tracking_errors
from policies.training.config import TrainCfg
from policies.training.motions import ROOT, clip_files
from policies.training.reference_wobble import ReferenceWobble, draw_wobble
from policies.training.rollout import STREAM_HZ, make_loop
from server.bench.floor_bench import ClipOperator
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MOTIONS, MotionCfg, SyntheticOperator

#: `loco-ik` as it was before issue 17 (commands clipped at 0.8 m/s and 1 rad/s, yaw gain 1):
#: run beside today's to show what the new defaults changed.
LOCO_IK_BEFORE = {"max_forward_mps": 0.8, "max_yaw_rate": 1.0, "yaw_gain": 1.0}


def run(policy: str, motion: str, seconds: float, cfg: TrainCfg, wobble: float = 0.0,
        wobble_seed: int = 0, twist: float = 0.0, swing: float = 0.0,
        facing: float = 0.0, limbs: float = 0.0, fallback: str | None = None) -> dict:
    before = policy == "loco-ik-before"
    if before:
        policy = "loco-ik"
    operator: object
    if motion in MOTIONS:
        operator = SyntheticOperator(motion=MotionCfg(motion=motion))
        if max(wobble, twist, swing, facing, limbs) > 0.0:
            rng = np.random.default_rng(wobble_seed + MOTIONS.index(motion))
            operator = ReferenceWobble(operator, draw_wobble(rng, wobble, twist, swing, facing,
                                                             limbs))
    else:  # a clip: data/clips/<name>.pt or .npz
        operator = ClipOperator(clip_files(ROOT / cfg.clip_dir)[motion], ping_pong=True)
    loop = make_loop(cfg, SyntheticStream(operator, source="synthetic", rate_hz=STREAM_HZ),
                     policy=policy, fallback_policy=fallback)
    if before:
        for name, value in LOCO_IK_BEFORE.items():
            setattr(loop.policy.cfg, name, value)
    records: list = []
    loop.listeners.append(records.append)
    monitor = getattr(loop.policy, "input_range", None)  # a student's
    flagged: dict = {}  # when its inputs were first unlike training, and the input furthest out
    below_s = None  # when the pelvis first went below 0.6 m
    start = time.perf_counter()
    for _ in range(round(seconds / loop.cfg.policy_period_s)):
        loop.tick()
        now = round(loop.ticks * loop.cfg.policy_period_s, 2)
        if monitor is not None and not flagged and monitor.unlike_training:
            summary = monitor.summary()
            flagged = {"inputs_unlike_from_s": now, "inputs_worst_then": summary["worst_input"],
                       "inputs_worst_z_then": summary["worst_z"]}
        if below_s is None and loop.pelvis_height_min_m < 0.6:
            below_s = now
        if loop.pelvis_height_min_m < 0.3:
            break
    wall = time.perf_counter() - start
    tracked = [r for r in records if r.target_positions is not None]
    out = {"policy": "loco-ik-before" if before else policy.split(":")[0], "motion": motion,
           "simulated_s": round(loop.ticks * loop.cfg.policy_period_s, 2),
           "pelvis_min_m": round(float(loop.pelvis_height_min_m), 3),
           "stayed_up": bool(loop.pelvis_height_min_m > 0.6 and loop.policy_errors == 0),
           "wobble": wobble if motion in MOTIONS else 0.0,
           "twist": twist if motion in MOTIONS else 0.0,
           "swing": swing if motion in MOTIONS else 0.0,
           "facing": facing if motion in MOTIONS else 0.0,
           "limbs": limbs if motion in MOTIONS else 0.0,
           "wall_s": round(wall, 1)}
    if below_s is not None:
        out["pelvis_below_0p6_at_s"] = below_s
    if loop.handover is not None:
        out["handover_at_s"] = loop.handover["at_s"]
        out["handover_to"] = loop.handover["to"]
    inputs = loop.policy_inputs()  # a student's: seconds its inputs were unlike training
    if inputs is not None:
        out["inputs_unlike_training_s"] = inputs["unlike_s"]
        out["inputs_peak_median_z"] = inputs["peak_median_z"]
        out.update(flagged)
    if tracked:
        p, q, tp, tq = (np.array([getattr(r, k) for r in tracked]) for k in (
            "link_positions", "link_quats", "target_positions", "target_quats"))
        hands = ["left_hand", "right_hand"]
        out["pelvis_E_pos_m"] = round(float(tracking_errors(p, q, tp, tq,
                                                            links=["pelvis"]).E_pos), 4)
        errors = tracking_errors(p, q, tp, tq, links=hands)
        out["hands_E_l_pos_m"] = round(float(errors.E_l_pos), 4)
        out["hands_E_l_rot_rad"] = round(float(errors.E_l_rot), 4)
    stage = np.array([r.stage_ms.get("policy", np.nan) for r in records], float)
    stage = stage[np.isfinite(stage)]
    if stage.size:
        out["policy_ms_p50"] = round(float(np.median(stage)), 3)
        out["policy_ms_p99"] = round(float(np.percentile(stage, 99)), 3)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--student", default=None, help="a student ONNX (default: the shipped)")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--motions", nargs="*", default=list(MOTIONS), choices=list(MOTIONS))
    parser.add_argument("--clips", nargs="*", default=[],
                        help="clips in data/clips/: OMOMO (docs/scripts/clip_through_bridge.py), "
                        "DeepMimic (docs/scripts/deepmimic_clips.py)")
    parser.add_argument("--policies", nargs="+", default=["student", "loco-ik"],
                        choices=["student", "loco-ik", "loco-ik-before"])
    parser.add_argument("--wobble", type=float, default=0.0,
                        help="reference wobble scale on the synthetic motions (0: none)")
    parser.add_argument("--wobble-seed", type=int, default=0)
    parser.add_argument("--twist", type=float, default=0.0,
                        help="the wobble's twist scale (draw_wobble's twist)")
    parser.add_argument("--swing", type=float, default=0.0,
                        help="the wobble's largest swing [rad] (draw_wobble's swing)")
    parser.add_argument("--facing", type=float, default=0.0,
                        help="the wobble's largest constant turn [rad] (draw_wobble's facing)")
    parser.add_argument("--limbs", type=float, default=0.0,
                        help="the wobble's arm and foot moves, scale in [0, 1] (draw_limbs)")
    parser.add_argument("--fallback-policy", default=None,
                        help="the loop's fallback policy (LoopCfg.fallback_policy), e.g. loco-ik")
    parser.add_argument("--json", default="-")
    args = parser.parse_args()
    cfg = TrainCfg()
    if not 0.0 <= args.limbs <= 1.0:
        parser.error(f"--limbs must be within [0, 1], got {args.limbs}")
    try:
        found = clip_files(ROOT / cfg.clip_dir)
        for clip in args.clips:
            if clip in found:
                ClipOperator(found[clip])  # a file that does not read fails here, in one line
    except ValueError as error:
        parser.error(str(error))
    missing = [c for c in args.clips if c not in found]
    if missing:
        parser.error(f"no clip {', '.join(missing)} in {cfg.clip_dir}/: fetch the clips with "
                     "docs/scripts/clip_through_bridge.py (OMOMO) or "
                     "docs/scripts/deepmimic_clips.py (DeepMimic)")
    student = "student" if args.student is None else f"student:{args.student}"
    policies = [student if p == "student" else p for p in args.policies]
    rows = []
    for motion in [*args.motions, *args.clips]:
        for policy in policies:
            rows.append(run(policy, motion, args.seconds, cfg, args.wobble, args.wobble_seed,
                            args.twist, args.swing, args.facing, args.limbs,
                            args.fallback_policy))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    text = json.dumps({"script": "docs/scripts/student_vs_loco_ik.py", "seconds": args.seconds,
                       "student": args.student or "policies/checkpoints/student.onnx",
                       "timestep": cfg.timestep, "eta": cfg.eta, "rows": rows}, indent=1)
    if args.json == "-":
        print(text)
    else:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
