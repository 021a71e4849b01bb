"""PNG figures of the dynamics experiments (matplotlib, Agg backend, written atomically)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sim.impedance import ImpedanceCalibration

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    os.replace(tmp, path)


def plot_calibration(calibrations: Sequence[ImpedanceCalibration], path: str | os.PathLike,
                     joint: str = "left_elbow_joint") -> None:
    """Convergence of the impedance calibration (after the paper's figure on the elbow).

    Left: `joint`'s kp after each sweep (solid), one colour per ω_n, one line per start from
    different random initial gains. Middle: its M_eff (dashed) and the mass-matrix diagonal.
    Right: every calibrated joint's M_eff relative to its final value, for the first start.
    """
    plt = _pyplot()
    from matplotlib.ticker import FormatStrFormatter

    fig, (gains, inertia, joints) = plt.subplots(1, 3, figsize=(15, 4.2))
    omega_ns = sorted({r.cfg.omega_n for r in calibrations})
    labelled = set()
    for result in calibrations:
        i = result.joint(joint)
        sweeps = np.arange(result.sweeps + 1)
        w = result.cfg.omega_n
        color = _COLORS[omega_ns.index(w) % len(_COLORS)]
        label = None if w in labelled else f"ω_n = {w:g} rad/s"
        labelled.add(w)
        gains.plot(sweeps, result.history_kp[:, i], "-o", color=color, ms=3, label=label)
        inertia.plot(sweeps, result.history_m_eff[:, i], "--o", color=color, ms=3, label=label)
    first = calibrations[0]
    i = first.joint(joint)
    inertia.axhline(first.diagonal[i], color="grey", lw=1, ls=":",
                    label="mass-matrix diagonal")
    gains.set_xlabel("sweep (0 = random initial gains)")
    gains.set_ylabel("kp [N m/rad]")
    gains.set_title(f"{joint}: kp, {len(calibrations)} calibrations", fontsize=10)
    gains.legend(fontsize=8)
    inertia.set_xlabel("sweep (0 = random initial gains)")
    inertia.set_ylabel("M_eff [kg m²]")
    inertia.set_title(f"{joint}: effective inertia", fontsize=10)
    inertia.legend(fontsize=8)

    calibrated = [first.joint(n) for n in first.order]
    relative = first.history_m_eff[:, calibrated] / first.m_eff[calibrated]
    sweeps = np.arange(first.sweeps + 1)
    joints.semilogy(sweeps, relative, color="tab:blue", lw=0.8, alpha=0.6)
    joints.semilogy(sweeps, first.history_m_eff[:, i] / first.m_eff[i], color="k", lw=2,
                    label=joint)
    tol = first.cfg.tolerance
    joints.axhspan(1 - tol, 1 + tol, color="tab:green", alpha=0.3,
                   label=f"±{tol:.0%} (convergence tolerance)")
    joints.set_yticks([0.25, 0.5, 1.0, 2.0, 4.0])
    joints.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    joints.yaxis.set_minor_formatter(FormatStrFormatter(""))
    joints.set_xlabel("sweep")
    joints.set_ylabel("M_eff / final M_eff")
    joints.set_title(f"all {len(calibrated)} joints, ω_n = {first.cfg.omega_n:g}, seed "
                     f"{first.cfg.seed}", fontsize=10)
    joints.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_delay(rows: Sequence[dict], path: str | os.PathLike) -> None:
    """Delay against η, one line per ω_n, dashed theory (the paper's "feedforward_vs_lag").

    Panels: targets every physics step (theory: exact -φ/ω of H(s)), targets held at the policy
    rate (theory: the discrete-time prediction), and the ramp's velocity excess under the hold,
    with the bound η = 1 - ω_n Δt / 4 marked.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    omega_ns = sorted({r["omega_n"] for r in rows})
    joint = rows[0]["joint"]
    for panel, mode in zip(axes[:2], ("continuous", "zoh"), strict=True):
        for k, w in enumerate(omega_ns):
            line = sorted((r for r in rows if r["omega_n"] == w and r["mode"] == mode),
                          key=lambda r: r["eta"])
            if not line:
                continue
            eta = [r["eta"] for r in line]
            color = _COLORS[k % len(_COLORS)]
            panel.plot(eta, [r["measured_delay_ms"] for r in line], "-o", color=color, ms=4,
                       label=f"ω_n = {w:g} measured")
            theory = "exact −φ/ω of H(s)" if mode == "continuous" else "discrete-time prediction"
            panel.plot(eta, [r["theory_delay_ms"] for r in line], "--", color=color,
                       label=theory if k == 0 else None)
            panel.plot(eta, [r["approx_delay_ms"] for r in line], ":", color=color, lw=1,
                       label="2(1 − η)/ω_n" if k == 0 else None)
        title = ("targets every physics step" if mode == "continuous"
                 else "targets held at the policy rate (ZOH)")
        panel.set_title(f"{joint}: {title}", fontsize=10)
        panel.set_xlabel("feedforward ratio η")
        panel.set_ylabel("tracking delay [ms]")
        panel.grid(alpha=0.3)
        if panel.get_legend_handles_labels()[0]:
            panel.legend(fontsize=7)
    excess = axes[2]
    for k, w in enumerate(omega_ns):
        line = sorted((r for r in rows if r["omega_n"] == w and r["mode"] == "zoh"),
                      key=lambda r: r["eta"])
        if not line:
            continue
        color = _COLORS[k % len(_COLORS)]
        eta = [r["eta"] for r in line]
        excess.plot(eta, [100 * r["velocity_excess"] for r in line], "-o", color=color, ms=4,
                    label=f"ω_n = {w:g} G1")
        excess.plot(eta, [100 * r["ideal_velocity_excess"] for r in line], "--", color=color,
                    label="lone joint M q̈ = τ" if k == 0 else None)
        excess.axvline(line[0]["eta_bound"], color=color, lw=0.8, ls=":")
    excess.set_title("ramp under ZOH: max (q̇ − q̇_t) / q̇_t; dotted: η bound", fontsize=10)
    excess.set_xlabel("feedforward ratio η")
    excess.set_ylabel("velocity excess [%]")
    excess.grid(alpha=0.3)
    if excess.get_legend_handles_labels()[0]:
        excess.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
