"""Panel read-outs as markdown: stage latencies, stream health, tracking, calibration.

Pure functions of the values the loop publishes (no viser, no loop), so they are tested alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from console.scene_readout import scene_header_text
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
    if value is not None and (not _finite(value) or value <= 0.0):
        # A delay is never negative: whatever produced it, it is not an estimate to show.
        return "no estimate: not a positive delay"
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
        *([f"| student inputs | {policy_inputs_text(status['policy_inputs'])} |"]
          if status.get("policy_inputs") else []),
        *([f"| handover | {handover_text(status['handover'])} |"]
          if status.get("handover") else []),
    ])


def handover_text(handover: Mapping) -> str:
    """"student → loco-ik at 5.8 s: <why>" (`LoopCfg.fallback_policy`)."""
    at = handover.get("at_s")
    when = f" at {at:.1f} s" if _finite(at) else ""
    return (f"⚠ **{handover.get('from')} → {handover.get('to')}**{when}: "
            f"{handover.get('reason')}; switch back with the policy menu")


def policy_inputs_text(inputs: Mapping) -> str:
    """A learned policy's inputs against its training (`policies/input_range.py`): "like
    training (median 3.1σ)", or a warning naming the input furthest out."""
    median = inputs.get("median_z")
    if not _finite(median):
        return "–"
    if not inputs.get("unlike_training"):
        return f"like training (median {median:.1f}σ)"
    return (f"⚠ **unlike training** (median {median:.1f}σ; furthest: {inputs.get('worst_input')}"
            f" at {inputs.get('worst_z', 0.0):.0f}σ): a move it was not trained on, it may fall")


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


def status_line(snapshot_safety: str, reason: str, status: Mapping,
                health: Mapping[str, object] | None = None) -> str:
    """One line for the top of the panel: safety, policy, base mode, source and its health, and
    the task scene with its success when there is one."""
    icon = SAFETY_ICONS.get(snapshot_safety, "")
    why = f" — {reason}" if reason else ""
    source = status.get("source", "?")
    source_text = source_health_text(health, source) if health is not None else source
    scene = scene_header_text(status.get("scene"))
    return (f"{icon} **{snapshot_safety}**{why} · policy {status.get('policy', '?')} "
            f"({status.get('base_mode', '?')}) · source {source_text}"
            + (f" · {scene}" if scene else ""))


def activity_line(status: Mapping) -> str:
    """Long work in progress and recording, for the header ("" when nothing goes on)."""
    parts = []
    recording = recording_line(status.get("recording"))
    if recording:
        parts.append(recording)
    for item in (status.get("commands") or {}).get("preparing", ()):
        if item.startswith(("policy ", "scene ")):  # both rebuild the simulation
            parts.append(f"⏳ switching to {item} (building it; the robot restarts standing)")
        else:
            parts.append(f"⏳ preparing {item}")
    export = status.get("export") or {}
    if export.get("state") == "exporting":
        progress = export.get("progress") or {}
        done, total = progress.get("frames_done"), progress.get("frames_total")
        percent = (f" {100 * done / total:.0f} %" if isinstance(done, int)
                   and isinstance(total, int) and total else "")
        parts.append(f"⏳ exporting a dataset{percent}")
    engage = status.get("engage") or {}
    progress = engage.get("progress", 1.0)
    if _finite(progress) and progress < 1.0:
        parts.append(f"engaging softly {100 * progress:.0f} %")
    return " · ".join(parts)


# ---------------------------------------------------------------------- header, recorder, export
def fmt_elapsed(seconds: float | None) -> str:
    """"0:07", "12:34", "1:02:03" from [s]; "–" when unknown."""
    if not _finite(seconds) or seconds < 0:
        return "–"
    whole = int(seconds)
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def fmt_clock(unix_s: float | None) -> str:
    """A wall-clock time of day, local ("14:03:12"); "–" when unknown."""
    import time

    if not _finite(unix_s):
        return "–"
    return time.strftime("%H:%M:%S", time.localtime(unix_s))


def source_health_text(health: Mapping[str, object], active: str) -> str:
    """The active source in a few words: "synthetic 50 Hz", "mocap ⚠ stale (no frame for 2.1 s)"."""
    h = health.get(active)
    if h is None:
        return f"{active or '–'} (no frame yet)"
    if getattr(h, "stale", False):
        age = getattr(h, "age_ms", None)
        since = f" (no frame for {age / 1e3:.1f} s)" if _finite(age) else " (no frame yet)"
        return f"{active} ⚠ stale{since}"
    rate = getattr(h, "rate_hz", None)
    return f"{active} {rate:.0f} Hz" if _finite(rate) else active


def calibration_line(status: Mapping, sim_time_s: float, now_unix_s: float) -> str:
    """Who calibrated and when, or that nobody has: the header's second line.

    `calibration_origin["at_s"]` is simulated time; the loop runs in real time, so the wall
    clock at calibration is now − (sim time now − at_s).
    """
    if not status.get("calibrated"):
        error = status.get("calibration_error")
        why = f" ({error})" if error else ""
        return f"⚠ **not calibrated**{why}: open *Calibrate*"
    origin = status.get("calibration_origin") or {}
    who = status.get("calibration_name") or origin.get("name") or "unsaved"
    at = origin.get("at_s")
    if _finite(at):
        ago = max(0.0, sim_time_s - at)
        when = f", {fmt_clock(now_unix_s - ago)} ({fmt_elapsed(ago)} ago)"
    else:
        when = " (loaded)"
    source = origin.get("source")
    frames = origin.get("frames")
    made = f" from {source}, {frames} frames" if source and frames else ""
    return f"✔ calibrated: **{who}**{when}{made}"


def recording_line(recording: Mapping | None) -> str:
    """"● **REC** 0:12 · *lift the box*" while recording, "" otherwise."""
    if not recording or not recording.get("recording"):
        return ""
    task = recording.get("task")
    text = f"● **REC** {fmt_elapsed(recording.get('seconds'))}"
    if task:
        text += f" · *{task}*"
    dropped = recording.get("dropped") or 0
    if dropped:
        text += f" · ⚠ {dropped} ticks dropped"
    return text


def recorder_markdown(recording: Mapping | None) -> str:
    """The Record tab's state in words."""
    if not recording:
        return "The recorder is off on this server (`--no-record`)."
    lines = []
    if recording.get("recording"):
        lines += [recording_line(recording), "",
                  f"episode **{recording.get('episode')}** · {recording.get('ticks', 0)} ticks "
                  f"written · {_size(recording.get('bytes'))} · writer backlog "
                  f"{recording.get('backlog', 0)}"]
    else:
        lines.append("○ not recording: type the task, then *Start*")
    if recording.get("error"):
        lines.append(f"⚠ **recorder error:** {recording['error']}")
    raw = recording.get("raw_dropped") or 0
    if raw:
        lines.append(f"raw input over its byte cap: {raw} payloads "
                     f"({_size(recording.get('raw_dropped_bytes'))}) not kept")
    return "\n\n".join(lines)


def _size(n: object) -> str:
    if not isinstance(n, int | float):
        return "–"
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{int(n)} B"


def export_markdown(export: Mapping | None) -> str:
    """The newest export: in progress (with its progress), done (path, size) or failed."""
    if not export:
        return ""
    state = export.get("state")
    out = export.get("out", "")
    if state == "exporting":
        progress = export.get("progress") or {}
        done, total = progress.get("frames_done"), progress.get("frames_total")
        stage = progress.get("stage", "writing")
        text = f"⏳ **exporting** to `{out}`"
        if isinstance(done, int) and isinstance(total, int) and total > 0:
            text += (f": episode {progress.get('episode', '?')} of {progress.get('episodes', '?')}"
                     f", {stage} · {100 * done / total:.0f} % ({done}/{total} frames)")
        return text
    if state == "done":
        episodes, frames = export.get("episodes"), export.get("frames")
        video = " with video" if export.get("video") else ""
        return (f"✔ **exported** {episodes} episodes, {frames} frames{video} to `{out}` "
                "(a LeRobot v3.0 dataset)")
    if state == "failed":
        return f"✖ **export failed:** {export.get('error', 'unknown error')}"
    return ""


def episodes_markdown(episodes: list | None, limit: int = 12) -> str:
    """The newest episodes as a table: when, task, length, state."""
    if episodes is None:
        return "This server records no episodes."
    if not episodes:
        return "No episodes recorded yet."
    count = f"{len(episodes)} episode{'s' if len(episodes) != 1 else ''}"
    lines = [f"{count}, newest first:", "",
             "| started | task | length | state | id |", "|---|---|---|---|---|"]
    for episode in list(episodes)[-limit:][::-1]:
        if not isinstance(episode, Mapping):
            lines.append(f"| | | | | {episode} |")
            continue
        task = str(episode.get("task") or "–").replace("|", "/")
        length = episode.get("duration_s")
        length_text = f"{length:.1f} s" if _finite(length) else "–"
        dropped = episode.get("dropped_ticks")
        state = str(episode.get("status") or "")
        if dropped:
            state += f", {dropped} dropped"
        lines.append(f"| {fmt_clock(episode.get('started_unix_s'))} | {task} | {length_text} | "
                     f"{state} | {episode.get('id', '')} |")
    return "\n".join(lines)
