"""The training log beside the checkpoint: JSON and the training-curve plot (PNG)."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["log_paths", "plot_curve", "write_log"]


def log_paths(out: str | Path) -> tuple[Path, Path]:
    """(student.train.json, student.train.png) beside `out` (student.onnx)."""
    out = Path(out)
    stem = out.with_suffix("")
    return stem.with_name(stem.name + ".train.json"), stem.with_name(stem.name + ".train.png")


def write_log(log: dict, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(log, indent=1) + "\n")
    return path


def plot_curve(log: dict, path: Path) -> Path:
    """Training loss per epoch (all iterations in a row), the student's error on the states
    of each new iteration before it trained on them (DAgger's on-policy error), and the lowest
    pelvis height of each iteration's episodes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    iterations = log["iterations"]
    fig, (ax_loss, ax_height) = plt.subplots(1, 2, figsize=(11, 4))
    epoch = 0
    for it in iterations:
        losses = it["epoch_losses"]
        xs = list(range(epoch, epoch + len(losses)))
        ax_loss.plot(xs, losses, color="tab:blue", lw=1.2,
                     label="training loss (aggregated data)" if epoch == 0 else None)
        ax_loss.plot([epoch], [it["on_policy_error"]], "o", color="tab:red", ms=4,
                     label="on new iteration's states, before training" if epoch == 0 else None)
        epoch += len(losses)
    ax_loss.set_yscale("log")
    ax_loss.set_xlabel("epoch")
    ax_loss.set_ylabel("action MSE (raw action units)")
    ax_loss.set_title(f"DAgger, h = {log['training']['horizon_s'] * 1e3:g} ms")
    ax_loss.legend(fontsize=8)
    ax_loss.grid(alpha=0.3)
    for it in iterations:
        lows = [e["pelvis_min_m"] for e in it["episodes"]]
        ax_height.plot([it["iteration"]] * len(lows), lows, "o", color="tab:green", ms=4)
    ax_height.axhline(log["training"]["fall_height_m"], color="k", lw=0.8, ls="--",
                      label="episode ends (fall)")
    ax_height.set_xlabel("iteration (beta = expert share)")
    ax_height.set_xticks([it["iteration"] for it in iterations],
                         [f"{it['iteration']}\n{it['beta']:.2g}" for it in iterations],
                         fontsize=7)
    ax_height.set_ylabel("lowest pelvis height per episode [m]")
    ax_height.legend(fontsize=8)
    ax_height.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
