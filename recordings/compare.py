"""Two runs side by side: latency, tracking and stage timings of two headless reports (or of a
recorded episode, via `episode_report`).

    extremcontrol replay-compare EPISODE --eta 0.5     (once the server runs replays)

`compare_reports(a, b)` takes two report dicts with the keys of `server.app.headless.build_report`
(missing keys show as "—") and returns the table as text.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from controller.errors import DelayEstimationError
from controller.links import LINK_NAMES
from server.loop.timing import STAGES

__all__ = ["compare_reports", "episode_report"]


def _get(report: dict, *path):
    value = report
    for key in path:
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    return value


def _eta_arms(report: dict):
    eta = report.get("eta")
    return eta.get("arms") if isinstance(eta, dict) else eta


# (label, getter, scale, format). Scales turn SI units into what people read.
_ROWS: list[tuple[str, Callable[[dict], object], float, str]] = [
    ("policy", lambda r: r.get("policy"), 1, "s"),
    ("base mode", lambda r: r.get("base_mode"), 1, "s"),
    ("η (arms)", _eta_arms, 1, ".2f"),
    ("ω_n [rad/s]", lambda r: r.get("omega_n"), 1, ".1f"),
    ("policy rate [Hz]", lambda r: r.get("policy_hz"), 1, ".0f"),
    ("duration [s]", lambda r: r.get("duration_s"), 1, ".1f"),
    ("ticks", lambda r: r.get("ticks"), 1, "d"),
    ("end-to-end latency [ms]", lambda r: r.get("e2e_latency_ms"), 1, ".1f"),
    ("control delay [ms]", lambda r: r.get("control_delay_ms"), 1, ".1f"),
    ("theory e2e [ms]", lambda r: _get(r, "theory_ms", "e2e"), 1, ".1f"),
    ("E_pos [mm]", lambda r: _get(r, "tracking", "E_pos"), 1e3, ".1f"),
    ("E_l_pos [mm]", lambda r: _get(r, "tracking", "E_l_pos"), 1e3, ".1f"),
    ("E_l_rot [deg]", lambda r: _get(r, "tracking", "E_l_rot"), 180 / np.pi, ".2f"),
    *((f"{s} p50/p99 [ms]", (lambda r, s=s: (_get(r, "stage_latency_ms", s, "p50"),
                                              _get(r, "stage_latency_ms", s, "p99"))), 1, ".3f")
      for s in STAGES),
    ("deadline misses", lambda r: r.get("deadline_misses"), 1, "d"),
    ("safety holds", lambda r: r.get("safety_holds"), 1, "d"),
]


def _format(value, scale: float, fmt: str) -> str:
    if isinstance(value, tuple):
        return "/".join(_format(v, scale, fmt) for v in value)
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "—"
    if fmt == "s":
        return str(value)
    if fmt == "d":
        return str(int(value))
    return format(float(value) * scale, fmt)


def _delta(a, b, scale: float, fmt: str) -> str:
    if isinstance(a, tuple) or fmt == "s":
        return ""
    if not all(isinstance(v, int | float) and np.isfinite(v) for v in (a, b)):
        return ""
    return format((float(b) - float(a)) * scale, "+" + (fmt if fmt != "d" else ".0f"))


def compare_reports(a: dict, b: dict, labels: tuple[str, str] = ("A", "B")) -> str:
    """The two reports as a table: one row per figure, columns A, B and B − A."""
    rows = [("", labels[0], labels[1], "B − A")]
    for label, get, scale, fmt in _ROWS:
        va, vb = get(a), get(b)
        rows.append((label, _format(va, scale, fmt), _format(vb, scale, fmt),
                     _delta(va, vb, scale, fmt)))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(cell.ljust(w) if i == 0 else cell.rjust(w)
                       for i, (cell, w) in enumerate(zip(row, widths, strict=True))).rstrip()
             for row in rows]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def episode_report(reader) -> dict:
    """A report (the headless report's keys where they apply) from a recorded episode: tracking
    means, stage timings, and the latency estimated from its targets and links as the loop's
    LatencyTracker does (last 60 s; operator samples are the ticks' frames, stamped at their
    receive time). Streams the episode batch by batch."""
    from server.loop.latency import LatencyTracker
    from sim.g1 import joint_group

    arms = np.array([joint_group(n) == "arms" for n in reader.joint_names])
    tracker = LatencyTracker(arms, tick_hz=reader.policy_hz)
    sums, count, holds, previous_state = np.zeros((3, len(LINK_NAMES))), 0, 0, None
    stages: dict[str, list[np.ndarray]] = {s: [] for s in STAGES}
    columns = ["time_s", "wall_ns", "frame_receive_ns", "target_positions", "link_positions",
               "action", "q", "errors", "safety", *(f"stage_ms.{s}" for s in STAGES)]
    ticks = 0
    for a in reader.iter_arrays(columns):
        for s in STAGES:
            stages[s].append(a[f"stage_ms.{s}"])
        for k in range(len(a["time_s"])):
            t = float(a["time_s"][k])
            # As the loop: the robot's state and the target it was given, both at the tick start.
            tracker.add_robot(t, a["link_positions"][k], a["action"][k], a["q"][k])
            if a["frame_receive_ns"][k] >= 0 and not np.isnan(a["target_positions"][k]).any():
                age_s = (a["wall_ns"][k] - a["frame_receive_ns"][k]) * 1e-9
                tracker.add_operator(t - age_s, a["target_positions"][k])
            if not np.isnan(a["errors"][k]).any():
                sums += a["errors"][k]
                count += 1
            state = a["safety"][k]
            holds += state == "hold" and previous_state != "hold"
            previous_state = state
        ticks += len(a["time_s"])
    report = _meta_report(reader, ticks)
    for key, fn in (("e2e_latency_ms", tracker.end_to_end_s),
                    ("control_delay_ms", tracker.control_delay_s)):
        try:
            report[key] = 1e3 * fn()
        except DelayEstimationError:
            report[key] = None
    if count:
        mean = sums / count
        report["tracking"] = {"E_pos": float(mean[0].mean()), "E_l_pos": float(mean[1, 1:].mean()),
                              "E_l_rot": float(mean[2, 1:].mean())}
    report["stage_latency_ms"] = {}
    for s, parts in stages.items():
        values = np.concatenate(parts) if parts else np.zeros(0)
        values = values[np.isfinite(values)]
        if values.size:
            p50, p99 = np.percentile(values, [50, 99])
            report["stage_latency_ms"][s] = {"p50": float(p50), "p99": float(p99),
                                             "max": float(values.max())}
    report["safety_holds"] = int(holds)
    return report


def _meta_report(reader, ticks: int) -> dict:
    meta = reader.meta
    tuning = meta.get("tuning") or {}
    return {"policy": meta.get("policy"), "base_mode": meta.get("base_mode"),
            "source": meta.get("source"), "policy_hz": reader.policy_hz,
            "timestep": meta.get("timestep"), "eta": tuning.get("eta"),
            "omega_n": tuning.get("omega_n"), "ticks": ticks,
            "duration_s": ticks / reader.policy_hz, "episode": reader.id, "task": reader.task}
