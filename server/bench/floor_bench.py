"""`extremcontrol bench floor`: the options below the latency floor, side by side with the default.

The default stack's end-to-end latency at η = 0.9, ω_n = 10 sits at its own floor (46.6 ms in
theory on the 0.5 Hz reciprocating hand): H(s) at ω = π (30.0 ms), the 50 Hz hold with the
backward-difference q̇_t (12.4 ms) and the newest sample's age (4.2 ms at 120 Hz). Each option
(docs/latency.md) is run here in lock-step on simulated time (deterministic) on the synthetic
motions and on real human motion (two OMOMO clips, docs/scripts/clip_through_bridge.py), with:
end-to-end latency and control delay (server/loop/latency.py, with their confidence), hands'
E_l_pos and pelvis E_pos (means from calibration on, against the unpredicted targets), and the
loop's compute per tick (wall time over ticks in lock-step on this machine, against the policy
period: whether the rate could run in real time here).
"""

from __future__ import annotations

import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from controller.engage import minimum_jerk, slerp
from controller.quaternion import quat_from_xyzw
from controller.theory import zoh_delay
from server.app.headless import HeadlessCfg, OperatorCfg, build_report
from server.io.ingest import FrameStore
from server.loop.teleop_loop import LoopCfg, TeleopLoop
from server.operators.streams import SyntheticStream
from server.operators.synthetic_operator import MOTIONS, MotionCfg, SyntheticOperator

__all__ = ["CLIPS", "OPTIONS", "plot_floor", "run_floor_benchmark"]

#: Option name -> the LoopCfg fields it sets, all explicit so that a changed default changes
#: no row. "backward_qd" is the default before these options (`target_velocity="backward"`);
#: "stream_qd" is the default now (DEFAULT_CASE).
OPTIONS: dict[str, dict] = {
    "backward_qd": {"policy_hz": 50.0, "target_velocity": "backward"},
    "stream_qd": {"policy_hz": 50.0, "target_velocity": "stream"},
    "jacobian_qd": {"policy_hz": 50.0, "target_velocity": "jacobian"},
    "100hz": {"policy_hz": 100.0, "target_velocity": "backward"},
    "200hz": {"policy_hz": 200.0, "target_velocity": "backward"},
    "100hz_stream_qd": {"policy_hz": 100.0, "target_velocity": "stream"},
    "200hz_stream_qd": {"policy_hz": 200.0, "target_velocity": "stream"},
}
BASELINE_CASE = "backward_qd"
DEFAULT_CASE = "stream_qd"
#: Prediction horizons [ms], run on top of `PREDICT_BASE`.
HORIZONS_MS: tuple[float, ...] = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0)
PREDICT_BASE = "stream_qd"
SYNTHETIC_MOTIONS: tuple[str, ...] = ("reciprocate", "reach")
CLIPS: tuple[str, ...] = ("sub3_largebox_003", "sub10_largebox_049")
CLIP_DIR = Path(__file__).resolve().parents[2] / "data" / "clips"
STREAM_HZ = 120.0


# ------------------------------------------------------------------ real human motion (OMOMO)
# The clip format and the lead-in are those of docs/scripts/clip_through_bridge.py: SMPL-H world
# positions (columns 162:318) and quaternions x, y, z, w (383:591) at 30 fps; six bodies in our
# link order; 3 s of a calibration pose built from the first frame, 1.5 s moving into it.
_FPS = 30.0
_PELVIS, _L_HIP, _L_ANKLE, _R_HIP, _R_ANKLE, _CHEST = 0, 1, 3, 5, 7, 11
_L_ARM, _R_ARM = (15, 16, 17), (34, 35, 36)  # shoulder, elbow, wrist
_SIX = (_PELVIS, _CHEST, _L_ARM[2], _R_ARM[2], _L_ANKLE, _R_ANKLE)
_HOLD_S, _MOVE_S = 3.0, 1.5


class ClipOperator:
    """A real clip as an operator: `tracker_poses(t)` of the six links, like the synthetic one.

    The calibration pose (built from the clip's first frame) is held until `hold_s`, then the links
    move into the frame at `start_s` by `motion_start_s`, from where the captured motion plays.

    Args:
        path: The clip's file in data/clips/: an OMOMO `.pt` tensor (fetched by
            docs/scripts/clip_through_bridge.py) or a six-link `.npz` (a DeepMimic clip,
            docs/scripts/deepmimic_clips.py; `server.operators.deepmimic`).
        ping_pong: After its last frame the clip plays backwards to its first, then forwards
            again, for as long as it is asked (a long run on a short clip, with no jump);
            otherwise it holds its last frame.
        start_s: Where in the captured motion playing begins [s of clip time] (a training
            variant meets a later part of the motion straight after calibrating).

    Raises:
        ValueError: `start_s` outside the captured motion, or a `.npz` that is not a six-link
            clip.
    """

    def __init__(self, path: Path, ping_pong: bool = False, start_s: float = 0.0) -> None:
        path = Path(path)
        if path.suffix == ".npz":  # six links already (server/operators/six_link_clip.py)
            from server.operators.six_link_clip import read_six_link_clip

            clip = read_six_link_clip(path)
            self._p, self._q, self._fps = clip.positions, clip.quats, clip.fps
            self._pose, self._pose_q = clip.calibration_positions, clip.calibration_quats
        else:
            import torch

            data = torch.load(path, weights_only=True).detach().numpy().astype(float)
            positions = data[:, 162:318].reshape(-1, 52, 3)
            quats = quat_from_xyzw(data[:, 383:591].reshape(-1, 52, 4))
            self._p, self._q = positions[:, list(_SIX)], quats[:, list(_SIX)]
            self._pose = self._calibration_pose(positions[0])
            self._pose_q, self._fps = self._q[0], _FPS
        self.ping_pong = ping_pong
        self.hold_s = _HOLD_S  # the calibration pose is held until here [s], then blended
        self.motion_start_s = _HOLD_S + _MOVE_S  # the captured motion plays from here [s]
        self.captured_s = (len(self._p) - 1) / self._fps  # the captured motion's length [s]
        self.start_at(start_s)

    def start_at(self, start_s: float) -> None:
        """Play from `start_s` [s of clip time] on (see the class); sets `duration_s`, one pass
        with the lead-in [s].

        Raises:
            ValueError: `start_s` outside the captured motion (nothing changes).
        """
        if not 0.0 <= start_s < self.captured_s:
            raise ValueError(f"start_s {start_s} s is past the clip's {self.captured_s:.2f} s "
                             "of captured motion")
        self.start_s = float(start_s)
        self.duration_s = self.motion_start_s + self.captured_s - self.start_s
        self._start_frame = self._frame(self.start_s * self._fps)

    @staticmethod
    def _calibration_pose(frame: np.ndarray) -> np.ndarray:
        left = frame[_L_HIP] - frame[_R_HIP]
        forward = np.array([left[1], -left[0], 0.0])
        forward /= np.linalg.norm(forward)
        six = frame[list(_SIX)].copy()
        height = 0.5 * (frame[_L_ARM[0], 2] + frame[_R_ARM[0], 2])
        for k, (shoulder, elbow, wrist) in ((2, _L_ARM), (3, _R_ARM)):
            arm = (np.linalg.norm(frame[elbow] - frame[shoulder])
                   + np.linalg.norm(frame[wrist] - frame[elbow]))
            six[k] = frame[shoulder] + arm * forward
            six[k, 2] = height
        return six

    def _frame(self, x: float) -> tuple[np.ndarray, np.ndarray]:
        """The captured poses at fractional frame `x`, interpolated."""
        last = len(self._p) - 1
        if self.ping_pong:
            x = float(np.fmod(x, 2.0 * last))
            x = 2.0 * last - x if x > last else x
        x = min(x, float(last))
        k = min(int(x), last - 1)
        f = x - k
        return (1 - f) * self._p[k] + f * self._p[k + 1], slerp(self._q[k], self._q[k + 1], f)

    def tracker_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if t < _HOLD_S:
            return self._pose, self._pose_q
        if t < self.motion_start_s:
            s = float(minimum_jerk((t - _HOLD_S) / _MOVE_S))
            p, q = self._start_frame
            return (1 - s) * self._pose + s * p, slerp(self._pose_q, q, s)
        return self._frame((self.start_s + t - self.motion_start_s) * self._fps)


# ------------------------------------------------------------------ one run
def _run(loop_fields: dict, operator, duration_s: float) -> dict:
    """One lock-step run; the numbers the bench reports."""
    cfg = HeadlessCfg(loop=LoopCfg(realtime=False, **loop_fields), duration_s=duration_s,
                      operator=OperatorCfg(rate_hz=STREAM_HZ))
    stream = SyntheticStream(operator, source="synthetic", rate_hz=STREAM_HZ)
    store = FrameStore(stale_after_s=cfg.loop.safety.stale_after_s)
    loop = TeleopLoop(cfg.loop, store, stream=stream)
    start = time.monotonic()
    loop.run_lockstep(duration_s)
    report = build_report(loop, cfg, time.monotonic() - start, store, synthetic=False)
    by_link = report["tracking_by_link"] or {}
    estimates = report["latency_estimates"]
    hands = [by_link[k]["E_l_pos"] for k in ("left_hand", "right_hand") if k in by_link]
    return {
        "e2e_ms": estimates["end_to_end"]["value_ms"],
        "e2e_confidence": estimates["end_to_end"]["confidence"],
        "control_delay_ms": estimates["control_delay"]["value_ms"],
        "control_delay_confidence": estimates["control_delay"]["confidence"],
        "hand_E_l_pos_mm": 1e3 * float(np.mean(hands)) if hands else None,
        "right_hand_E_l_pos_mm": (1e3 * by_link["right_hand"]["E_l_pos"]
                                  if "right_hand" in by_link else None),
        "pelvis_E_pos_mm": 1e3 * by_link["pelvis"]["E_pos"] if "pelvis" in by_link else None,
        "tick_compute_ms": 1e3 * loop.run_wall_s / max(loop.ticks, 1),
        "policy_p50_ms": report["stage_latency_ms"]["policy"]["p50"],
        "policy_period_ms": 1e3 * cfg.loop.policy_period_s,
        "safety_holds": report["safety_holds"],
        "calibrated": report["calibrated"],
    }


def _theory_ms(fields: dict, omega: float = math.pi) -> dict:
    """The reciprocating hand's theory (0.5 Hz): H(s) plus the hold, plus the sample's age,
    less the horizon (the constant-velocity lead at ω, `controller.prediction`)."""
    from controller.prediction import prediction_lead

    period = 1.0 / fields.get("policy_hz", 50.0)
    velocity = "sampled" if fields.get("target_velocity", "backward") != "backward" else "backward"
    control = float(zoh_delay(omega, 10.0, 0.9, period, velocity=velocity))
    lead = float(prediction_lead(omega, fields.get("predict_s", 0.0)))
    return {"control_delay": 1e3 * control, "e2e": 1e3 * (control + 0.5 / STREAM_HZ - lead)}


def _cases() -> dict[str, dict]:
    cases = dict(OPTIONS)
    for h in HORIZONS_MS[1:]:
        cases[f"predict_{h:g}ms"] = {**OPTIONS[PREDICT_BASE], "predict_s": 1e-3 * h}
    return cases


def run_floor_benchmark(motions: Sequence[str] | None = None, cases: Sequence[str] | None = None,
                        duration_s: float = 14.0, progress: bool = True) -> dict:
    """Every case on every motion. Returns the bench's JSON (docs/latency.md lists its fields).

    Args:
        motions: Synthetic motion names and clip names (default: SYNTHETIC_MOTIONS and the
            CLIPS present in data/clips/).
        cases: Case names (default: every option and every prediction horizon).
        duration_s: Simulated seconds per synthetic run (a clip runs its own length).
    """
    from tqdm import tqdm

    all_cases = _cases()
    chosen = list(cases) if cases else list(all_cases)
    unknown = [c for c in chosen if c not in all_cases]
    if unknown:
        raise ValueError(f"unknown case {unknown[0]!r}; choose from {', '.join(all_cases)}")
    clips_found = [c for c in CLIPS if (CLIP_DIR / f"{c}.pt").exists()]
    names = list(motions) if motions else [*SYNTHETIC_MOTIONS, *clips_found]
    bad = [m for m in names if m not in MOTIONS and m not in CLIPS]
    if bad:
        raise ValueError(f"unknown motion {bad[0]!r}; choose from {', '.join(MOTIONS)} or the "
                         f"clips {', '.join(CLIPS)}")
    results: dict[str, dict] = {}
    runs = [(m, c) for m in names for c in chosen]
    for motion, case in tqdm(runs, desc="bench floor", disable=not progress, file=sys.stderr):
        if motion in CLIPS:
            path = CLIP_DIR / f"{motion}.pt"
            if not path.exists():
                raise ValueError(f"clip {motion} is not in {CLIP_DIR}: run "
                                 "docs/scripts/clip_through_bridge.py once to fetch it")
            clip = ClipOperator(path)
            operator: ClipOperator | SyntheticOperator = clip
            seconds = round(clip.duration_s, 2)
        else:
            operator = SyntheticOperator(motion=MotionCfg(motion=motion))
            seconds = duration_s
        results.setdefault(motion, {})[case] = _run(all_cases[case], operator, seconds)
    return {
        "bench": "floor", "eta": 0.9, "omega_n": 10.0, "stream_hz": STREAM_HZ,
        "baseline_case": BASELINE_CASE, "default_case": DEFAULT_CASE,
        "summary": _summary(results, all_cases),
        "synthetic_duration_s": duration_s,
        "cases": {c: all_cases[c] for c in chosen},
        "theory_reciprocate_ms": {c: _theory_ms(all_cases[c]) for c in chosen},
        "motions": results,
        "real_motion": [m for m in names if m in CLIPS],
        "machine": {"cpu": platform.processor() or platform.machine(),
                    "cores": os.cpu_count(), "python": platform.python_version()},
    }


def _summary(results: dict, cases: dict) -> dict:
    """Per motion, against the issue's goals: the lowest end-to-end latency without prediction
    (and its case), and the shortest horizon reaching 25 ms with its hand error relative to the
    baseline's (at most 1.2 is the goal)."""
    out = {}
    for motion, rows in results.items():
        base = rows.get(BASELINE_CASE) or {}
        plain = {c: r for c, r in rows.items()
                 if not cases[c].get("predict_s") and r["e2e_ms"] is not None}
        best = min(plain, key=lambda c: plain[c]["e2e_ms"]) if plain else None
        reached = sorted((cases[c]["predict_s"], c) for c, r in rows.items()
                         if cases[c].get("predict_s") and r["e2e_ms"] is not None
                         and r["e2e_ms"] <= 25.0)
        horizon = reached[0][1] if reached else None
        ratio = None
        if horizon and base.get("hand_E_l_pos_mm"):
            ratio = rows[horizon]["hand_E_l_pos_mm"] / base["hand_E_l_pos_mm"]
        out[motion] = {
            "best_without_prediction": best,
            "best_without_prediction_e2e_ms": None if best is None else plain[best]["e2e_ms"],
            "shortest_horizon_to_25ms": horizon,
            "its_hand_error_over_baseline": ratio,
        }
    return out


def plot_floor(result: dict, path: str) -> None:
    """End-to-end latency against the hands' E_l_pos over the prediction horizon, per motion,
    with the no-prediction options as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    horizons = [c for c in result["cases"] if c.startswith("predict_")]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    markers = {BASELINE_CASE: "s", "200hz": "^", "200hz_stream_qd": "D", "jacobian_qd": "x"}
    for ax, kinds in zip(axes, (("synthetic", False), ("real human motion", True)),
                         strict=True):
        title, real = kinds
        for i, (motion, cases) in enumerate(result["motions"].items()):
            if (motion in result["real_motion"]) != real:
                continue
            color = f"C{i}"
            line = [(0.0, cases.get(PREDICT_BASE))] + [
                (result["cases"][c]["predict_s"] * 1e3, cases.get(c)) for c in horizons]
            pts = [(h, r) for h, r in line if r and r["e2e_ms"] is not None]
            if not pts:
                continue  # no end-to-end estimate on this motion: said in the corner
            ax.plot([r["hand_E_l_pos_mm"] for _, r in pts], [r["e2e_ms"] for _, r in pts],
                    "o-", color=color, label=f"{motion}: stream q̇_t + horizon")
            for h, r in pts:
                ax.annotate(f"{h:g}", (r["hand_E_l_pos_mm"], r["e2e_ms"]), fontsize=7,
                            xytext=(3, 3), textcoords="offset points")
            for name, marker in markers.items():
                r = cases.get(name)
                if r and r["e2e_ms"] is not None:
                    ax.plot(r["hand_E_l_pos_mm"], r["e2e_ms"], marker, color=color, ms=7,
                            mfc="none", label=f"{motion}: {name}")
            default = cases.get(BASELINE_CASE)
            if default and default["hand_E_l_pos_mm"] is not None:
                ax.axvline(1.2 * default["hand_E_l_pos_mm"], color=color, ls=":", lw=1)
        silent = [m for m, rows in result["motions"].items()
                  if (m in result["real_motion"]) == real
                  and all(r["e2e_ms"] is None for r in rows.values())]
        if silent:
            ax.text(0.02, 0.02, "no end-to-end estimate: " + ", ".join(silent),
                    transform=ax.transAxes, fontsize=7, color="grey")
        ax.axhline(35.0, color="grey", ls="--", lw=1)
        ax.axhline(25.0, color="grey", ls="-.", lw=1)
        ax.set_title(f"{title} (labels: horizon [ms]; dotted: 1.2 × {BASELINE_CASE}'s error)",
                     fontsize=9)
        ax.set_xlabel("hands' E_l_pos [mm]")
        ax.set_ylabel("end-to-end latency [ms]")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    fig.tight_layout()
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(target.name + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, target)
