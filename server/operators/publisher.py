"""`extremcontrol publish`: the reference publisher, a synthetic or replayed operator on zenoh.

It publishes exactly like a real streamer (wire format v1 on extremcontrol/g1/input/<source>, in
real time on absolute deadlines), so the server cannot tell it from OptiTrack or SteamVR.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

from tqdm import tqdm

from server.io.wire import STYLES
from server.io.zenoh_config import DEFAULT_ENDPOINT, ZenohCfg
from server.operators.streams import ReplayStream, SyntheticStream, ZenohPublisherThread
from server.operators.synthetic_operator import HumanBody, MotionCfg, SyntheticOperator

__all__ = ["DEFAULT_BASES", "PublishCfg", "build_stream", "run_publish"]

#: The axes each style is published in unless told otherwise (what the real systems use).
DEFAULT_BASES = {"optitrack": "motive_yup", "steamvr": "steamvr"}


@dataclass(kw_only=True)
class PublishCfg:
    """The reference publisher: what it streams, how fast, and to which zenoh endpoints.

    Attributes:
        source: Source id (the key is extremcontrol/g1/input/<source>).
        style: "optitrack" or "steamvr".
        motion: A synthetic motion (server.operators.synthetic_operator.MOTIONS).
        rate_hz: Message rate in [Hz].
        duration_s: Stream seconds to publish; None runs until interrupted (or the replay ends).
        basis: The stream's axes; None uses the style's usual one (DEFAULT_BASES).
        height_m: Operator height in [m].
        arm_length_m: Operator arm length in [m]; None derives it from the height.
        frequency_hz: Frequency of periodic motions in [Hz].
        amplitude_m: Amplitude of the reciprocating motion in [m].
        calibration_s: Time held in the calibration pose first, in [s].
        replay: A replay file to publish instead of a synthetic operator.
        connect: Endpoints to connect to (the server's listen endpoint).
        listen: Endpoints to listen on (none by default).
        zenoh_config: A zenoh JSON5 file replacing connect/listen.
        wait_s: Wait this long for the server's subscriber before starting, in [s].
        stamp: capture_ns source: "deadline" or "send" (this machine's monotonic clock at the send
            deadline or at the send itself) or "stream" (time from the stream start); see
            ZenohPublisherThread.
    """

    source: str = "synthetic"
    style: str = "optitrack"
    motion: str = "reach"
    rate_hz: float = 120.0
    duration_s: float | None = 10.0
    basis: str | None = None
    height_m: float = 1.75
    arm_length_m: float | None = None
    frequency_hz: float = 0.5
    amplitude_m: float = 0.1
    calibration_s: float = 2.0
    replay: str | None = None
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    listen: list[str] = field(default_factory=list)
    zenoh_config: str | None = None
    wait_s: float = 5.0
    stamp: str = "deadline"

    def __post_init__(self) -> None:
        if self.style not in STYLES:
            raise ValueError(f"unknown style {self.style!r}; choose one of {', '.join(STYLES)}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ValueError(f"duration_s must be positive, got {self.duration_s}")
        if self.duration_s is not None and math.isinf(self.duration_s):
            self.duration_s = None


def build_stream(cfg: PublishCfg):
    """The stream the config describes (a ReplayStream or a SyntheticStream)."""
    if cfg.replay is not None:
        return ReplayStream(cfg.replay, source=cfg.source)
    operator = SyntheticOperator(
        HumanBody(height_m=cfg.height_m, arm_length_m=cfg.arm_length_m),
        MotionCfg(motion=cfg.motion, frequency_hz=cfg.frequency_hz, amplitude_m=cfg.amplitude_m,
                  calibration_s=cfg.calibration_s))
    return SyntheticStream(operator, source=cfg.source, style=cfg.style, rate_hz=cfg.rate_hz,
                           basis=cfg.basis or DEFAULT_BASES[cfg.style])


def run_publish(cfg: PublishCfg, progress: bool = True) -> dict[str, object]:
    """Publish until the duration or the replay ends (or Ctrl-C); returns a summary."""
    stream = build_stream(cfg)
    zcfg = ZenohCfg(listen=cfg.listen, connect=cfg.connect, config_file=cfg.zenoh_config)
    thread = ZenohPublisherThread(stream, zcfg, duration_s=cfg.duration_s, stamp=cfg.stamp,
                                  wait_for_subscriber_s=cfg.wait_s)
    thread.start()
    if not thread.matched and progress:
        print(f"extremcontrol publish: no subscriber on {thread.key} yet; publishing anyway",
              file=sys.stderr)
    total = cfg.duration_s if cfg.duration_s is not None else (
        stream.duration_s if math.isfinite(stream.duration_s) else None)
    interrupted = False
    bar = tqdm(total=total, unit="s", desc=f"publish {stream.source}", disable=not progress,
               file=sys.stderr, bar_format="{l_bar}{bar}| {n:.1f}/{total_fmt} s"
               if total else "{desc}: {n:.1f} s")
    start = time.monotonic()
    try:
        while not thread.join(0.1):
            bar.n = min(time.monotonic() - start, total or math.inf)
            bar.refresh()
        if total:
            bar.n = total
            bar.refresh()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        thread.stop()
        bar.close()
    if thread.error is not None:
        raise thread.error
    return {"source": stream.source, "key": thread.key, "style": getattr(stream, "style", None),
            "sent": thread.sent, "skipped": thread.skipped,
            "late_max_ms": round(thread.late_max_ms, 3), "matched": thread.matched,
            "elapsed_s": round(time.monotonic() - start, 3), "interrupted": interrupted}
