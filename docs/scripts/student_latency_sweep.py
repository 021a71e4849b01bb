"""ℓ_overall against ℓ_control over η for students trained with and without the future (issue 17).

The paper's robot leads its operator: its learned policy, trained with a teacher that sees the
reference's future, gives ℓ_overall = 0.58·ℓ_control + 32 ms over η (Table latency-ablate); a
policy that only follows gives a slope of about 1. Each policy named here runs the reciprocating
hand at 0.5 Hz (the paper's table motion) in the training's own lock-step loop
(`policies.training.rollout.make_loop`: dt_sim 5 ms, 50 Hz, ω_n 10, free base, operator at
120 Hz) at each η, the velocity feedforward acting on the joints the policy's mask names (the
arms, for the students and `loco-ik` alike). ℓ_overall is the loop's end-to-end estimate
(operator's hand → robot's hand) and ℓ_control its control-delay estimate (q_t → q of the moving
arm joints), both over the run from 2 s after calibration (as the headless report). Per policy
a least-squares line ℓ_overall = a·ℓ_control + b over its η rows.

    python docs/scripts/student_latency_sweep.py --policy student:H005.onnx student:H0.onnx \
        loco-ik [--etas 0 0.3 0.6 0.9] [--seconds 20] [--json OUT] [--plot PNG]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import numpy as np

from policies.training.config import TrainCfg
from policies.training.rollout import STREAM_HZ, make_loop
from server.bench.latency_sweep import PAPER_FIT, PAPER_TABLE_MS
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MotionCfg, SyntheticOperator

SETTLE_S = 2.0  # after calibration, as HeadlessCfg.settle_s
FREQUENCY_HZ = 0.5


def run(policy: str, eta: float, seconds: float) -> dict:
    """One lock-step run; the two latency estimates and the hands' tracking."""
    cfg = dataclasses.replace(TrainCfg(), eta=eta)
    operator = SyntheticOperator(motion=MotionCfg(motion="reciprocate",
                                                  frequency_hz=FREQUENCY_HZ))
    loop = make_loop(cfg, SyntheticStream(operator, source="synthetic", rate_hz=STREAM_HZ),
                     policy=policy)
    for _ in range(round(seconds / loop.cfg.policy_period_s)):
        loop.tick()
        if loop.pelvis_height_min_m < 0.3:
            break
    row = {"policy": policy, "eta": eta, "simulated_s": round(loop.sim.time, 2),
           "stayed_up": bool(loop.pelvis_height_min_m > 0.6),
           "horizon_s": getattr(loop.policy, "horizon_s", None)}
    if loop.calibrated_at_s is None:
        return row | {"overall_ms": None, "control_ms": None, "reason": "never calibrated"}
    window = max(loop.sim.time - loop.calibrated_at_s - SETTLE_S, 1.0)
    estimates = loop.latency.estimates(window)
    row.update(overall_ms=estimates["end_to_end"]["value_ms"],
               control_ms=estimates["control_delay"]["value_ms"],
               reasons=[e["reason"] for e in estimates.values() if e["reason"]],
               tracking=loop.tracking_means())
    return row


def fit(rows: list[dict]) -> dict | None:
    """ℓ_overall = a·ℓ_control + b over the rows with both estimates (None below two)."""
    valid = [r for r in rows if r["overall_ms"] is not None and r["control_ms"] is not None]
    if len(valid) < 2:
        return None
    x = np.array([r["control_ms"] for r in valid])
    y = np.array([r["overall_ms"] for r in valid])
    a, b = np.polyfit(x, y, 1)
    residual = y - (a * x + b)
    r2 = 1.0 - residual.var() / y.var() if y.var() > 0 else 1.0
    return {"a": round(float(a), 3), "b_ms": round(float(b), 2), "r2": round(float(r2), 4),
            "rows": len(valid)}


def plot(result: dict, path: str) -> None:
    """ℓ_overall against ℓ_control, a line per policy, the paper's line and table beside."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for name, entry in result["policies"].items():
        valid = [r for r in entry["rows"] if r["overall_ms"] is not None
                 and r["control_ms"] is not None]
        x = [r["control_ms"] for r in valid]
        (line,) = ax.plot(x, [r["overall_ms"] for r in valid], "o", label=name)
        for r in valid:
            ax.annotate(f"η={r['eta']:g}", (r["control_ms"], r["overall_ms"]), fontsize=7,
                        textcoords="offset points", xytext=(4, -8))
        if entry["fit"] and x:
            xs = np.linspace(min(x), max(x), 2)
            ax.plot(xs, entry["fit"]["a"] * xs + entry["fit"]["b_ms"], "-",
                    color=line.get_color(),
                    label=f"  {entry['fit']['a']:.2f}·ℓ_control {entry['fit']['b_ms']:+.0f} ms")
    paper = np.array(list(PAPER_TABLE_MS.values()), float)
    ax.plot(paper[:, 1], paper[:, 0], "k^", label="paper, real G1 (Table latency-ablate)")
    xs = np.linspace(paper[:, 1].min(), paper[:, 1].max(), 2)
    ax.plot(xs, PAPER_FIT["a"] * xs + PAPER_FIT["b_ms"], "k--", label="paper: 0.58·ℓ_control "
            "+ 32 ms")
    ax.plot(xs, xs, ":", color="grey", label="ℓ_overall = ℓ_control")
    ax.set_xlabel("ℓ_control [ms]")
    ax.set_ylabel("ℓ_overall [ms]")
    ax.set_title(f"reciprocating hand {FREQUENCY_HZ} Hz, lock-step, η sweep")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", nargs="+", required=True,
                        help="policies to sweep (student:PATH, loco-ik, ...)")
    parser.add_argument("--etas", nargs="+", type=float, default=[0.0, 0.3, 0.6, 0.9])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--json", default="-")
    parser.add_argument("--plot", default=None)
    args = parser.parse_args()
    result: dict = {"script": "docs/scripts/student_latency_sweep.py",
                    "motion": f"reciprocate {FREQUENCY_HZ} Hz", "seconds": args.seconds,
                    "paper_fit": PAPER_FIT, "policies": {}}
    for policy in args.policy:
        rows = []
        for eta in args.etas:
            rows.append(run(policy, eta, args.seconds))
            print(json.dumps({k: v for k, v in rows[-1].items() if k != "tracking"}),
                  file=sys.stderr, flush=True)
        result["policies"][policy] = {"rows": rows, "fit": fit(rows)}
        print(policy, result["policies"][policy]["fit"], file=sys.stderr, flush=True)
    text = json.dumps(result, indent=1)
    if args.json == "-":
        print(text)
    else:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    if args.plot:
        plot(result, args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
