"""A headless Chromium for the console's browser test and benchmark (Playwright, the system's
Chromium: no browser is ever downloaded).
"""

from __future__ import annotations

import os
from pathlib import Path

CHROMIUM = os.environ.get("EXTREMCONTROL_CHROMIUM", "/usr/bin/chromium")
# Software WebGL (SwiftShader) where there is no GPU; no sandbox inside containers.
CHROMIUM_ARGS = ("--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-background-networking")


def launch_chromium(playwright, **kwargs):
    """`playwright.chromium.launch` on the system Chromium, headless."""
    if not os.path.exists(CHROMIUM):
        raise FileNotFoundError(f"no Chromium at {CHROMIUM}: install Debian's chromium package "
                                "or set EXTREMCONTROL_CHROMIUM")
    return playwright.chromium.launch(executable_path=CHROMIUM, args=list(CHROMIUM_ARGS),
                                      headless=True, **kwargs)


def descendants(root: int) -> list[int]:
    """Processes started (directly or not) by process `root` (Linux /proc): this run's browser
    and its driver, not someone else's."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                parents[int(entry.name)] = int(stat[1])
            except (OSError, IndexError, ValueError):
                pass
    found, frontier = [], [root]
    while frontier:
        parent = frontier.pop()
        children = [pid for pid, ppid in parents.items() if ppid == parent]
        found += children
        frontier += children
    return found


def wait_for_console(page, timeout_s: float = 120.0) -> None:
    """Wait until the console's panels are built in `page` (its first browser may take long)."""
    page.get_by_role("button", name="Take control").wait_for(timeout=timeout_s * 1e3)


def dismiss_notifications(page) -> None:
    """Hide the notifications on the page (viser warns about software WebGL, for one), e.g.
    before a screenshot."""
    page.add_style_tag(content=".mantine-Notification-root { display: none !important; }")


HIDE_CANVAS_ID = "extremcontrol-hide-canvas"


def hide_canvases(page) -> None:
    """Take the page's canvases (the 3D view, the plots) out of the layout; call it once the
    console is built (`wait_for_console`: before, the 3D view would never get its size and the
    panels never appear).

    Under software WebGL the 3D view redraws every animation frame and keeps the page's main
    thread busy, so a click or a fill waits 3-25 s for it; with the canvases hidden it takes under
    a second. Their containers are hidden, not the canvases: a hidden canvas in a container of
    full size is still drawn at full size (the renderer sizes itself to its container). The
    panels (plain DOM) work the same either way. `show_canvases` undoes it.
    """
    page.evaluate("""id => {
        if (document.getElementById(id)) return;
        const style = document.createElement("style");
        style.id = id;
        style.textContent = "div:has(> canvas) { display: none !important; }";
        document.head.appendChild(style);
    }""", HIDE_CANVAS_ID)


def show_canvases(page) -> None:
    """Undo `hide_canvases`."""
    page.evaluate("id => document.getElementById(id)?.remove()", HIDE_CANVAS_ID)


def field(page, label: str):
    """The input of the console field labelled `label` (viser's text fields are not associated
    with their labels, so `get_by_label` does not find them)."""
    return page.locator(f"xpath=//label[normalize-space()='{label}']"
                        "/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input").first
