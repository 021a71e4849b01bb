"""The calibration countdown as the operator sees it from the capture volume: a full-page overlay
with digits a third of the screen high, and a beep each second (a longer, higher one at "now").

The beeps are WAV files made here and played by an `<audio autoplay>` element in the overlay:
the browser allows it because the countdown starts from a click on the page (Chrome's and
Firefox's autoplay rules allow sound after the user interacted with the page).
"""

from __future__ import annotations

import base64
import io
import wave
from functools import lru_cache

import numpy as np

SAMPLE_HZ = 16_000


@lru_cache(maxsize=4)
def beep_wav(frequency_hz: float, duration_s: float, volume: float = 0.4) -> bytes:
    """A sine beep as a 16-bit mono WAV file, faded in and out over 10 ms (no click)."""
    t = np.arange(int(SAMPLE_HZ * duration_s)) / SAMPLE_HZ
    fade = np.clip(np.minimum(t, duration_s - t) / 0.01, 0.0, 1.0)
    samples = (volume * 32767 * fade * np.sin(2 * np.pi * frequency_hz * t)).astype("<i2")
    out = io.BytesIO()
    with wave.open(out, "wb") as wav:
        wav.setnchannels(1)
        wav.setsampwidth(2)
        wav.setframerate(SAMPLE_HZ)
        wav.writeframes(samples.tobytes())
    return out.getvalue()


def _audio(frequency_hz: float, duration_s: float) -> str:
    data = base64.b64encode(beep_wav(frequency_hz, duration_s)).decode()
    return f'<audio autoplay src="data:audio/wav;base64,{data}"></audio>'


def countdown_html(seconds_left: int, step: int) -> str:
    """The overlay's content while counting down (`step` makes each second's HTML new, so its
    beep plays again)."""
    return (f'<div data-step="{step}" style="text-align:center;font-family:sans-serif">'
            f'<div style="font-size:28vh;font-weight:700;line-height:1">{seconds_left}</div>'
            '<div style="font-size:3.5vh">take the calibration pose and hold it still</div>'
            f"{_audio(660.0, 0.15)}</div>")


def measuring_html() -> str:
    """The overlay while the loop measures the pose (half a second of frames)."""
    return ('<div style="text-align:center;font-family:sans-serif">'
            '<div style="font-size:14vh;font-weight:700">hold still</div>'
            '<div style="font-size:3.5vh">measuring…</div>'
            f"{_audio(990.0, 0.4)}</div>")


def result_html(ok: bool, text: str) -> str:
    """The overlay's last words before it closes: calibrated, or why not."""
    colour = "#2f9e44" if ok else "#e03131"
    mark = "✔ calibrated" if ok else "✖ not calibrated"
    return ('<div style="text-align:center;font-family:sans-serif">'
            f'<div style="font-size:10vh;font-weight:700;color:{colour}">{mark}</div>'
            f'<div style="font-size:3vh">{_escape(text)}</div></div>')


def _escape(text: str) -> str:
    return (text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;"))
