"""The tuning panel's theory read-outs against independent numbers: the README's elbow table
(exact −φ/ω of H(s), 2(1 − η)/ω_n and the discrete-time prediction with a 50 Hz hold, all at
ω = 3.14 rad/s and ω_n = 10 rad/s) and H(s) evaluated here from the paper's formula.
"""

from __future__ import annotations

import numpy as np
import pytest

from console.theory_readout import THEORY_OMEGA, bound_line, delay_rows, fmt_ms, tuning_markdown
from server.loop.tuning import Tuning, updated

README = {0.0: (193.8, 200.0, 203.8), 0.5: (96.9, 100.0, 107.8), 0.9: (30.0, 20.0, 42.4)}


def test_the_read_outs_are_at_the_readme_frequency():
    assert THEORY_OMEGA == pytest.approx(3.14)


@pytest.mark.parametrize("eta", sorted(README))
def test_delays_match_the_readme_table(eta):
    exact, approx, held = README[eta]
    rows = delay_rows(updated(Tuning(), eta=eta).as_dict())
    arms = next(r for r in rows if r.group == "arms")
    assert arms.exact_ms == pytest.approx(exact, abs=0.06)
    assert arms.approx_ms == pytest.approx(approx, abs=1e-9)
    assert arms.held_ms == pytest.approx(held, abs=0.06)


def test_exact_delay_is_minus_the_phase_of_h_over_omega():
    # H(s) = (ω_n² + 2ζηω_n s) / (s² + 2ζω_n s + ω_n²), written out independently of controller/.
    tuning = updated(Tuning(), omega_n=14.0, zeta=0.8, eta_legs=0.6)
    w, wn, z, eta = THEORY_OMEGA, 14.0, 0.8, 0.6
    s = 1j * w
    phase = np.angle(wn**2 + 2 * z * eta * wn * s) - np.angle(s * s + 2 * z * wn * s + wn**2)
    legs = next(r for r in delay_rows(tuning.as_dict()) if r.group == "legs")
    assert legs.exact_ms == pytest.approx(-1e3 * phase / w, rel=1e-12)
    assert legs.approx_ms == pytest.approx(1e3 * 2 * z * (1 - eta) / wn, rel=1e-12)


def test_indirect_drives_get_their_own_eta_row():
    rows = delay_rows(Tuning().as_dict())
    indirect = next(r for r in rows if r.group == "indirect")
    assert indirect.eta == 0.0 and indirect.approx_ms == pytest.approx(200.0)


def test_bound_line_states_one_minus_omega_n_dt_over_four():
    line = bound_line(updated(Tuning(), omega_n=12.0).as_dict())
    assert "**0.940**" in line  # 1 − 12 · 0.02 / 4
    assert "ω_n 12 rad/s" in line and "Δt 20 ms" in line


def test_markdown_shows_the_measured_delay_or_a_dash():
    text = tuning_markdown(Tuning().as_dict(), 33.04)
    assert "**33.0 ms**" in text and "ω = 3.14 rad/s" in text
    assert "| arms | 0.90 | 30.0 ms | 20.0 ms | 42.4 ms |" in text
    assert "**–**" in tuning_markdown(Tuning().as_dict(), None)
    assert fmt_ms(float("nan")) == "–"


def test_predicted_end_to_end_is_the_held_loop_plus_half_a_stream_period():
    """With q̇_t sampled from the stream both paths are held alike, so the held loop's delay is
    H(s)'s own plus exactly half the policy period (controller/theory.py); the newest sample is
    on average half a stream period old at a tick. Expected from those two terms alone."""
    from console.theory_readout import predicted_end_to_end_ms, settling_text
    from controller.theory import delay_exact
    from server.loop.tuning import Tuning

    tuning = Tuning().as_dict()  # η 0.9, ω_n 10, ζ 1, Δt 20 ms
    expected = 1e3 * (float(delay_exact(3.14, 10.0, 0.9, 1.0)) + 0.010 + 0.5 / 120.0)
    assert abs(predicted_end_to_end_ms(tuning, 120.0, 3.14, "sampled") - expected) < 0.05
    # The backward difference costs more than sampling; no stream, no prediction.
    assert predicted_end_to_end_ms(tuning, 120.0, 3.14, "backward") > expected + 1.0
    assert predicted_end_to_end_ms(tuning, None) is None
    assert "4 s more" in settling_text(6.0, 10.0)
    assert settling_text(12.0, 10.0) == "measured over the last 10 s"
