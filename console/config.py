"""The console's settings, apart from the console itself so that the command line can list them
without loading viser."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(kw_only=True)
class ConsoleCfg:
    """The web console's rates and timings.

    Attributes:
        render_hz: 3D view updates per second while a browser watches (0 pauses the view; the View
            panel changes it live).
        refresh_hz: Read-out updates per second.
        plot_hz: Live plot updates per second.
        history_hz: Samples per second of the plotted series.
        history_window_s: Span of the live plots [s].
        countdown_s: Calibrate's countdown [s].
        command_timeout_s: How long an answer from the loop is awaited [s].
        stage_window_ticks: Ticks the per-stage latency covers.
        camera_offset_m: Initial camera position relative to what it looks at [m].
        head_camera_hz: Pictures per second of the G1's head camera on the Scene tab, rendered
            in the console process while a browser watches (0: off). One picture costs
            ~0.1 s of CPU under software OpenGL (llvmpipe), so a few per second.
    """

    render_hz: float = 30.0
    refresh_hz: float = 4.0
    plot_hz: float = 1.0
    history_hz: float = 2.0
    history_window_s: float = 60.0
    countdown_s: float = 3.0
    command_timeout_s: float = 5.0
    stage_window_ticks: int = 500
    camera_offset_m: tuple[float, float, float] = (2.3, -1.5, 0.45)
    head_camera_hz: float = 2.0
