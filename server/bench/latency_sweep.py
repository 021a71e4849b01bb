"""`extremcontrol experiment latency-sweep`: the paper's latency table (Table latency-ablate),
in simulation.

Headless lock-step runs of the reciprocating hand motion at 0.5 Hz over η; each row has the
end-to-end latency ℓ_overall (operator's right hand → robot's right hand) and the control delay
ℓ_control (q_t → q of the moving arm joints), and a least-squares line ℓ_overall = a·ℓ_control + b
is fitted across rows. The paper's robot, with a learned policy, gives a = 0.58, b = 32 ms.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field

import numpy as np

from controller.theory import zoh_delay
from server.app.headless import HeadlessCfg, OperatorCfg, run_headless
from server.loop.teleop_loop import LoopCfg
from server.operators.synthetic_operator import MotionCfg

PAPER_FIT = {"a": 0.58, "b_ms": 32.0}
PAPER_TABLE_MS = {  # Table latency-ablate (VR): η -> (ℓ_overall, ℓ_control)
    0.0: (155, 205), 0.2: (131, 168), 0.4: (104, 130), 0.6: (82, 92), 0.8: (69, 62),
    0.9: (64, 47)}


@dataclass(kw_only=True)
class LatencySweepCfg:
    """Attributes:
    etas: Feedforward ratios to run.
    omega_n: Natural frequency [rad/s].
    duration_s: Simulated seconds per run.
    frequency_hz: Reciprocating motion frequency.
    policy: The policy to run.
    policy_hz: Policy rate.
    """

    etas: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6, 0.8, 0.9)
    omega_n: float = 10.0
    duration_s: float = 20.0
    frequency_hz: float = 0.5
    policy: str = "ik"
    policy_hz: float = 50.0
    stream_hz: float = 120.0
    extra: dict = field(default_factory=dict)


def run_latency_sweep(cfg: LatencySweepCfg, progress: bool = True) -> dict:
    """Run every η; returns rows, the fit and the paper's numbers."""
    from tqdm import tqdm

    rows = []
    omega = 2 * math.pi * cfg.frequency_hz
    period = 1.0 / cfg.policy_hz
    for eta in tqdm(cfg.etas, desc="latency sweep", disable=not progress, file=sys.stderr):
        report = run_headless(HeadlessCfg(
            loop=LoopCfg(realtime=False, eta=eta, omega_n=cfg.omega_n, policy=cfg.policy,
                         policy_hz=cfg.policy_hz),
            duration_s=cfg.duration_s,
            operator=OperatorCfg(motion=MotionCfg(motion="reciprocate",
                                                  frequency_hz=cfg.frequency_hz),
                                 rate_hz=cfg.stream_hz)), progress=False)
        hold = 1e3 * float(zoh_delay(omega, cfg.omega_n, eta, period))
        rows.append({
            "eta": eta, "omega_n": cfg.omega_n, "policy": report["policy"],
            "overall_ms": report["e2e_latency_ms"], "control_ms": report["control_delay_ms"],
            "theory_control_ms": hold, "theory_overall_ms": hold + 500.0 / cfg.stream_hz,
            "tracking": report["tracking"],
        })
    valid = [r for r in rows if r["overall_ms"] is not None and r["control_ms"] is not None]
    fit = None
    if len(valid) >= 2:
        x = np.array([r["control_ms"] for r in valid])
        y = np.array([r["overall_ms"] for r in valid])
        a, b = np.polyfit(x, y, 1)
        residual = y - (a * x + b)
        r2 = 1.0 - residual.var() / y.var() if y.var() > 0 else 1.0
        fit = {"a": float(a), "b_ms": float(b), "r2": float(r2)}
    return {"experiment": "latency-sweep", "rows": rows, "fit": fit, "paper_fit": PAPER_FIT,
            "paper_table_ms": {str(k): v for k, v in PAPER_TABLE_MS.items()},
            "motion": f"reciprocate {cfg.frequency_hz} Hz", "duration_s": cfg.duration_s}


def plot_latency_sweep(result: dict, path: str) -> None:
    """ℓ_overall and ℓ_control against η (ours and the paper's), and ℓ_overall vs ℓ_control."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    eta = [r["eta"] for r in rows]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.plot(eta, [r["overall_ms"] for r in rows], "o-", label="ℓ_overall (this stack)")
    left.plot(eta, [r["control_ms"] for r in rows], "s-", label="ℓ_control (this stack)")
    left.plot(eta, [r["theory_overall_ms"] for r in rows], "k--", lw=1, label="theory")
    paper = sorted((float(k), v) for k, v in result["paper_table_ms"].items())
    left.plot([p[0] for p in paper], [p[1][0] for p in paper], "o:", color="gray", alpha=0.7,
              label="ℓ_overall (paper, real G1)")
    left.plot([p[0] for p in paper], [p[1][1] for p in paper], "s:", color="silver",
              label="ℓ_control (paper, real G1)")
    left.set_xlabel("velocity feedforward ratio η")
    left.set_ylabel("latency [ms]")
    left.legend(fontsize=8)
    left.grid(alpha=0.3)
    x = np.array([r["control_ms"] for r in rows], dtype=float)
    y = np.array([r["overall_ms"] for r in rows], dtype=float)
    right.plot(x, y, "o", label="this stack")
    xs = np.linspace(0, max(np.nanmax(x), 210), 10)
    if result["fit"]:
        fit = result["fit"]
        right.plot(xs, fit["a"] * xs + fit["b_ms"], "-",
                   label=f"fit: {fit['a']:.2f}·ℓ_control + {fit['b_ms']:.0f} ms")
    right.plot(xs, PAPER_FIT["a"] * xs + PAPER_FIT["b_ms"], "--", color="gray",
               label="paper: 0.58·ℓ_control + 32 ms")
    right.set_xlabel("ℓ_control [ms]")
    right.set_ylabel("ℓ_overall [ms]")
    right.legend(fontsize=8)
    right.grid(alpha=0.3)
    fig.tight_layout()
    tmp = f"{path}.tmp.png"
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)
