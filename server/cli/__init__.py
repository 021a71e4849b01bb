"""The `extremcontrol` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import os
from collections.abc import Sequence

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """`extremcontrol ARGS` (the console script and `python -m server.cli`)."""
    # Offscreen rendering (calibration picture, video export) on a machine without a display:
    # EGL unless the user chose otherwise. MuJoCo reads MUJOCO_GL when it is first imported, so
    # it is set here, before the commands (and with them mujoco) are imported.
    os.environ.setdefault("MUJOCO_GL", "egl")
    from server.cli.main import main as run

    return run(argv)
