"""The tuning panel's theory read-outs: the η bound and the predicted control delays.

For each joint group, at the tuning in force: the exact delay −arg H(jω)/ω of the continuous
closed loop, the first-order 2ζ(1 − η)/ω_n, and the delay of the discrete scheme the loop really
runs (targets held for a policy period, feedforward from the backward difference), all at one
target frequency. That frequency is ω = 3.14 rad/s (0.5 Hz, the synthetic operator's default
reciprocating motion and the README's elbow experiment), so the read-outs can be compared with
the measured control delay of a run at that rate.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.theory import delay_approx, delay_exact, eta_upper_bound, zoh_delay

THEORY_OMEGA = 3.14  # rad/s: the target frequency of the delay read-outs
GROUP_LABELS: dict[str, str] = {"arms": "arms", "legs": "legs", "waist": "waist",
                                "indirect": "indirect drives"}


@dataclass(frozen=True)
class DelayRow:
    """Predicted delays of one group, in [ms]."""

    group: str
    eta: float
    exact_ms: float
    approx_ms: float
    held_ms: float


def delay_rows(tuning: dict, omega: float = THEORY_OMEGA, velocity: str = "backward"
               ) -> list[DelayRow]:
    """One row per group (arms, legs, waist, indirect drives) from `Tuning.as_dict()`;
    `velocity` is how the loop makes q̇_t ("backward" difference or "sampled" from the stream,
    `controller.theory.zoh_delay`)."""
    omega_n, zeta = float(tuning["omega_n"]), float(tuning["zeta"])
    period = float(tuning["policy_period_s"])
    etas = {**tuning["eta"], "indirect": float(tuning["eta_indirect"])}
    rows = []
    for group in ("arms", "legs", "waist", "indirect"):
        eta = float(etas[group])
        rows.append(DelayRow(
            group=group, eta=eta,
            exact_ms=1e3 * float(delay_exact(omega, omega_n, eta, zeta)),
            approx_ms=1e3 * float(delay_approx(omega_n, eta, zeta)),
            held_ms=1e3 * float(zoh_delay(omega, omega_n, eta, period, zeta, velocity))))
    return rows


def bound_line(tuning: dict) -> str:
    """"η ≤ 1 − ω_n Δt / (4ζ) = 0.950 (ω_n 10 rad/s, ζ 1, Δt 20 ms)"."""
    omega_n, period = float(tuning["omega_n"]), float(tuning["policy_period_s"])
    zeta = float(tuning.get("zeta", 1.0))
    bound = float(eta_upper_bound(omega_n, period, zeta))
    return (f"η ≤ 1 − ω_n Δt / (4ζ) = **{bound:.3f}** "
            f"(ω_n {omega_n:g} rad/s, ζ {zeta:g}, Δt {period * 1e3:g} ms)")


def fmt_ms(value: float | None, digits: int = 1) -> str:
    """A duration in [ms] for display; "–" when unknown."""
    if value is None or value != value:  # None or NaN
        return "–"
    return f"{value:.{digits}f} ms"


def predicted_end_to_end_ms(tuning: dict, stream_rate_hz: float | None,
                            omega: float = THEORY_OMEGA, velocity: str = "backward"
                            ) -> float | None:
    """The end-to-end latency the arms' tuning predicts at ω [ms]: the policy-rate hold with the
    backward-difference feedforward (`zoh_delay`) plus the mean age of the newest operator sample
    at a tick, half the stream period (the headless report's `theory_ms.e2e`). None without a
    stream rate."""
    if stream_rate_hz is None or not stream_rate_hz > 0:
        return None
    held = float(zoh_delay(omega, float(tuning["omega_n"]), float(tuning["eta"]["arms"]),
                           float(tuning["policy_period_s"]), float(tuning["zeta"]), velocity))
    return 1e3 * (held + 0.5 / stream_rate_hz)


def settling_text(since_change_s: float | None, window_s: float) -> str:
    """After a tuning change the rolling estimates still average the old tuning for a window."""
    if since_change_s is None or since_change_s >= window_s:
        return f"measured over the last {window_s:g} s"
    return (f"⏳ settling: the estimate still averages the previous tuning for "
            f"{window_s - since_change_s:.0f} s more (window {window_s:g} s)")


def tuning_markdown(tuning: dict, measured_control_delay_ms: float | None,
                    omega: float = THEORY_OMEGA, *, measured_e2e_ms: float | None = None,
                    stream_rate_hz: float | None = None, since_change_s: float | None = None,
                    window_s: float = 10.0, velocity: str = "backward") -> str:
    """The read-out block of the tuning panel (markdown)."""
    lines = [bound_line(tuning), "",
             f"Predicted control delay at ω = {omega:g} rad/s:", "",
             "| group | η | H(s) exact | 2ζ(1−η)/ω_n | with hold |",
             "|---|---|---|---|---|"]
    rows = delay_rows(tuning, omega, velocity)
    for row in rows:
        lines.append(f"| {GROUP_LABELS[row.group]} | {row.eta:.2f} | {fmt_ms(row.exact_ms)} | "
                     f"{fmt_ms(row.approx_ms)} | {fmt_ms(row.held_ms)} |")
    predicted = predicted_end_to_end_ms(tuning, stream_rate_hz, omega, velocity)
    lines += ["", "| arms | predicted | measured |", "|---|---|---|",
              f"| control delay | {fmt_ms(rows[0].held_ms)} | "
              f"**{fmt_ms(measured_control_delay_ms)}** |",
              f"| end-to-end | {fmt_ms(predicted)} | **{fmt_ms(measured_e2e_ms)}** |",
              "", settling_text(since_change_s, window_s)]
    return "\n".join(lines)
