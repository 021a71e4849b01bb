"""Panel read-outs as markdown: stage latencies, stream health, tracking, calibration.

Pure functions of the values the loop publishes (no viser, no loop), so they are tested alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from console.theory_readout import fmt_ms

STAGE_LABELS: dict[str, str] = {
    "ingest_wait": "sample → tick", "mapping": "mapping", "observation": "observation",
    "policy": "policy", "pd_apply": "PD apply", "sample_to_targets": "sample → targets"}
# Plain symbols: headless browsers and many desktops lack colour emoji fonts.
SAFETY_ICONS: dict[str, str] = {"running": "●", "waiting": "○", "hold": "⚠", "damped": "⚠"}


def _finite(value) -> bool:
    return value is not None and isinstance(value, int | float) and math.isfinite(value)


def fmt_mm(value_m: float | None) -> str:
    """A length in [m] shown in millimetres; "–" when unknown."""
    return f"{1e3 * value_m:.1f} mm" if _finite(value_m) else "–"


def fmt_rad(value: float | None) -> str:
    """An angle in [rad] with degrees next to it."""
    return f"{value:.3f} rad ({math.degrees(value):.1f}°)" if _finite(value) else "–"


def stage_table(summary: Mapping[str, Mapping[str, float]], window_label: str) -> str:
    """Per-stage p50 / p99 / max in [ms] from `StageTimes.summary()`."""
    lines = [f"Per-stage latency ({window_label}):", "",
             "| stage | p50 | p99 | max |", "|---|---|---|---|"]
    for stage, row in summary.items():
        if not row.get("count"):
            continue
        label = STAGE_LABELS.get(stage, stage)
        lines.append(f"| {label} | {fmt_ms(row['p50'], 3)} | {fmt_ms(row['p99'], 3)} | "
                     f"{fmt_ms(row['max'], 3)} |")
    if len(lines) == 4:
        lines.append("| (no ticks with a frame yet) | | | |")
    return "\n".join(lines)


def _estimate_text(latency: Mapping, key: str, name: str) -> str:
    """"**45.6 ms** (confidence 0.99, last 10 s)", or "no estimate: <why>"."""
    detail = ((latency.get("estimates") or {}).get(name)) or {}
    value = latency.get(key)
    if value is None:
        reason = detail.get("reason")
        return f"no estimate: {reason}" if reason else "–"
    confidence, window = detail.get("confidence"), detail.get("window_s")
    if confidence is None or window is None:
        return f"**{fmt_ms(value)}**"
    return f"**{fmt_ms(value)}** (confidence {confidence:.2f}, last {window:.0f} s)"


def latency_tracking_markdown(status: Mapping) -> str:
    """End-to-end latency and control delay next to the tracking errors they cost."""
    latency = status.get("latency") or {}
    tracking = status.get("tracking") or {}
    rtf = status.get("rtf")
    rtf_text = f"{rtf:.3f}" if _finite(rtf) else "–"
    return "\n".join([
        "| | |", "|---|---|",
        f"| end-to-end latency | {_estimate_text(latency, 'e2e_ms', 'end_to_end')} |",
        f"| control delay | {_estimate_text(latency, 'control_delay_ms', 'control_delay')} |",
        f"| E_pos (global) | {fmt_mm(tracking.get('E_pos'))} |",
        f"| E_l_pos (pelvis frame) | {fmt_mm(tracking.get('E_l_pos'))} |",
        f"| E_l_rot (pelvis frame) | {fmt_rad(tracking.get('E_l_rot'))} |",
        f"| real-time factor | {rtf_text} |",
        f"| missed deadlines | {status.get('deadline_misses', 0)} "
        f"(stalls {status.get('stalls', 0)}, ticks {status.get('ticks', 0)}) |",
        f"| scheduling | {scheduling_text(status.get('scheduling'))} |",
    ])


def scheduling_text(scheduling: Mapping | None) -> str:
    """"real-time (SCHED_FIFO 20)", or "normal" and why (a read-out, not a warning box)."""
    if not scheduling:
        return "–"
    if scheduling.get("policy") == "fifo":
        return f"real-time (SCHED_FIFO {scheduling.get('loop_priority')})"
    reason = scheduling.get("reason") or ""
    return "normal" + (f" – {reason}" if reason else "")


def health_markdown(health: Mapping[str, object], rejected: Mapping[str, int],
                    active: str) -> str:
    """Stream health per source (rate, jitter, age, rejections) and rejections by cause."""
    lines = ["| source | rate | jitter | age | frames | rejected |", "|---|---|---|---|---|---|"]
    for name, h in health.items():
        age = "–" if not _finite(h.age_ms) else f"{h.age_ms:.0f} ms"
        flag = " ⚠ stale" if h.stale else ""
        mark = "**" if name == active else ""
        lines.append(f"| {mark}{name}{mark}{flag} | {h.rate_hz:.1f} Hz | {h.jitter_ms:.2f} ms "
                     f"| {age} | {h.frames} | {sum(h.rejected.values())} |")
    if not health:
        lines.append("| (no stream seen) | | | | | |")
    causes = {cause: n for cause, n in rejected.items() if n}
    lines += ["", "Rejected frames by cause: " + (
        ", ".join(f"{cause} {n}" for cause, n in causes.items()) if causes else "none")]
    return "\n".join(lines)


def calibration_markdown(summary: Mapping | None, name: str | None) -> str:
    """Measured anthropometrics next to the robot's, and the scales they give."""
    if not summary:
        return "Not calibrated yet."
    hl, hr = summary["human_arm_lengths"]
    rl, rr = summary["robot_arm_lengths"]
    (_, hly, hlz), (_, hry, hrz) = summary["human_shoulders"]
    (_, rly, rlz), (_, rry, rrz) = summary["robot_shoulders"]
    zh, zr = summary["human_pelvis_height"], summary["robot_pelvis_height"]
    title = f"Calibration **{name}**" if name else "Calibration (unsaved)"
    return "\n".join([
        title, "",
        "| | operator | robot | scale |", "|---|---|---|---|",
        f"| pelvis height | {zh:.3f} m | {zr:.3f} m | s = {summary['scale']:.3f} |",
        f"| left arm | {hl:.3f} m | {rl:.3f} m | {rl / hl:.3f} |",
        f"| right arm | {hr:.3f} m | {rr:.3f} m | {rr / hr:.3f} |",
        f"| left shoulder (y, z) | {hly:+.3f}, {hlz:.3f} m | {rly:+.3f}, {rlz:.3f} m | |",
        f"| right shoulder (y, z) | {hry:+.3f}, {hrz:.3f} m | {rry:+.3f}, {rrz:.3f} m | |",
        "", f"heading {math.degrees(summary['heading']):.1f}°",
    ])


def status_line(snapshot_safety: str, reason: str, status: Mapping) -> str:
    """One line for the top of the panel: safety, policy, base mode, source."""
    icon = SAFETY_ICONS.get(snapshot_safety, "")
    why = f" — {reason}" if reason else ""
    return (f"{icon} **{snapshot_safety}**{why} · policy {status.get('policy', '?')} · "
            f"base {status.get('base_mode', '?')} · source {status.get('source', '?')}")
