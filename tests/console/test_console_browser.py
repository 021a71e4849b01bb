"""The console in a real headless Chromium against a real running server (zenoh on loopback, the
loop thread, the API): calibrate under the countdown overlay, tune η, an out-of-range ω_n and a
field of garbage refused, changes made elsewhere shown, a recording with its ● REC indicator and
an export to completion, no Python repr anywhere in the page, and the live plots drawing their
lines (read from the plots' canvases in the page). Who holds control among several browsers is
tested on the arbiter (tests/console/test_console_control.py): a second page here loaded in
26-52 s and in one CI run of three not within 240 s.

Software WebGL makes every page action take seconds here while the 3D view draws, so this is one
test function that walks the operator's path with the page's canvases hidden (the panels are plain
DOM and work the same), then shows them and checks that the 3D view follows the loop. With
EXTREMCONTROL_SCREENSHOT=docs/img/console.png it refreshes the README's screenshot, and the
panel's picture per tab next to it (docs/img/console-<tab>.png).
"""

from __future__ import annotations

import os
import re
import socket
import time
from pathlib import Path

import httpx
import pytest

pytest.importorskip("playwright")
from playwright.sync_api import expect, sync_playwright  # noqa: E402

from console.browser import (  # noqa: E402
    CHROMIUM,
    dismiss_notifications,
    field,
    hide_canvases,
    launch_chromium,
    plot_pixels,
    show_canvases,
    wait_for_console,
)
from console.layout import PANEL_WIDTH_PX, TABS  # noqa: E402
from console.panels.metrics_panel import LATENCY_COLOURS, TRACKING_COLOURS  # noqa: E402
from console.panels.tuning_panel import TuningPanel  # noqa: E402
from server.app.headless import OperatorCfg  # noqa: E402
from server.app.runtime import ServeCfg, TeleopServer  # noqa: E402
from server.io.zenoh_config import ZenohCfg, free_tcp_endpoint  # noqa: E402
from server.loop import LoopCfg  # noqa: E402
from server.loop.safety import SafetyCfg  # noqa: E402
from server.operators.synthetic_operator import MotionCfg  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.slow,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="no system Chromium")]
# The README's picture is refreshed only when asked (EXTREMCONTROL_SCREENSHOT=docs/img/console.png);
# a test run leaves the checkout as it found it.
SCREENSHOT = os.environ.get("EXTREMCONTROL_SCREENSHOT")
T = 60_000  # ms: one page action under software WebGL on a loaded machine


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    # The synthetic operator holds the calibration pose, and nothing calibrates until the
    # console's button does: "calibrated" turning true can only come from the click.
    # A browser with software WebGL can starve the in-process synthetic stream on a small
    # machine; a longer staleness threshold keeps the safe hold for real stream losses.
    cfg = ServeCfg(loop=LoopCfg(auto_calibrate_after_s=None,
                                safety=SafetyCfg(stale_after_s=1.0)),
                   operator=OperatorCfg(motion=MotionCfg(motion="calibration")),
                   zenoh=ZenohCfg(listen=[free_tcp_endpoint()]), api_port=free_port(),
                   console_port=free_port(), data_dir=tmp_path_factory.mktemp("data"),
                   realtime_priority=20)  # as `extremcontrol serve` runs (where permitted)
    server = TeleopServer(cfg).start()
    # Software WebGL spends ~0.2 s drawing each scene update, which makes every page action
    # take seconds; the 3D view stays paused while the test drives the panels, and runs at its
    # normal rate for the screenshot.
    server.console.cfg.render_hz = 0.0
    server.console.cfg.head_camera_hz = 0.0  # ~0.1 s of a core per picture; tested elsewhere
    api = httpx.Client(base_url=f"http://127.0.0.1:{cfg.api_port}", timeout=10.0)
    yield server, api
    api.close()
    server.stop()


def _status(api) -> dict:
    return api.get("/api/status").json()


def _server_holds(server, name: str, value: float) -> None:
    """Wait until the console's server side holds `value` in the tuning field `name`.

    The browser sends a typed number a moment after the keystrokes; on a loaded machine a click
    on Apply can reach the server first, which then applies what it holds ("nothing to apply",
    seen once in CI). A person types and clicks slower than that; the test waits as they would.
    """
    deadline = time.monotonic() + T / 1000.0
    while time.monotonic() < deadline:
        panels = [p for session in server.console.sessions() for p in session.panels
                  if isinstance(p, TuningPanel)]
        if any(p.inputs[name].value == value for p in panels):
            return
        time.sleep(0.05)
    raise AssertionError(f"the server never held {name} = {value} typed in the browser")


def _rgb(hex_colour: str) -> tuple[int, int, int]:
    return tuple(int(hex_colour[i:i + 2], 16) for i in (1, 3, 5))  # type: ignore[return-value]


def _no_python_repr(page) -> None:
    """No text of the page is a Python dict or None printed raw."""
    text = page.inner_text("body")
    for repr_mark in ("{'", "None}", "None,", "': "):
        assert repr_mark not in text, f"{repr_mark!r} in the page: " + text[
            max(0, text.find(repr_mark) - 80):text.find(repr_mark) + 80]


def test_operator_calibrates_tunes_and_is_refused_out_of_range(served, tmp_path):
    server, api = served
    assert server.console.url.startswith("http://127.0.0.1:")  # loopback unless told otherwise
    assert not _status(api)["calibrated"]
    with sync_playwright() as playwright:
        browser = launch_chromium(playwright)
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        page.set_default_timeout(T)
        page.goto(server.console.url)
        wait_for_console(page)
        hide_canvases(page)
        expect(page.get_by_text("(you)")).to_be_visible()  # the first browser holds control

        # The live pose check says the operator (holding the pose) is ready, before any click.
        expect(page.get_by_text("ready to calibrate")).to_be_visible()
        # The header says that nobody calibrated yet, and what to do.
        expect(page.get_by_text("not calibrated", exact=True)).to_be_visible()
        # Calibrate: the countdown on the button and in an overlay over the page, then the
        # loop's answer with the measured anthropometrics; the overlay closes by itself.
        field(page, "Operator").fill("alice")
        page.get_by_role("button", name="Calibrate").click()
        expect(page.get_by_text("Calibrating in")).to_be_visible()
        expect(page.get_by_role("dialog")).to_contain_text("take the calibration pose")
        expect(page.get_by_text("✔ calibrated", exact=True).first).to_be_visible(timeout=2 * T)
        expect(page.get_by_role("dialog")).to_have_count(0, timeout=T)
        expect(page.get_by_text("✔ calibrated: alice")).to_be_visible()  # the header
        status = _status(api)
        assert status["calibrated"] and status["calibration_name"] == "alice"
        # The panel shows the same scale the server computed (3 decimals).
        expect(page.get_by_text(f"s = {status['calibration']['scale']:.3f}").first).to_be_visible()

        # Tune η for the arms: staged in the field, sent by Apply, read back from the server.
        page.get_by_role("tab", name="Tune").click()
        page.get_by_label("η arms").fill("0.5")
        _server_holds(server, "eta_arms", 0.5)
        page.get_by_role("button", name="Apply").click()
        expect(page.get_by_text("✔ applied")).to_be_visible()
        tuning = api.get("/api/tuning").json()
        assert tuning["eta"]["arms"] == 0.5 and tuning["eta"]["legs"] == 0.9
        assert server.loop.tuning.eta_by_group["arms"] == 0.5

        # ω_n out of range: refused with the loop's message, the field reverts, nothing changes.
        omega = page.get_by_label("ω_n (rad/s)")
        omega.fill("100")
        _server_holds(server, "omega_n", 100.0)
        page.get_by_role("button", name="Apply").click()
        expect(page.get_by_text("ω_n = 100 rad/s is outside the allowed").first).to_be_visible()
        expect(omega).to_have_value("10")
        assert api.get("/api/tuning").json() == tuning
        # Garbage in ζ: Apply answers in the panel (whatever the field kept of it), the field
        # shows the value in force again, the previous refusal is gone, nothing changes.
        zeta = page.get_by_label("ζ", exact=True)
        zeta.fill("abc")
        page.get_by_role("button", name="Apply").click()
        expect(page.get_by_text(re.compile("not a number|nothing to apply"))).to_be_visible()
        expect(page.get_by_text(re.compile("refused: .*outside the allowed"))).to_have_count(0)
        expect(zeta).to_have_value("1")
        assert api.get("/api/tuning").json() == tuning

        # A change made elsewhere (the API) shows in the panel.
        api.post("/api/tuning", json={"eta_arms": 0.9}).raise_for_status()
        expect(page.get_by_label("η arms")).to_have_value("0.9")

        # Let the operator move (and leave a safe hold, if the loaded machine caused one).
        page.get_by_role("tab", name="Source").click()
        page.get_by_label("Synthetic motion").click()
        page.get_by_role("option", name="reciprocate").click()
        page.get_by_role("button", name="Set motion").click()
        expect(page.get_by_text("Synthetic motion: done").first).to_be_visible()
        moving_since = time.monotonic()
        if server.loop.safety.state in ("hold", "damped"):
            page.get_by_role("button", name="Resume").click()
            expect(page.get_by_text("Safety running")).to_be_visible()
        _no_python_repr(page)

        # Record: ● REC in the header while recording, the episode in the table after Stop,
        # and the export's completion with its path.
        page.get_by_role("tab", name="Record").click()
        field(page, "Task").fill("wave")
        page.get_by_role("button", name="Start").click()
        expect(page.get_by_text("● REC").first).to_be_visible()
        _no_python_repr(page)
        time.sleep(2.0)
        page.get_by_role("button", name="Stop").click()
        expect(page.get_by_text("✔ episode saved")).to_be_visible()
        expect(page.get_by_text("● REC")).to_have_count(0)
        expect(page.get_by_role("cell", name="wave")).to_be_visible()
        page.get_by_role("button", name="Export").click()
        expect(page.get_by_text("✔ exported")).to_be_visible(timeout=2 * T)
        out = _status(api)["export"]["out"]
        assert (Path(out) / "meta" / "info.json").is_file()
        _no_python_repr(page)

        # The live plots: after ~40 s of motion (the recording's steps took part of it) and a
        # few plot refreshes on the Latency tab, both have drawn both of their lines, found by
        # their colours in the plots' own canvases.
        page.get_by_role("tab", name="Latency").click()
        show_canvases(page)
        hide_canvases(page, keep_plots=True)
        time.sleep(max(5.0, 40.0 - (time.monotonic() - moving_since)))
        pixels = plot_pixels(page, [_rgb(c) for c in LATENCY_COLOURS + TRACKING_COLOURS])
        assert len(pixels) == 2, pixels
        latency_lines, tracking_lines = pixels[0][:2], pixels[1][2:]
        assert min(latency_lines) > 50 and min(tracking_lines) > 50, pixels
        _no_python_repr(page)
        shots = Path(SCREENSHOT).parent if SCREENSHOT else tmp_path
        for label, _ in TABS:  # the panel alone, one picture per tab
            page.get_by_role("tab", name=label).click()
            time.sleep(1.5)
            dismiss_notifications(page)
            size = page.viewport_size
            page.screenshot(path=str(shots / f"console-{label.lower()}.png"), clip={
                "x": size["width"] - PANEL_WIDTH_PX - 10, "y": 0,
                "width": PANEL_WIDTH_PX + 10, "height": size["height"]})
            _no_python_repr(page)
        # The README's picture, with the latency panel and its plots.
        page.get_by_role("tab", name="Latency").click()
        if not SCREENSHOT:  # software WebGL's cost grows with the pixels it draws
            page.set_viewport_size({"width": 1000, "height": 640})
        show_canvases(page)
        frames = server.console.scene.frames
        server.console.cfg.render_hz = 30.0
        deadline = time.monotonic() + 30.0  # the latency estimates need a few periods of motion
        while _status(api)["latency"].get("e2e_ms") is None and time.monotonic() < deadline:
            time.sleep(1.0)
        time.sleep(4.0)  # a few plot refreshes
        assert server.console.scene.frames > frames  # the 3D view follows the snapshots
        dismiss_notifications(page)
        screenshot = Path(SCREENSHOT) if SCREENSHOT else tmp_path / "console.png"
        screenshot.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(screenshot), timeout=3 * T)
        assert screenshot.stat().st_size > 10_000  # a drawn page, not an empty one
        browser.close()
    ticks = _status(api)["ticks"]
    time.sleep(0.5)
    assert _status(api)["ticks"] > ticks  # the loop outlived the browsers
