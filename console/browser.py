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


def hide_canvases(page, keep_plots: bool = False) -> None:
    """Take the page's canvases (the 3D view, the plots) out of the layout; call it once the
    console is built (`wait_for_console`: before, the 3D view would never get its size and the
    panels never appear).

    Under software WebGL the 3D view redraws every animation frame and keeps the page's main
    thread busy, so a click or a fill waits 3-25 s for it; with the canvases hidden it takes under
    a second. Their containers are hidden, not the canvases: a hidden canvas in a container of
    full size is still drawn at full size (the renderer sizes itself to its container). The
    panels (plain DOM) work the same either way. `keep_plots` hides only the 3D view: the live
    plots (uPlot's canvases, in its `.u-wrap` containers) are cheap 2D canvases and keep
    drawing. `show_canvases` undoes it.
    """
    rule = "div:has(> canvas):not(.u-wrap)" if keep_plots else "div:has(> canvas)"
    page.evaluate("""([id, rule]) => {
        if (document.getElementById(id)) return;
        const style = document.createElement("style");
        style.id = id;
        style.textContent = rule + " { display: none !important; }";
        document.head.appendChild(style);
    }""", [HIDE_CANVAS_ID, rule])


# Counts, per live plot, the pixels drawn in each of its series' colours (uPlot draws each series
# as a line in its `stroke` colour on a 2D canvas): evidence that the page drew the lines, read
# from the page itself.
_PLOT_PIXELS_JS = """colours => Array.from(document.querySelectorAll('.uplot canvas')).map(c => {
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    return colours.map(([r, g, b]) => {
        let n = 0;
        for (let i = 0; i < d.length; i += 4) {
            if (d[i + 3] > 128 && Math.abs(d[i] - r) < 40 && Math.abs(d[i + 1] - g) < 40
                && Math.abs(d[i + 2] - b) < 40) n++;
        }
        return n;
    });
})"""


def plot_pixels(page, colours: list[tuple[int, int, int]]) -> list[list[int]]:
    """Per uPlot canvas on the page, the number of pixels near each RGB colour in `colours`."""
    return page.evaluate(_PLOT_PIXELS_JS, [list(c) for c in colours])


def show_canvases(page) -> None:
    """Undo `hide_canvases`."""
    page.evaluate("id => document.getElementById(id)?.remove()", HIDE_CANVAS_ID)


def field(page, label: str):
    """The input of the console field labelled `label` (viser's text fields are not associated
    with their labels, so `get_by_label` does not find them)."""
    return page.locator(f"xpath=//label[normalize-space()='{label}']"
                        "/ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input").first


def _main(argv: list[str]) -> int:
    """`python -m console.browser URL`: open the console at URL in a headless Chromium of this
    process, print "loaded" once its panels are built, keep the page open until stdin closes.
    A benchmark drives the page from here so that Playwright's own work (it decodes every
    websocket frame in Python) is not counted against the server's interpreter."""
    import sys

    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = launch_chromium(playwright)
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        page.goto(argv[0])
        wait_for_console(page)
        print("loaded", flush=True)
        sys.stdin.read()
        browser.close()
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(_main(sys.argv[1:]))
