"""The optical-flow latency figure: both standardised waveforms, as recorded and aligned, per row;
for a validation run also the estimate against the injected delay (matplotlib, Agg, written
atomically)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from controller.optical_flow_delay import VideoLatency

HUMAN, ROBOT = "tab:purple", "tab:orange"  # the paper's colours


def plot_optical_flow(report: dict, estimates: list[VideoLatency], path: str | os.PathLike,
                      show_s: float = 4.0) -> None:
    """One panel per row: the operator's standardised signal, the robot's as recorded (faint)
    and shifted back by the estimated latency (aligned), over the first `show_s` seconds; a
    validation run adds the error of the optical-flow and the link cross-correlation estimates
    against the truth (`expected_ms`) per injected delay, with the one-frame band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["rows"]
    validation = report.get("mode") == "validation"
    panels = len(rows) + (1 if validation else 0)
    fig, axes = plt.subplots(panels, 1, figsize=(9, 2.3 * panels), squeeze=False)
    for ax, row, estimate in zip(axes[:, 0], rows, estimates, strict=False):
        t = np.arange(estimate.operator.size) / estimate.fps
        keep = t <= show_s
        ax.plot(t[keep], estimate.operator[keep], color=HUMAN, lw=1.6, label="operator")
        ax.plot(t[keep], estimate.robot[keep], color=ROBOT, lw=1.0, alpha=0.35,
                label="robot (as recorded)")
        lag = estimate.latency_s
        if lag is not None:
            ax.plot(t[keep] - lag, estimate.robot[keep], color=ROBOT, lw=1.6,
                    label=f"robot shifted by −{1e3 * lag:.1f} ms")
        title = ("no estimate: " + (row.get("reason") or "") if lag is None else
                 f"estimated {row['estimated_ms']:.1f} ms" + (
                     f" ± {row['uncertainty_ms']:.2f}" if row["uncertainty_ms"] is not None
                     else ""))
        if validation:
            title = (f"injected {row['injected_ms']:g} ms: {title}; link cross-correlation "
                     f"{_fmt(row['cross_correlation_ms'])} ms")
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("standardised flow")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[len(rows) - 1, 0].set_xlabel("time in the clip [s]")
    if validation:
        ax = axes[-1, 0]
        injected = np.array([r["injected_ms"] for r in rows], dtype=float)
        frame = report["frame_ms"]

        def error(key: str) -> list[float]:
            return [np.nan if r[key] is None or r["expected_ms"] is None
                    else r[key] - r["expected_ms"] for r in rows]

        ax.axhspan(-frame, frame, color="grey", alpha=0.2, label="± one frame")
        ax.axhline(0.0, color="grey", lw=0.8)
        ax.errorbar(injected, error("estimated_ms"),
                    yerr=[0 if r["uncertainty_ms"] is None else r["uncertainty_ms"]
                          for r in rows], fmt="o", color=ROBOT, capsize=3,
                    label="optical flow (± std of window estimates)")
        ax.plot(injected, error("cross_correlation_ms"), "s", mfc="none", color="k",
                label="link cross-correlation (same run)")
        ax.set_title("error against the truth: link cross-correlation at 0 ms + injected delay",
                     fontsize=9)
        ax.set_xlabel("injected delay [ms]")
        ax.set_ylabel("estimate − truth [ms]")
        ax.set_ylim(-1.5 * frame, 1.5 * frame)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.1f}"
